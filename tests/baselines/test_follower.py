"""The geometric follower baseline: closed-loop tracking through the batched evaluator.

The built-in circle has radius 3 m and is flown counter-clockwise at 1.5 m/s: a lap takes
2 pi 3 / 1.5 = 12.6 s, the centripetal acceleration is 1.5^2 / 3 = 0.75 m/s^2.
The 30 s runs cost ~10 s of CPU (1000 control steps at ~10 ms, Python-dispatch bound), so they
are computed once per module.
"""

import math

import pytest
import torch

from stabletracker.baselines.follower import FollowerConfig, FollowerPolicy
from stabletracker.dynamics.rotations import yaw_of
from stabletracker.evaluation.output import EvalResult
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.targets import load_csv_path
from stabletracker.task import TaskConfig, TrackingTask

PERSPECTIVES_DEG = (0.0, 180.0, 90.0)  # in front, behind, on its left (the circle's centre)


def _stationary_csv(folder, xyz=(1.0, -2.0, 1.5)):
    """A target that never moves: four rows t = 0..3 s at one point (after 3 s it stays)."""
    path = folder / "still.csv"
    path.write_text("t,x,y,z\n" + "".join(f"{t},{xyz[0]},{xyz[1]},{xyz[2]}\n" for t in range(4)))
    return path


@pytest.fixture(scope="module")
def circle_runs(tmp_path_factory) -> EvalResult:
    """The built-in circle at 1.5 m/s, 30 s, d = 3 m, from three clock angles, plus a hover run
    (a stationary CSV target, d = 2 m), in one batch: a batch of four costs little more than
    one run, because the step is Python-dispatch bound."""
    still = _stationary_csv(tmp_path_factory.mktemp("follower"))
    specs = [RunSpec("circle", 1.5, 3.0, p, 30.0) for p in PERSPECTIVES_DEG]
    return evaluate(FollowerPolicy(), specs + [RunSpec(str(still), 1.0, 2.0, 0.0, 30.0)])


@pytest.mark.parametrize("index", range(len(PERSPECTIVES_DEG)))
def test_tracks_the_circle_for_30_s(circle_runs: EvalResult, index: int) -> None:
    run = circle_runs.summary()[index]
    assert run["perspective_deg"] == PERSPECTIVES_DEG[index]
    assert run["mae"]["e_d"] < 0.3 and run["lost_fraction"] == 0.0, run
    assert not circle_runs.lost[index].any()
    # Not only on average: the distance error stays within 0.3 m and the target near the
    # image centre horizontally at every step.
    assert abs(circle_runs.e_d[index]).max() < 0.3
    assert abs(circle_runs.e_h[index]).max() < 0.1


def test_the_circle_target_really_moves(circle_runs: EvalResult) -> None:
    assert circle_runs.e_d.shape == (4, 1000)  # 30 s / 30 ms
    # 1.5 m/s * 0.03 s = 0.045 m per step; 1000 steps = 45 m of path = 2.4 laps of 2 pi 3 m.
    step = circle_runs.target_pos_w[0, 1:] - circle_runs.target_pos_w[0, :-1]
    step_m = (step**2).sum(-1) ** 0.5
    assert abs(step_m - 0.045).max() < 1e-3
    assert abs(step_m.sum() - 999 * 0.045) < 0.05


def test_hovers_at_distance_d_from_a_stationary_target(circle_runs: EvalResult) -> None:
    run = circle_runs.summary()[3]
    # Clock angle 0 of a target at rest (heading 0) puts the drone +x of it: (1 + 2, -2, 1.5).
    # It starts at d = 2 m and stays there, facing the target, for 30 s.
    assert run["distance"] == 2.0
    assert run["mae"]["e_d"] < 0.02 and run["lost_fraction"] == 0.0
    assert abs(circle_runs.drone_pos_w[3] - [3.0, -2.0, 1.5]).max() < 0.05
    assert abs(circle_runs.e_h[3]).max() < 0.02 and abs(circle_runs.e_v[3]).max() < 0.05


def test_settles_at_distance_d_from_an_off_distance_start(tmp_path) -> None:
    # Start 5 m (agent 0) and 1.5 m (agent 1) from a stationary target with d = 3 m: the drones
    # close in / back off to 3 m and stop.
    target = load_csv_path(_stationary_csv(tmp_path))
    task = TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=2), target=target)
    state, obs = task.reset_at(torch.tensor([0.0, 135.0]), torch.tensor([5.0, 1.5]))
    policy = FollowerPolicy(FollowerConfig())
    policy.reset(task, state)
    with torch.no_grad():
        for _ in range(120):  # 3.6 s; position loop wn = 2 rad/s, zeta = 3/(2*2) = 0.75
            res = task.step(state, policy.act(task, state, obs), auto_reset=False)
            assert not (res.terminated | res.truncated).any()
            state, obs = res.state, res.obs
    e_h, e_v, e_d, lost = task.metrics(state)
    assert e_d.abs().max() < 0.01 and not lost.any()
    assert state.quad.vel_w.norm(dim=-1).max() < 0.01
    # Same bearing as at the start (the follower moves along the line of sight).
    rel = task.target_state(state.time_s).pos_w - state.quad.pos_w
    bearing = torch.atan2(-rel[:, 1], -rel[:, 0])
    assert torch.allclose(bearing, torch.tensor([0.0, math.radians(135.0)]), atol=1e-2)
    # And it faces the target, level with it.
    yaw_err = yaw_of(state.quad.quat_wxyz) - torch.atan2(rel[:, 1], rel[:, 0])
    assert torch.atan2(torch.sin(yaw_err), torch.cos(yaw_err)).abs().max() < 1e-2
    assert rel[:, 2].abs().max() < 0.05 and e_h.abs().max() < 0.02
