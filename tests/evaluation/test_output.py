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
