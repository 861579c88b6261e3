"""Results to JSON (stabletracker/evaluation/output.py): NaN and inf are no JSON, so a non-finite
number is a one-line error naming the run and the quantity, and nothing is written."""

import json
import math
from pathlib import Path

import pytest

from stabletracker.errors import NonFiniteError
from stabletracker.evaluation.output import aggregate, results_json, save_evaluation


def run_summary(trajectory: str = "8", speed_mps: float = 1.5, e_h: float = 0.01) -> dict:
    return {"trajectory": trajectory, "speed": speed_mps, "distance": 3.0, "perspective_deg": 90.0,
            "duration_s": 30.0, "start_tilt_deg": 0.0, "mae": {"e_H": e_h, "e_V": 0.02, "e_d": 0.1},
            "std": {"e_H": 0.001, "e_V": 0.002, "e_d": 0.01}, "lost_fraction": 0.0}  # fmt: skip


def eval_doc(runs: list[dict]) -> dict:
    entry = {"label": "shac", "policy": "shac", "wall_time_s": 1.0, "runs": runs, "aggregate": aggregate(runs)}
    return {"suite": "custom", "seed": 0, "policies": [entry]}


def test_finite_results_are_plain_json() -> None:
    doc = eval_doc([run_summary(), run_summary("B", 3.0)])
    assert json.loads(results_json(doc)) == doc


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_metric_names_the_run_and_the_quantity(bad: float) -> None:
    # The aggregates over the bad run are non-finite too; the error names the run, where it began.
    doc = eval_doc([run_summary(), run_summary("B", 3.0, e_h=bad)])
    with pytest.raises(NonFiniteError) as exc:
        results_json(doc)
    message = str(exc.value)
    assert message.startswith(f"run B at 3 m/s, d 3 m, from 90 deg (policy shac): mae.e_H is not finite ({bad}")
    assert "\n" not in message


def test_a_non_finite_number_outside_the_runs_is_named_too() -> None:
    doc = {**eval_doc([run_summary()]), "dt_s": math.nan}
    with pytest.raises(NonFiniteError, match=r"^dt_s is not finite \(nan"):
        results_json(doc)


def test_eval_json_is_not_written_with_a_non_finite_metric(tmp_path: Path) -> None:
    with pytest.raises(NonFiniteError, match="run 8 at 1.5 m/s"):
        save_evaluation(tmp_path / "out", eval_doc([run_summary(e_h=math.nan)]), {})
    assert not (tmp_path / "out").exists()


def test_each_run_records_its_speed_relative_to_the_target_and_its_height_above_it() -> None:
    """Hand values: run 0 circles a still target at radius 2 m, 1 rad/s, 0.5 m above it (speed
    2 m/s however it turns); run 1 flies with its target, 0.2 m below it."""
    import numpy as np

    from stabletracker.evaluation.output import EvalResult
    from stabletracker.evaluation.spec import RunSpec

    t = np.arange(1, 101) * 0.03
    zeros = np.zeros((2, 100))
    drone_vel = np.zeros((2, 100, 3))
    drone_vel[0, :, 0], drone_vel[0, :, 1] = -2.0 * np.sin(t), 2.0 * np.cos(t)
    drone_vel[1, :, 0] = 1.0
    target_vel = np.zeros((2, 100, 3))
    target_vel[1, :, 0] = 1.0
    drone_pos, target_pos = np.zeros((2, 100, 3)), np.zeros((2, 100, 3))
    drone_pos[0, :, 2], target_pos[0, :, 2] = 2.0, 1.5
    drone_pos[1, :, 2], target_pos[1, :, 2] = 1.3, 1.5
    result = EvalResult(
        specs=[RunSpec("8", 0.5), RunSpec("8", 1.0)], dt_s=0.03, e_h=zeros, e_v=zeros, e_d=zeros,
        lost=zeros.astype(bool), drone_pos_w=drone_pos, drone_vel_w=drone_vel,
        drone_quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (2, 100, 1)), target_pos_w=target_pos, target_vel_w=target_vel,
        target_cam=np.zeros((2, 100, 3)), actions=np.zeros((2, 100, 4)), curvature_inv_m=zeros,
        desired_distance_m=zeros + 3.0,
    )  # fmt: skip
    motion = [run["motion"] for run in result.summary()]
    assert motion[0] == pytest.approx({"rel_speed_mps": 2.0, "height_above_target_m": 0.5})
    assert motion[1] == pytest.approx({"rel_speed_mps": 0.0, "height_above_target_m": -0.2})
