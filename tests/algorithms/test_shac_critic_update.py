"""The critic update by hand: it regresses towards the TD(lambda) targets (not away from them), in
minibatches that split each pass over the window's rows exactly, skipping only a non-finite
minibatch, and reports the mean of the minibatch losses it took."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from stabletracker.algorithms.shac import SHAC, preset


def _algo(**kw) -> SHAC:
    return SHAC(dataclasses.replace(preset("tiny"), **kw), seed=0)


class _Recorder(torch.nn.Module):
    """Wraps the critic and records the rows of every minibatch it is called on."""

    def __init__(self, critic: torch.nn.Module) -> None:
        super().__init__()
        self.inner, self.batches = critic, []

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.batches.append(x.detach().clone())
        return self.inner(x)


def _window(algo: SHAC, t: int = 4, reward: float = 1.0):
    n, d = algo.task.num_agents, algo.task.cfg.obs_dim
    obs = torch.randn(t, n, d, generator=torch.Generator().manual_seed(1))
    rew = torch.full((t, n), reward)
    return obs, rew, torch.zeros(t, n), torch.ones(t, n, dtype=torch.bool)  # every step cut: target = reward


def test_minibatches_split_each_pass_exactly_and_a_nan_minibatch_is_skipped_alone() -> None:
    algo = _algo(critic_iterations=3, critic_minibatches=4)
    rec = _Recorder(algo.critic)
    algo.critic = rec
    obs, rew, val, cut = _window(algo, t=6)  # 6 steps x 4 agents = 24 rows -> 4 minibatches of 6
    algo._update_critic(obs, rew, val, cut)
    rows = algo.actor.norm(obs).reshape(-1, obs.shape[-1])
    assert [b.shape[0] for b in rec.batches] == [6] * 12
    for k in range(3):  # each pass visits every row exactly once
        seen = torch.cat(rec.batches[4 * k : 4 * k + 4])
        assert torch.equal(seen.sort(0).values, rows.sort(0).values)
    # One NaN reward: exactly one minibatch per pass is non-finite and skipped; the others step.
    algo = _algo(critic_iterations=3, critic_minibatches=4)
    steps = []
    step = algo.critic_opt.step
    algo.critic_opt.step = lambda *a, **k: (steps.append(1), step(*a, **k))[1]  # type: ignore[method-assign]
    obs, rew, val, cut = _window(algo)
    rew[2, 1] = float("nan")
    algo._update_critic(obs, rew, val, cut)
    assert len(steps) == 3 * 3
    assert all(torch.isfinite(p).all() for p in algo.critic.parameters())


def test_the_critic_moves_towards_the_targets_and_reports_the_mean_minibatch_loss() -> None:
    # Frozen (lr 0): every minibatch loss is mean((V - 5)^2) over its rows; the report is their mean.
    frozen = _algo(critic_iterations=2, critic_minibatches=4, critic_lr=0.0)
    obs, rew, val, cut = _window(frozen, reward=5.0)
    with torch.no_grad():
        v = frozen.critic(frozen.actor.norm(obs).reshape(-1, obs.shape[-1]))
    per_batch = []
    rec = _Recorder(frozen.critic)
    frozen.critic = rec
    loss = frozen._update_critic(obs, rew, val, cut)
    for b in rec.batches:
        with torch.no_grad():
            per_batch.append(float((rec.inner(b) - 5.0).pow(2).mean()))
    assert loss == pytest.approx(sum(per_batch) / len(per_batch), rel=1e-6)
    assert loss == pytest.approx(float((v - 5.0).pow(2).mean()), rel=1e-5)  # equal-size minibatches
    # Learning: the mean value approaches the targets of 5.
    algo = _algo(critic_iterations=40, critic_minibatches=2, critic_lr=1e-2)
    obs, rew, val, cut = _window(algo, reward=5.0)
    x = algo.actor.norm(obs).reshape(-1, obs.shape[-1])
    with torch.no_grad():
        before = float((algo.critic(x) - 5.0).abs().mean())
    algo._update_critic(obs, rew, val, cut)
    with torch.no_grad():
        after = float((algo.critic(x) - 5.0).abs().mean())
    assert after < 0.25 * before


def test_a_one_step_window_bootstraps_once() -> None:
    from stabletracker.algorithms.shac import td_lambda_targets

    g = td_lambda_targets(torch.tensor([[2.0]]), torch.tensor([[4.0]]), torch.tensor([[True]]), gamma=0.5, lam=0.5)
    assert g.tolist() == [[2.0 + 0.5 * 4.0]]


def test_a_single_minibatch_reports_its_own_loss() -> None:
    algo = _algo(critic_iterations=1, critic_minibatches=1, critic_lr=0.0)
    obs, rew, val, cut = _window(algo, reward=2.0)
    with torch.no_grad():
        v = algo.critic(algo.actor.norm(obs).reshape(-1, obs.shape[-1]))
    assert algo._update_critic(obs, rew, val, cut) == pytest.approx(float((v - 2.0).pow(2).mean()), rel=1e-6)
