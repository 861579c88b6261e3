"""The window's terminal values: the target critic runs with the graph live only on the rows whose
V'(s_{t+1}) enters the actor loss (every agent at the window's end, the truncated ones before it),
and the critic's bootstrap values come from one batched pass without a graph. Both must equal
what evaluating V' on every row at every step gives: the same loss, the same actor gradient,
the same buffers (trainer.py, SHAC.rollout_loss)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from stabletracker.algorithms.shac import SHAC, preset
from stabletracker.algorithms.shac import trainer as trainer_mod


def _cfg(**overrides):
    base = preset("tiny")
    # Episodes of 5 steps in an 8-step window: agents are truncated inside the window.
    task = dataclasses.replace(base.task, episode_steps=5)
    return dataclasses.replace(base, task=task, **overrides)


def _dense(self, next_in, needed):
    """The reference: V' on every row, kept where needed (what the trainer did before)."""
    return torch.where(needed, self.target_critic(self.critic_norm(next_in)), torch.zeros(needed.shape[0]))


def _loss_grads_buffers(algo: SHAC):
    loss, buf = algo.rollout_loss()
    algo.actor_opt.zero_grad(set_to_none=True)
    loss.backward()
    grads = [p.grad.clone() for p in algo.actor.parameters() if p.grad is not None]
    return loss.detach(), grads, buf


def _both(monkeypatch, **overrides):
    runs = []
    for live in (None, _dense):
        algo = SHAC(_cfg(**overrides), seed=3)
        if live is not None:
            monkeypatch.setattr(trainer_mod.SHAC, "_live_terminal_value", live)
        runs.append(_loss_grads_buffers(algo))
    return runs


def test_live_rows_only_give_the_dense_loss_and_gradient(monkeypatch) -> None:
    (loss, grads, buf), (loss_ref, grads_ref, _) = _both(monkeypatch)
    truncated_inside = [bool(c.any()) for c in buf.cut[:-1]]
    assert any(truncated_inside)  # the truncation branch ran
    torch.testing.assert_close(loss, loss_ref)
    assert len(grads) == len(grads_ref) > 0
    for g, g_ref in zip(grads, grads_ref, strict=True):
        torch.testing.assert_close(g, g_ref)


@pytest.mark.parametrize("block_rows", [4096, 7])  # one block; blocks of 7 rows, the last one short
def test_the_batched_values_are_the_target_critic_at_each_next_state_and_0_after_a_termination(
    monkeypatch, block_rows: int
) -> None:
    monkeypatch.setattr(trainer_mod, "VALUE_BLOCK_ROWS", block_rows)
    algo = SHAC(_cfg(), seed=3)
    assert (algo.cfg.horizon * algo.task.num_agents) % 7 != 0
    flown = []
    step = algo.task.step

    def step_spy(state, action):
        res = step(state, action)
        if len(flown) == 2:  # agent 0 reported terminated at the third step: its value must be 0 there
            res = res._replace(terminated=res.terminated | (torch.arange(res.terminated.shape[0]) == 0))
        flown.append((res.final_obs.detach(), res.terminated))
        return res

    algo.task.step = step_spy
    _, buf = algo.rollout_loss()
    assert not any(v.requires_grad for v in buf.val)
    for v, (final_obs, terminated) in zip(buf.val, flown, strict=True):
        with torch.no_grad():
            expected = algo.target_critic(algo.critic_norm(final_obs))
        torch.testing.assert_close(v, torch.where(terminated, torch.zeros_like(expected), expected))
        assert (v != 0).any()
    assert any(bool(t.any()) for _, t in flown)  # the zeros were checked somewhere


def test_the_same_with_the_privileged_critic_and_a_recurrent_actor(monkeypatch) -> None:
    (loss, grads, _), (loss_ref, grads_ref, _) = _both(monkeypatch, privileged_critic=True, actor_memory_dim=4)
    torch.testing.assert_close(loss, loss_ref)
    for g, g_ref in zip(grads, grads_ref, strict=True):
        torch.testing.assert_close(g, g_ref)


def test_the_target_critic_sees_only_the_needed_rows_with_a_graph(monkeypatch) -> None:
    algo = SHAC(_cfg(), seed=3)
    n, horizon = algo.task.num_agents, algo.cfg.horizon
    seen: list[tuple[int, bool]] = []
    critic = algo.target_critic

    def spy(x):
        seen.append((x.shape[0], torch.is_grad_enabled()))
        return critic(x)

    terminated = []
    step = algo.task.step

    def step_spy(state, action):
        res = step(state, action)
        terminated.append(res.terminated)
        return res

    algo.target_critic = spy
    algo.task.step = step_spy
    _, buf = algo.rollout_loss()
    live = [rows for rows, grad in seen if grad]
    batched = [rows for rows, grad in seen if not grad]
    assert batched == [horizon * n]  # one pass for the critic's values
    # Before the last step only the agents truncated there, at the last step every agent; never
    # a terminated one (its V' is 0).
    needed = [int((c & ~d).sum()) for c, d in zip(buf.cut, terminated, strict=True)]
    assert needed[-1] > 0 and any(needed[:-1])
    expected = [k for k in needed if k]
    assert live == expected and sum(live) < horizon * n
