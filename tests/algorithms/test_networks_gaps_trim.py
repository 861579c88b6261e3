"""The actor's trim (GaussianActor.set_trim and the observation it feeds its network), beyond
tests/algorithms/test_trim_actor.py: the refusals' one-line messages at their limits, a two-point
trim and the fade's slope, an actor without d in its observation, any batch shape, float64
observations, and a fresh actor holding exactly the empty trim that removing one leaves."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_trim_actor import _actor  # a non-trivial network, as after training

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import trim_record
from stabletracker.errors import ConfigError
from stabletracker.task import ACT_DIM
from stabletracker.task.reward import safe_norm

TRIM_NAMES = ("trim_distance_m", "trim_shift_m", "trim_fade_mps", "trim_range_m")


def _obs(n: int, obs_dim: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """n observations: velocities ~1 m/s (the fade matters), the target 1-4 m away, d 0.5-8 m."""
    g = torch.Generator().manual_seed(5)
    obs = torch.randn(n, obs_dim, generator=g, dtype=torch.float64)
    obs[:, 10:13] = obs[:, 10:13] + torch.tensor([2.0, 0.0, 0.5], dtype=torch.float64)
    if obs_dim > 16:
        obs[:, 16] = torch.linspace(0.5, 8.0, n, dtype=torch.float64)
    return obs.to(dtype)


def test_refused_trims_say_which_limit_in_one_line() -> None:
    actor = GaussianActor(18, ACT_DIM, (8,))
    for d in ([1.0, 1.0], [1.0, 3.0, 2.0], [1.0, 3.0, 3.0]):  # repeated, or not increasing after the first
        shifts = [0.1] * len(d)
        with pytest.raises(ConfigError) as info:
            actor.set_trim(d, shifts)
        assert str(info.value) == f"trim distances must be finite and increasing, shifts finite: {d}, {shifts}"
    for fade in ([1.5, 1.5], [-0.5, 1.0]):  # full == zero, or a negative speed
        with pytest.raises(ConfigError) as info:
            actor.set_trim([3.0], [0.2], fade)
        assert str(info.value) == f"trim fade must be two speeds 0 <= full < zero (m/s), got {fade}"
    for fade in ([0.0, 1.0], [0.5, 2.5]):  # the whole shift only at standstill, or up to 0.5 m/s
        actor.set_trim([3.0], [0.2], fade)
        assert actor.trim_fade_mps.tolist() == fade
    assert actor.trim_distance_m.tolist() == [3.0]


def test_a_two_point_trim_interpolates_and_the_fade_is_linear_between_its_speeds() -> None:
    actor = GaussianActor(18, ACT_DIM, (8,))
    actor.set_trim([1.0, 3.0], [0.1, 0.3])
    obs = torch.zeros(4, 18)
    obs[:, 16] = torch.tensor([0.5, 1.5, 2.0, 4.0])
    torch.testing.assert_close(actor.trim_shift(obs), torch.tensor([0.1, 0.15, 0.2, 0.3]), rtol=0, atol=1e-6)
    actor.set_trim([3.0], [0.2], [1.0, 3.0])
    speed = torch.tensor([0.5, 2.0, 2.5, 3.5])
    obs = torch.zeros(4, 18)
    obs[:, 0], obs[:, 13] = speed / 2, speed / 2  # the target's speed: own velocity + relative velocity
    torch.testing.assert_close(actor.trim_shift(obs), 0.2 * torch.tensor([1.0, 0.5, 0.25, 0.0]), rtol=0, atol=1e-6)


def test_a_trimmed_actor_without_d_sees_only_the_target_lowered() -> None:
    actor, plain = _actor(16), _actor(16)
    actor.set_trim([3.0], [0.25])
    obs = _obs(5, 16)
    lowered = obs.clone()
    lowered[:, 12] -= 0.25
    assert torch.equal(actor._trimmed(obs), lowered)
    torch.testing.assert_close(actor(obs), plain(lowered), rtol=0, atol=1e-6)
    assert not torch.allclose(actor(obs), plain(obs), atol=1e-4)


TRIMS = {
    "one_point": ([3.0], [0.25], None, None),
    "three_points_fade": ([1.0, 3.0, 6.0], [0.05, 0.2, 0.6], [1.0, 3.0], None),
    "three_points_fade_range": ([1.0, 3.0, 6.0], [0.05, 0.2, 0.6], [1.0, 3.0], [-0.2, 0.1, 0.4]),
}


@pytest.mark.parametrize("trim", sorted(TRIMS))
@pytest.mark.parametrize("obs_dim", [16, 18, 28])  # the paper's, with d, with one history row
def test_a_trimmed_actor_treats_each_row_alike_whatever_the_batch_shape(obs_dim: int, trim: str) -> None:
    actor = _actor(obs_dim)
    actor.set_trim(*TRIMS[trim])
    obs = _obs(6, obs_dim)
    flat = actor._trimmed(obs)
    assert flat.shape == (6, obs_dim)
    assert actor.trim_shift(obs).shape == actor.trim_range(obs).shape == (6,)
    if obs_dim > 16:  # the range error was recomputed for the lowered target
        assert not torch.allclose(flat[:, 17], obs[:, 17], atol=1e-4)
    grid = obs.reshape(2, 3, obs_dim)
    assert actor.trim_shift(grid).shape == actor.trim_range(grid).shape == (2, 3)
    torch.testing.assert_close(actor._trimmed(grid), flat.reshape(2, 3, obs_dim), rtol=0, atol=1e-6)
    torch.testing.assert_close(actor(grid), actor(obs).reshape(2, 3, ACT_DIM), rtol=0, atol=1e-6)


def test_the_trim_is_held_in_float32_and_evaluated_in_the_observations_dtype() -> None:
    """set_trim keeps float32 numbers whatever float type they come in (numpy's float64 is a
    float): the policy file records the same trim. A float64 observation gets the piecewise-linear
    shift and range of those numbers, faded by speed, computed in float64."""
    d, s, fade, r = [0.1, 3.3, 7.7], [0.05, 0.6, -0.2], [0.3, 2.9], [0.15, -0.35, 0.45]
    actor, from_numpy = GaussianActor(18, ACT_DIM, (8,)), GaussianActor(18, ACT_DIM, (8,))
    actor.set_trim(d, s, fade, r)
    from_numpy.set_trim(*([np.float64(v) for v in values] for values in (d, s, fade, r)))
    as_float32 = {k: [float(np.float32(v)) for v in values] for k, values in
                  {"distance_m": d, "shift_m": s, "fade_mps": fade, "range_m": r}.items()}  # fmt: skip
    assert trim_record(actor) == trim_record(from_numpy) == as_float32
    assert all(getattr(from_numpy, name).dtype == torch.float32 for name in TRIM_NAMES)

    obs = torch.zeros(5, 18, dtype=torch.float64)
    obs[:, 16] = torch.tensor([0.05, 0.7, 2.1, 5.05, 9.0], dtype=torch.float64)  # before, inside, beyond the points
    obs[:, 0] = torch.tensor([0.2, 1.1, 1.7, 2.2, 0.9], dtype=torch.float64)  # target speeds in and below the fade
    speed = safe_norm(obs[:, 0:3] + obs[:, 13:16]).numpy()
    full, zero = as_float32["fade_mps"]
    faded = np.clip((zero - speed) / (zero - full), 0.0, 1.0)
    for got, values in ((actor.trim_shift(obs), "shift_m"), (actor.trim_range(obs), "range_m")):
        want = np.interp(obs[:, 16].numpy(), as_float32["distance_m"], as_float32[values]) * faded
        assert got.dtype == torch.float64
        np.testing.assert_allclose(got.numpy(), want, rtol=0, atol=1e-12)
    actor.set_trim(d, s, fade)  # no range trim: float64 zeros
    none = actor.trim_range(obs)
    assert none.dtype == torch.float64 and torch.equal(none, torch.zeros(5, dtype=torch.float64))


def test_a_fresh_actor_holds_the_empty_trim_that_removing_a_trim_leaves() -> None:
    """No trim until calibrated: empty tensors, registered as buffers (so .to() carries a trim
    along) but not in the state dict; the empty trim record; trim_range zeros."""
    fresh, removed, trimmed = _actor(), _actor(), _actor()
    removed.set_trim([1.0, 3.0], [0.1, 0.2], [1.0, 2.0], [0.1, 0.2])
    removed.set_trim([], [])
    obs = _obs(3, 18)
    for actor in (fresh, removed):
        buffers = dict(actor.named_buffers())
        assert all(name in buffers and buffers[name].numel() == 0 for name in TRIM_NAMES)
        assert not any("trim" in k for k in actor.state_dict())
        assert trim_record(actor) == {"distance_m": [], "shift_m": [], "fade_mps": None}
        assert torch.equal(actor.trim_range(obs), torch.zeros(3))
        assert torch.equal(actor(obs), fresh(obs))
    trimmed.set_trim([1.0, 3.0], [0.1, 0.2], [1.0, 2.0], [0.1, 0.2])
    trimmed.double()
    assert all(getattr(trimmed, name).dtype == torch.float64 for name in TRIM_NAMES)
    assert trimmed.trim_distance_m.tolist() == [1.0, 3.0]
