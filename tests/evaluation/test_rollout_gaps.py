"""evaluate()'s own contract, each part by hand: its error lines, the default seed, the series'
dtypes, the progress display, what a policy's reset() is given, padding to whole blocks, the
distance schedule step by step, the training-only settings a policy's task is stripped of, start
tilts and one noise stream per run (the mutation survivors of evaluation/rollout.py,
docs/testing.md).

Runs are short (0.03 s = 1 control step to 0.3 s = 10 steps); the policies are hand-made.
"""

import numpy as np
import pytest
import torch

from stabletracker.baselines.follower import FollowerPolicy
from stabletracker.errors import ConfigError
from stabletracker.evaluation import rollout
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task import TaskConfig


class Hover:
    """Holds the hover command (no body rates); records what the evaluator hands it."""

    name = "hover"
    obs_keys: dict = {}  # noqa: RUF012 - the Policy protocol (never mutated)

    def __init__(self, batch_block: int = 1) -> None:
        self.batch_block = batch_block
        self.reset_args: tuple | None = None
        self.acts: list[tuple] = []  # (task, state, obs) of every call

    def reset(self, task, state) -> None:
        self.reset_args = (task, state)

    def act(self, task, state, obs: torch.Tensor) -> torch.Tensor:
        self.acts.append((task, state, obs))
        return task.quad.hover_action.expand(obs.shape[0], 4)


class NoisyFollower(FollowerPolicy):
    """The follower plus a term of the (noisy) observation, so that the seed shows in its actions."""

    name = "noisy-follower"

    def act(self, task, state, obs: torch.Tensor) -> torch.Tensor:
        nudge = torch.zeros_like(obs[:, :4])
        nudge[:, 1:] = 0.2 * obs[:, 10:13]
        return (super().act(task, state, obs) + nudge).clamp(-1.0, 1.0)


def test_the_error_lines_are_the_documented_ones() -> None:
    """One line naming the problem, word for word (the CLI prints it after "error: ")."""
    with pytest.raises(ConfigError, match=r"^no evaluation runs given$"):
        evaluate(FollowerPolicy(), [])
    mixed = [RunSpec("circle", 1.0, duration_s=0.3), RunSpec("8", 1.0, duration_s=0.6)]
    with pytest.raises(ConfigError, match=r"^all runs of one evaluation batch need the same duration$"):
        evaluate(FollowerPolicy(), mixed)


def test_the_default_seed_is_zero_and_the_series_are_float64() -> None:
    """``seed`` defaults to 0: the same noise as seed=0, not seed=1's. Every series is float64
    (the task computes in float32), ``lost`` stays bool."""
    specs = [RunSpec("D", 1.0, 3.0, 270.0, 0.3)]
    default = evaluate(NoisyFollower(), specs)
    assert np.array_equal(default.actions, evaluate(NoisyFollower(), specs, seed=0).actions)
    assert not np.array_equal(default.actions, evaluate(NoisyFollower(), specs, seed=1).actions)
    for name in default.series_names():
        expected = np.bool_ if name == "lost" else np.float64
        assert getattr(default, name).dtype == expected, name


class _FakeProgress:
    made: list["_FakeProgress"] = []  # noqa: RUF012 - test bookkeeping

    def __init__(self, desc: str, total: int, initial: int = 0, unit: str = "step") -> None:
        self.desc, self.total, self.updates, self.closed = desc, total, [], 0
        _FakeProgress.made.append(self)

    def update(self, k: int) -> None:
        self.updates.append(k)

    def close(self) -> None:
        self.closed += 1


def test_the_progress_display_counts_each_control_step_once(monkeypatch) -> None:
    """No display unless asked; with ``progress=True`` one, named after the policy and the runs
    (not the padded batch), over the run's control steps, advanced by 1 per step, closed once."""
    monkeypatch.setattr(rollout, "Progress", _FakeProgress)
    _FakeProgress.made = []
    specs = [RunSpec("circle", 1.0, 3.0, 0.0, 0.3), RunSpec("8", 1.0, 3.0, 90.0, 0.3)]
    evaluate(Hover(batch_block=4), specs)
    assert _FakeProgress.made == []
    evaluate(Hover(batch_block=4), specs, progress=True)
    (bar,) = _FakeProgress.made
    assert (bar.desc, bar.total) == ("eval hover (2 runs)", 10)
    assert bar.updates == [1] * 10 and bar.closed == 1


def test_reset_is_given_the_task_and_the_start_state() -> None:
    """reset(task, state) gets the task that act() then flies and the runs' start: clock 0, each
    run's desired distance, the drone that far from its target."""
    probe = Hover()
    evaluate(probe, [RunSpec("circle", 1.0, 3.0, 0.0, 0.06), RunSpec("8", 1.5, 1.5, 90.0, 0.06)])
    task, state = probe.reset_args
    assert all(t is task for t, _, _ in probe.acts)
    assert probe.acts[0][1] is state  # the first act sees the start state itself
    assert torch.equal(state.time_s, torch.zeros(2)) and torch.equal(state.distance_m, torch.tensor([3.0, 1.5]))
    gap = (task.target_state(state.time_s).pos_w - state.quad.pos_w).norm(dim=-1)
    assert torch.allclose(gap, torch.tensor([3.0, 1.5]), atol=1e-5)


def test_a_policy_batch_is_padded_to_whole_blocks_and_cut_back() -> None:
    """batch_block 4: one run and three runs are both flown as 4 rows (copies of the first run),
    and the result holds the runs asked for only."""
    for n in (1, 3):
        probe = Hover(batch_block=4)
        specs = [RunSpec("circle", 1.0, 3.0, 90.0 * i, 0.06) for i in range(n)]
        result = evaluate(probe, specs)
        assert {obs.shape[0] for _, _, obs in probe.acts} == {4}
        assert result.e_h.shape == (n, 2) and result.drone_pos_w.shape == (n, 2, 3)


def test_a_one_step_run() -> None:
    """0.03 s is one control step: a valid run (the task's time limit is the run plus one step)."""
    result = evaluate(FollowerPolicy(), [RunSpec("circle", 1.0, 3.0, 0.0, 0.03)])
    assert result.e_h.shape == (1, 1) and result.desired_distance_m.tolist() == [[3.0]]


def test_scheduled_distances_are_in_force_from_their_control_step() -> None:
    """Control step k runs from t = k dt (dt 0.03 s): a change at 0.06 s = 2 dt exactly is in force
    from step 2, one at 0.07 s from step 3 (the first step starting at or after it). Back to back
    (3 -> 2 -> 3 m) the second change counts as well. The follower holds each d (its state)."""
    assert 2 * 0.03 == 0.06  # the schedule time is exactly step 2's start
    spec = RunSpec("circle", 1.0, 3.0, 180.0, 0.3, distance_schedule=((0.06, 2.0), (0.07, 3.0), (0.2, 4.5)))
    result = evaluate(FollowerPolicy(), [spec])
    # 0.2 s lies between steps 6 (0.18 s) and 7 (0.21 s): 4.5 m from step 7 on.
    assert result.desired_distance_m[0].tolist() == [3.0, 3.0, 2.0, 3.0, 3.0, 3.0, 3.0, 4.5, 4.5, 4.5]
    # e_d is measured against the d in force: range minus d.
    rng = np.linalg.norm(result.target_pos_w[0] - result.drone_pos_w[0], axis=-1)
    np.testing.assert_allclose(result.e_d[0], rng - result.desired_distance_m[0], atol=1e-5)


def test_a_schedule_entry_at_the_start_gives_one_distance_for_the_whole_run() -> None:
    """A single change at t = 0 is in force from the first step on: the d in force never changes
    during the run. (Which d that is: the test below.)"""
    spec = RunSpec("circle", 1.0, 3.0, 0.0, 0.3, distance_schedule=((0.0, 2.0),))
    d = evaluate(FollowerPolicy(), [spec]).desired_distance_m[0]
    assert np.all(d == d[0]), d


def test_a_schedule_entry_at_time_zero_is_the_distance_of_the_first_step() -> None:
    """RunSpec allows schedule times in [0, duration); the entry at 0 is the d of step 0 on (it
    was once ignored: the run flew distance_m throughout)."""
    spec = RunSpec("circle", 1.0, 3.0, 0.0, 0.3, distance_schedule=((0.0, 2.0),))
    assert evaluate(FollowerPolicy(), [spec]).desired_distance_m[0].tolist() == [2.0] * 10


def test_a_policys_training_distance_changes_are_not_flown() -> None:
    """A policy trained with random mid-episode changes of d (a range and a rate, like the
    distance presets) is evaluated at the runs' own d: no change at all, here at 5 changes/s."""
    trained = TaskConfig(distance_range_m=(1.0, 6.0), distance_changes_per_s=5.0)
    result = evaluate(FollowerPolicy(), [RunSpec("circle", 1.0, 3.0, 0.0, 0.3)], task_cfg=trained)
    assert result.desired_distance_m.tolist() == [[3.0] * 10]


def _tilt_deg(quat_wxyz: torch.Tensor) -> torch.Tensor:
    """Angle between the body z axis and the world z axis: cos = 1 - 2 (x^2 + y^2)."""
    x, y = quat_wxyz[:, 1].double(), quat_wxyz[:, 2].double()
    return torch.rad2deg(torch.acos((1 - 2 * (x**2 + y**2)).clamp(-1.0, 1.0)))


def test_each_run_starts_with_its_own_tilt() -> None:
    """start_tilt_deg banks each run's start by that angle, also a small one (1 deg); a level
    run in the same batch stays level."""
    for tilts in ((1.0,), (30.0, 0.0)):
        probe = Hover()
        evaluate(probe, [RunSpec("circle", 1.0, 3.0, 90.0 * i, 0.03, t) for i, t in enumerate(tilts)])
        start = probe.reset_args[1]
        np.testing.assert_allclose(_tilt_deg(start.quad.quat_wxyz).numpy(), tilts, atol=0.01)


def test_each_run_draws_its_own_observation_noise() -> None:
    """Two runs that differ only in d face the same way, so equal keys would give them the same
    noise: each run's stream is its own (keyed by the run), here at the start observation."""
    probe = Hover()
    evaluate(probe, [RunSpec("circle", 1.0, 3.0, 0.0, 0.03), RunSpec("circle", 1.0, 2.0, 0.0, 0.03)], seed=4)
    task, state, obs = probe.acts[0]
    noise = obs - task.observe(state, noise=False)  # the relative target position and velocity rows
    assert noise[:, 10:16].abs().max() > 1e-3  # there is noise (sigma 0.02 m, 0.05 m/s)
    assert not torch.allclose(noise[0], noise[1], atol=1e-4)


def test_a_schedule_entry_at_time_zero_is_a_step_from_the_start_distance() -> None:
    """Its response is reported as every other change of d: from the start distance at t = 0."""
    spec = RunSpec("circle", 1.0, 3.0, 0.0, 3.0, distance_schedule=((0.0, 2.0),))
    (change,) = evaluate(FollowerPolicy(), [spec]).summary()[0]["distance_response"]
    assert (change["t_s"], change["from_m"], change["to_m"]) == (0.0, 3.0, 2.0)
    assert change["rise_s"] is not None and change["rise_s"] > 0  # the range had to close 1 m
