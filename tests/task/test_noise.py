"""Counter-based per-agent noise: a pure function of (key, step, stream), with the moments and
independence a Gaussian stream needs, and evaluation runs that see the same noise in any batch."""

from __future__ import annotations

import torch

from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.noise import key_of, normal, uniform

N = 100_000


def _keys(n: int = N) -> torch.Tensor:
    return key_of("test") + torch.arange(n, dtype=torch.long)


def test_same_counter_same_numbers_whatever_the_batch() -> None:
    k, s = _keys(), torch.zeros(N, dtype=torch.long)
    batch = normal(k, s, 0, 6)
    assert torch.equal(normal(k[7:8], s[7:8], 0, 6), batch[7:8])  # one agent alone
    assert torch.equal(normal(k.flip(0), s, 0, 6), batch.flip(0))  # any order
    assert not torch.equal(normal(k, s + 1, 0, 6), batch) and not torch.equal(normal(k, s, 1, 6), batch)


def test_moments_and_independence() -> None:
    # 1e5 samples: the mean has std 1/sqrt(1e5) = 0.0032, so |mean| < 0.02 is a 6-sigma bound;
    # correlations between lanes, neighbouring keys, steps and streams likewise |r| < 0.02.
    k, s = _keys(), torch.zeros(N, dtype=torch.long)
    z = normal(k, s, 0, 6)
    assert z.mean(0).abs().max() < 0.02 and (z.std(0) - 1).abs().max() < 0.02
    u = uniform(k, s, 2, 4)
    assert 0 < u.min() and u.max() < 1 and (u.mean(0) - 0.5).abs().max() < 0.01
    others = [z[:, 1], z[:, 3], torch.roll(z[:, 0], 1), normal(k, s + 1, 0, 1)[:, 0], normal(k, s, 1, 1)[:, 0]]
    r = torch.corrcoef(torch.stack([z[:, 0], *others]))[0, 1:]
    assert r.abs().max() < 0.02, r


def test_keys_are_stable_and_distinct() -> None:
    assert key_of("eval", 0, "spec") == key_of("eval", 0, "spec") != key_of("eval", 1, "spec")
    assert -(2**63) <= key_of(1) < 2**63


def test_task_noise_comes_from_the_state_counters_and_reseed_restarts_it() -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=3)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(4))
    state, obs = task.reset()
    noisy = obs - task.observe(state, noise=False)
    assert torch.equal(task.observe(state) - task.observe(state, noise=False), noisy)  # pure: no draw consumed
    res = task.step(state, task.quad.hover_action.expand(6, 4))
    assert torch.equal(res.state.noise_step, torch.ones(6, dtype=torch.long))
    assert torch.equal(res.state.noise_key, state.noise_key)
    keys = task.agent_keys.clone()
    task.reseed(4)
    first = task.agent_keys.clone()
    task.reseed(4)
    assert torch.equal(task.agent_keys, first)
    task.reseed(5)
    assert not torch.equal(task.agent_keys, first) and keys.shape == first.shape
