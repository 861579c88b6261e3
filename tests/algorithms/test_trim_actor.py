"""The actor's vertical trim (GaussianActor.set_trim): the observation it feeds the network is the
task's observation of a target lowered by the interpolated shift, faded out with the target's
speed; no trim is no change; the policy file carries it and only it (not the state dict)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
from stabletracker.dynamics import QuadState
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.task import ACT_DIM, TaskConfig
from stabletracker.task.observation import observation

OBS18 = 18


def _actor(obs_dim: int = OBS18) -> GaussianActor:
    torch.manual_seed(0)
    actor = GaussianActor(obs_dim, ACT_DIM, (32, 32))
    with torch.no_grad():  # a non-trivial network, as after training
        actor.norm.update(torch.randn(400, obs_dim) * 2 + 0.5)
        actor.net[-1].weight.normal_(0, 0.3)
    return actor


def _scene(n: int, target_speed_mps: float, distance_m: torch.Tensor):
    """n drones hovering-ish at random attitudes and velocities, targets 1-5 m away moving at
    ``target_speed_mps``; the task's 18-number observation and the pieces it came from."""
    g = torch.Generator().manual_seed(3)
    quat = torch.nn.functional.normalize(torch.randn(n, 4, generator=g) * 0.2 + torch.tensor([1.0, 0, 0, 0]), dim=-1)
    vel = torch.randn(n, 3, generator=g)
    quad = QuadState(torch.zeros(n, 3), quat, vel, torch.randn(n, 3, generator=g) * 0.1,
                     torch.zeros(n, 4), torch.zeros(n, 0, 4), torch.zeros(n, 3), torch.zeros(n, 3))  # fmt: skip
    tgt_pos = torch.randn(n, 3, generator=g) * 2 + torch.tensor([3.0, 0.0, 0.3])
    direction = torch.nn.functional.normalize(torch.randn(n, 3, generator=g) * torch.tensor([1, 1, 0.0]), dim=-1)
    tgt_vel = direction * target_speed_mps
    obs = observation(quad, tgt_pos, tgt_vel, None, distance_m, "heading")
    return quad, tgt_pos, tgt_vel, obs


def test_the_shift_interpolates_in_d_and_holds_beyond_the_points() -> None:
    actor = _actor()
    actor.set_trim([1.0, 3.0, 6.0], [0.1, 0.3, 0.0])
    obs = torch.zeros(6, OBS18)
    obs[:, 16] = torch.tensor([0.5, 1.0, 2.0, 3.0, 4.5, 8.0])
    expected = torch.tensor([0.1, 0.1, 0.2, 0.3, 0.15, 0.0])
    torch.testing.assert_close(actor.trim_shift(obs), expected, rtol=0, atol=1e-6)
    # One point, or an actor without d in its observation: a constant.
    actor.set_trim([3.0], [0.25])
    torch.testing.assert_close(actor.trim_shift(obs), torch.full((6,), 0.25))
    paper = _actor(16)
    paper.set_trim([1.0, 3.0], [0.1, 0.3])  # no d observed: the first point's shift
    torch.testing.assert_close(paper.trim_shift(torch.zeros(2, 16)), torch.full((2,), 0.1))


def test_the_trimmed_input_is_the_observation_of_a_lowered_target() -> None:
    d = torch.tensor([1.0, 2.0, 3.5, 4.5, 6.0, 2.5])
    quad, tgt_pos, tgt_vel, obs = _scene(6, 1.0, d)
    actor = _actor()
    actor.set_trim([1.0, 3.0, 6.0], [0.05, 0.2, 0.6])
    shift = actor.trim_shift(obs)
    lowered = observation(quad, tgt_pos - shift[:, None] * torch.tensor([0.0, 0.0, 1.0]), tgt_vel, None, d, "heading")
    torch.testing.assert_close(actor._trimmed(obs), lowered, rtol=0, atol=1e-5)  # range error recomputed too
    untrimmed = _actor()
    torch.testing.assert_close(actor.mean_pre_tanh(obs), untrimmed.mean_pre_tanh(lowered), rtol=0, atol=1e-5)
    assert not torch.allclose(actor.mean_pre_tanh(obs), untrimmed.mean_pre_tanh(obs), atol=1e-4)


@pytest.mark.parametrize(("speed_mps", "fraction"), [(0.5, 1.0), (1.5, 1.0), (2.0, 0.5), (2.5, 0.0), (3.0, 0.0)])
def test_the_trim_fades_with_the_observed_target_speed(speed_mps: float, fraction: float) -> None:
    d = torch.full((5,), 3.0)
    _, _, _, obs = _scene(5, speed_mps, d)
    actor = _actor()
    actor.set_trim([3.0], [0.2], [1.5, 2.5])
    torch.testing.assert_close(actor.trim_shift(obs), torch.full((5,), 0.2 * fraction), rtol=0, atol=1e-5)
    if fraction == 0.0:  # a fast target: exactly the untrimmed actor
        assert torch.equal(actor.mean_pre_tanh(obs), _actor().mean_pre_tanh(obs))


def test_no_trim_changes_nothing_and_bad_trims_are_refused() -> None:
    actor, plain = _actor(), _actor()
    obs = torch.randn(7, OBS18)
    actor.set_trim([3.0], [0.4])
    actor.set_trim([], [])  # removed again
    assert torch.equal(actor.mean_pre_tanh(obs), plain.mean_pre_tanh(obs))
    for args in (([1.0, 2.0], [0.1]), ([2.0, 1.0], [0.1, 0.2]), ([1.0], [float("nan")]),
                 ([1.0], [0.1], [2.5, 1.5]), ([1.0], [0.1], [1.0])):  # fmt: skip
        with pytest.raises(ConfigError, match="trim"):
            actor.set_trim(*args)


def test_the_policy_file_carries_the_trim_and_the_state_dict_does_not(tmp_path: Path) -> None:
    actor = _actor()
    cfg = TaskConfig(obs_distance=True, obs_attitude="heading")
    save_policy(tmp_path / "plain.pt", actor, "shac", (32, 32), True, cfg)
    assert "trim" not in load_checkpoint(tmp_path / "plain.pt")
    assert LearnedPolicy.load(tmp_path / "plain.pt").actor.trim_shift_m.numel() == 0
    actor.set_trim([1.0, 6.0], [0.0, 0.4], [1.5, 2.5])
    assert not any("trim" in k for k in actor.state_dict())  # training checkpoints stay as they were
    save_policy(tmp_path / "trimmed.pt", actor, "shac", (32, 32), True, cfg)
    data = load_checkpoint(tmp_path / "trimmed.pt")
    assert data["trim"] == {"distance_m": [1.0, 6.0], "shift_m": [0.0, pytest.approx(0.4)], "fade_mps": [1.5, 2.5]}
    loaded = LearnedPolicy.load(tmp_path / "trimmed.pt").actor
    obs = torch.randn(9, OBS18).abs() * torch.tensor([0.2] * 16 + [3.0, 1.0])
    assert torch.equal(loaded(obs), actor.eval()(obs))
    # A malformed trim is one line naming the problem.
    save_atomic({**{k: v for k, v in data.items() if k != "format_version"}, "trim": {"shift_m": [0.1]}},
                tmp_path / "bad.pt")  # fmt: skip
    with pytest.raises(StableTrackerError, match="policy trim is malformed"):
        LearnedPolicy.load(tmp_path / "bad.pt")


def test_the_range_trim_asks_for_another_distance_consistently() -> None:
    """The range trim moves the observed d by r (interpolated in d, faded by speed like the
    vertical trim) and the range error by -r: the actor sees exactly the observation of the same
    scene flown for d + r, target lowered by the vertical trim."""
    d = torch.tensor([1.0, 2.0, 3.5, 4.5, 6.0, 2.5])
    quad, tgt_pos, tgt_vel, obs = _scene(6, 1.0, d)
    actor = _actor()
    actor.set_trim([1.0, 3.0, 6.0], [0.05, 0.2, 0.6], None, [-0.2, 0.1, 0.4])
    r = actor.trim_range(obs)
    torch.testing.assert_close(r, torch.tensor([-0.2, -0.05, 0.15, 0.25, 0.4, 0.025]), rtol=0, atol=1e-6)
    lowered = tgt_pos - actor.trim_shift(obs)[:, None] * torch.tensor([0.0, 0.0, 1.0])
    asked = observation(quad, lowered, tgt_vel, None, d + r, "heading")
    torch.testing.assert_close(actor._trimmed(obs), asked, rtol=0, atol=1e-5)
    fast = _scene(6, 3.0, d)[3]  # past the fade: no range trim either
    actor.set_trim([1.0, 3.0, 6.0], [0.05, 0.2, 0.6], [1.5, 2.5], [-0.2, 0.1, 0.4])
    torch.testing.assert_close(actor.trim_range(fast), torch.zeros(6))
    for bad in ([0.1], [0.1, float("inf"), 0.0]):
        with pytest.raises(ConfigError, match="range_m"):
            actor.set_trim([1.0, 3.0, 6.0], [0.0, 0.0, 0.0], None, bad)


def test_the_policy_file_carries_the_range_trim(tmp_path: Path) -> None:
    actor = _actor()
    cfg = TaskConfig(obs_distance=True, obs_attitude="heading")
    actor.set_trim([1.0, 6.0], [0.0, 0.4], [1.5, 2.5], [0.1, -0.3])
    save_policy(tmp_path / "ranged.pt", actor, "shac", (32, 32), True, cfg)
    assert load_checkpoint(tmp_path / "ranged.pt")["trim"]["range_m"] == [pytest.approx(0.1), pytest.approx(-0.3)]
    loaded = LearnedPolicy.load(tmp_path / "ranged.pt").actor
    obs = torch.randn(9, OBS18).abs() * torch.tensor([0.2] * 16 + [3.0, 1.0])
    assert torch.equal(loaded(obs), actor.eval()(obs))
    actor.set_trim([1.0, 6.0], [0.0, 0.4], [1.5, 2.5])  # without it, another flight
    assert not torch.allclose(loaded(obs), actor(obs), atol=1e-4)
