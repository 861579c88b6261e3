"""Suites, aggregation against hand-computed numbers, the eval output files, and that several
policies see identical conditions."""

import json

import numpy as np
import pytest
import torch

from stabletracker.baselines.follower import FollowerPolicy
from stabletracker.errors import ConfigError
from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.output import aggregate, group_stats
from stabletracker.evaluation.policies import labels_for, task_config_for
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec, build_target
from stabletracker.evaluation.suites import suite_specs


def test_paper_suite_is_the_full_grid() -> None:
    specs = suite_specs("paper")
    assert len(specs) == 216
    grid = {(s.trajectory, s.speed_mps, s.perspective_deg, s.distance_m) for s in specs}
    assert len(grid) == 216  # no duplicates
    assert {s.trajectory for s in specs} == {"D", "B", "8"}
    assert sorted({s.speed_mps for s in specs}) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert sorted({s.perspective_deg for s in specs}) == [0.0, 90.0, 180.0, 270.0]
    assert sorted({s.distance_m for s in specs}) == [1.5, 3.0, 4.5]
    assert {s.duration_s for s in specs} == {30.0}


def test_quick_and_scenario_suites() -> None:
    quick = suite_specs("quick")
    paper = set(suite_specs("paper"))
    assert 6 <= len(quick) <= 16 and set(quick) <= paper  # a subset of the paper's runs
    for t in ("D", "B", "8"):  # every shape at 1.5 and 3.0 m/s from the front (the error curves)
        for v in (1.5, 3.0):
            assert RunSpec(t, v, 3.0, 0.0, 30.0) in quick
    for name, duration in (("accel", 18.0), ("maneuver", 33.0)):
        specs = suite_specs(name)
        assert {s.trajectory for s in specs} == {name}
        assert abs(specs[0].duration_s - duration) < 0.5
    with pytest.raises(ConfigError, match="unknown suite 'nope'"):
        suite_specs("nope")


def test_validation_suite_uses_held_out_loops_only() -> None:
    specs = suite_specs("validation")
    assert len(specs) == 16 * 4 * 4 and len(set(specs)) == len(specs)
    assert {s.trajectory for s in specs} == {f"val{k}" for k in range(16)}  # never 8, B or D
    assert {s.speed_mps for s in specs} == {1.0, 2.0, 3.0, 4.0} and {s.distance_m for s in specs} == {3.0}
    target = build_target(specs[0])
    assert target.names == ("val0",)
    with pytest.raises(ConfigError, match="unknown trajectory 'valx'"):
        build_target(RunSpec("valx", 1.0))


def test_validation_bar_suite_is_the_bar_grid_on_held_out_loops_of_both_turning_senses() -> None:
    bar, vbar = suite_specs("bar"), suite_specs("validation_bar")
    assert len(vbar) == 2 * len(bar) == 336 and len(set(vbar)) == len(vbar)
    assert {s.trajectory for s in vbar} == {"val0", "val5", "tight0", "tight1", "tight3", "tight5"}  # never 8/B/D
    # Per loop the same grid as the bar per shape.
    grid = lambda specs, t: sorted((s.speed_mps, s.distance_m, s.perspective_deg) for s in specs if s.trajectory == t)  # noqa: E731
    assert grid(vbar, "tight1") == grid(bar, "8")
    assert build_target(RunSpec("tight3", 1.0)).names == ("tight3",)


def test_recovery_suite_starts_banked_on_the_validation_loops() -> None:
    specs = suite_specs("recovery")
    assert len(specs) == 16 * 2 * 2 * 2 and len(set(specs)) == len(specs)
    assert {s.trajectory for s in specs} == {f"val{k}" for k in range(16)}  # never 8, B or D
    assert {s.start_tilt_deg for s in specs} == {45.0, 75.0} and {s.duration_s for s in specs} == {10.0}
    # The bank reaches the simulator: the first recorded attitude (after one 30 ms step) is still
    # within 3 rad/s x 0.03 s = 5.2 deg of the start angle, the level run's is level.
    result = evaluate(FollowerPolicy(), [RunSpec("val0", 1.0, 3.0, 0.0, 0.6, start_tilt_deg=t) for t in (0.0, 75.0)])
    q = result.drone_quat_wxyz[:, 0]
    tilt_deg = np.degrees(np.arccos(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)))
    assert tilt_deg[0] < 1.0 and 75.0 - 5.2 <= tilt_deg[1] <= 75.5, tilt_deg
    assert result.arrays()["start_tilt_deg"].tolist() == [0.0, 75.0]
    assert [r["start_tilt_deg"] for r in result.summary()] == [0.0, 75.0]
    # ... and the follower levels the drone within the 0.6 s.
    q_end = result.drone_quat_wxyz[1, -1]
    assert np.degrees(np.arccos(1 - 2 * (q_end[1] ** 2 + q_end[2] ** 2))) < 30.0
    with pytest.raises(ConfigError, match="start tilt"):
        RunSpec("val0", 1.0, start_tilt_deg=200.0)


def _run(traj, speed, dist, persp, mae, std, lost):
    return {"trajectory": traj, "speed": speed, "distance": dist, "perspective_deg": persp,
            "mae": dict(zip(("e_H", "e_V", "e_d"), mae, strict=True)),
            "std": dict(zip(("e_H", "e_V", "e_d"), std, strict=True)), "lost_fraction": lost}


def test_aggregate_against_hand_computed_means() -> None:
    runs = [
        _run("8", 1.5, 3.0, 0.0, (0.1, 0.2, 0.3), (0.01, 0.02, 0.03), 0.0),
        _run("8", 3.0, 3.0, 90.0, (0.3, 0.4, 0.5), (0.03, 0.04, 0.05), 0.5),
        _run("D", 1.5, 4.5, 0.0, (0.2, 0.0, 1.0), (0.02, 0.00, 0.10), 0.25),
    ]
    agg = aggregate(runs)
    assert agg["overall"]["runs"] == 3
    assert agg["overall"]["mae"]["e_H"] == pytest.approx(0.2)
    assert agg["overall"]["mae"]["e_d"] == pytest.approx(0.6)
    assert agg["overall"]["std"]["e_V"] == pytest.approx(0.02)
    assert agg["overall"]["lost_fraction"] == pytest.approx(0.25)
    assert list(agg["per_speed"]) == ["1.5", "3.0"]
    assert agg["per_speed"]["1.5"]["mae"]["e_V"] == pytest.approx(0.1)
    assert agg["per_speed"]["1.5"]["lost_fraction"] == pytest.approx(0.125)
    assert agg["per_trajectory"]["8"]["runs"] == 2 and agg["per_trajectory"]["D"]["mae"]["e_d"] == 1.0
    assert agg["per_distance"]["4.5"]["runs"] == 1 and agg["per_perspective"]["90.0"]["lost_fraction"] == 0.5
    assert np.isnan(group_stats([])["mae"]["e_H"])


class _Recorder:
    obs_keys: dict = {}  # noqa: RUF012 - the Policy protocol (never mutated)
    batch_block = 1
    """Zero-command policy that records the task's generator state at each step."""

    def __init__(self, action: float) -> None:
        self.name, self.value, self.states = "rec", action, []

    def reset(self, task, state) -> None:
        pass

    def act(self, task, state, obs):
        self.states.append(task.generator.get_state().clone())
        return torch.full((obs.shape[0], 4), self.value, dtype=obs.dtype)


def test_different_policies_draw_identical_noise() -> None:
    specs = [RunSpec("8", 1.5, 3.0, p, 0.6) for p in (0.0, 90.0)]
    a, b = _Recorder(0.0), _Recorder(-0.5)
    ra, rb = evaluate(a, specs, seed=3), evaluate(b, specs, seed=3)
    assert not np.allclose(ra.drone_pos_w, rb.drone_pos_w)  # they do fly differently
    assert len(a.states) == len(b.states) == 20
    assert all(torch.equal(x, y) for x, y in zip(a.states, b.states, strict=True))
    np.testing.assert_array_equal(ra.target_pos_w, rb.target_pos_w)


def test_evaluate_policies_writes_json_and_series(tmp_path) -> None:
    specs = [RunSpec("8", 1.5, 3.0, 0.0, 1.5), RunSpec("D", 3.0, 4.5, 90.0, 1.5)]
    doc = evaluate_policies(["follower", "follower"], specs, suite="custom", seed=1, out_dir=tmp_path)
    saved = json.loads((tmp_path / "eval.json").read_text())
    assert saved == json.loads(json.dumps(doc))
    labels = [p["label"] for p in saved["policies"]]
    assert len(set(labels)) == 2 and all(lab.startswith("follower") for lab in labels)
    first = saved["policies"][0]
    assert first["aggregate"]["overall"]["runs"] == 2 and set(first["aggregate"]["per_trajectory"]) == {"8", "D"}
    with np.load(tmp_path / first["series"]) as z:
        t = len(z["t_s"])
        assert t == 50 and z["e_h"].shape == (2, t) and z["lost"].dtype == bool
        assert z["drone_quat_wxyz"].shape == (2, t, 4) and z["target_cam"].shape == (2, t, 3)
        assert list(z["trajectory"]) == ["8", "D"] and list(z["distance_m"]) == [3.0, 4.5]
        # The summary's mean |e_H| is the mean of the saved series.
        assert first["runs"][1]["mae"]["e_H"] == pytest.approx(np.abs(z["e_h"][1]).mean())
        # Depth along the optical axis is positive while the target is visible.
        assert (z["target_cam"][..., 2][~z["lost"]] > 0).all()
    # Same seed, same policy: the two evaluations are identical.
    assert saved["policies"][0]["runs"] == saved["policies"][1]["runs"]


class _Trained:
    def __init__(self, task: dict) -> None:
        self.name, self.task = "shac:policy", task


def test_incompatible_checkpoints_are_refused() -> None:
    from stabletracker.config import to_dict
    from stabletracker.task import TaskConfig

    task = to_dict(TaskConfig())
    other = json.loads(json.dumps(task))
    other["sim"]["ctrl_dt_s"] = 0.02
    cfg = task_config_for(["a.pt"], [_Trained(other)])
    assert cfg.sim.ctrl_dt_s == 0.02  # the evaluation follows the policy's simulator
    task_config_for(["a.pt", "b.pt"], [_Trained(task), _Trained(json.loads(json.dumps(task)))])
    with pytest.raises(ConfigError, match=r"b.pt was trained with a different task.sim.ctrl_dt_s than a.pt"):
        task_config_for(["a.pt", "b.pt"], [_Trained(task), _Trained(other)])
    assert labels_for(["x/a.pt", "y/b.pt"], [_Trained(task), _Trained(task)]) == ["shac_x", "shac_y"]


def test_planner_variants_by_name() -> None:
    from stabletracker.errors import StableTrackerError
    from stabletracker.evaluation.policies import load_policy

    level = load_policy("planner:height_offset_m=0")
    assert level.cfg.height_offset_m == 0.0 and level.name == "planner_height_offset_m0"
    assert load_policy("planner").cfg.height_offset_m == 1.0
    assert labels_for(["planner", "planner:height_offset_m=0"],
                      [load_policy("planner"), level]) == ["planner", "planner_height_offset_m0"]
    with pytest.raises(StableTrackerError, match="unknown config key 'no_such_key'"):
        load_policy("planner:no_such_key=1")


class _Cut:
    """Motors off: the drone falls and crashes (terminates) within about a second."""

    name = "cut"
    obs_keys: dict = {}  # noqa: RUF012 - the Policy protocol (never mutated)
    batch_block = 1

    def reset(self, task, state) -> None:
        pass

    def act(self, task, state, obs):
        return torch.tensor([[-1.0, 0.0, 0.0, 0.0]], dtype=obs.dtype).expand(obs.shape[0], 4)


def test_a_terminated_run_stays_at_its_terminal_state() -> None:
    res = evaluate(_Cut(), [RunSpec("8", 1.5, 3.0, 0.0, 3.0)], seed=0)
    z = res.drone_pos_w[0, :, 2]
    end = int(np.argmax(z < 0.0))  # the crash step (below the floor terminates)
    assert 0 < end < 60
    assert res.lost[0, end:].all() and (np.abs(res.e_h[0, end:]) == 1).all()
    # No fall through the floor afterwards: pose and e_d are frozen at the terminal step.
    assert (res.drone_pos_w[0, end:] == res.drone_pos_w[0, end]).all()
    assert (res.e_d[0, end:] == res.e_d[0, end]).all() and z[end] > -0.5
