"""SHAC's wiring on toys with hand-computed answers: the window loss with an episode that
terminates and one that is truncated inside the window, the TD(lambda) targets with gamma !=
lambda, the Polyak target update, the cosine learning-rate schedule and the gradient decay.

The toys replace the tracking task by a scripted object with the task's interface (``num_agents``,
``cut``, ``step`` returning a :class:`StepResult`) and the target critic by a constant, so every
number below follows from the documented formulas alone (trainer.py, returns.py, config.py).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import pytest
import torch

from stabletracker.algorithms.shac import SHAC, preset, td_lambda_targets
from stabletracker.dynamics import QuadState
from stabletracker.task import StepResult
from stabletracker.task.reward import RewardTerms

OBS_DIM = 16  # the tiny preset's observation


class ToyState(NamedTuple):
    quad: QuadState  # the trainer's gradient decay acts on state.quad
    prev_action: torch.Tensor  # and its window start on both (shac/window_start.grad_leaves)


def _toy_state(x: torch.Tensor) -> ToyState:
    n = x.shape[0]
    z = torch.zeros(n, 1, dtype=x.dtype)
    return ToyState(QuadState(x, z, z, z, z, torch.zeros(n, 0, 4), z, z), torch.zeros(n, 4))


class ScriptedTask:
    """Rewards, terminations and truncations scripted per step (H, N); the state x (N, 3) moves by
    +1 per step and, with ``reward_from_state``, the reward is sum(x_{t+1}) instead."""

    def __init__(self, rewards, terminated, truncated, reward_from_state: bool = False, keep_graph: bool = False):
        self.rewards, self.terminated, self.truncated = rewards, terminated, truncated
        self.num_agents = rewards.shape[1]
        self.reward_from_state, self.keep_graph = reward_from_state, keep_graph
        self.t = 0

    def cut(self, state: ToyState) -> ToyState:
        return state if self.keep_graph else ToyState(state.quad.detach(), state.prev_action.detach())

    def step(self, state: ToyState, action: torch.Tensor) -> StepResult:
        t, n = self.t, self.num_agents
        self.t += 1
        x = state.quad.pos_w + 1.0
        reward = x.sum(-1) if self.reward_from_state else self.rewards[t]
        zeros = torch.zeros(n)
        terms = RewardTerms(*([zeros] * len(RewardTerms._fields)))
        obs = torch.zeros(n, OBS_DIM)
        return StepResult(_toy_state(x), obs, reward, terms, self.terminated[t], self.truncated[t], obs)


class ConstantCritic(torch.nn.Module):
    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = value

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full((x.shape[0],), self.value)


def _shac_on(task: ScriptedTask, x0: torch.Tensor, value: float, **cfg) -> SHAC:
    algo = SHAC(dataclasses.replace(preset("tiny"), **cfg), seed=0)
    algo.task = task
    algo.state, algo.obs = _toy_state(x0), torch.zeros(task.num_agents, OBS_DIM)
    algo.memory = algo.actor.initial_memory(task.num_agents)  # the actor's per agent: of this task's agents
    algo.target_critic = ConstantCritic(value)
    return algo


def test_window_loss_closes_terminated_and_truncated_episodes_by_hand() -> None:
    """Horizon 3, gamma 0.5, V' = 8 everywhere. Agent 0 runs through; agent 1 terminates at step 1
    (no bootstrap: V' is 0 after a termination), then starts again; agent 2 is truncated at step 0
    (bootstrap V'), then runs to the window end. Loss = -(sum of closed episodes) / (H N):
        agent 0: r0 + g r1 + g^2 r2 + g^3 V  = 1 + 1 + 0.75 + 1      = 3.75
        agent 1: (r0 + g r1) + (r2 + g V)    = (2 + 0.5) + (4 + 4)   = 10.5
        agent 2: (r0 + g V) + (r1 + g r2 + g^2 V) = (1 + 4) + (3 + 1 + 2) = 11
    total 25.25, loss -25.25 / 9."""
    rewards = torch.tensor([[1.0, 2.0, 1.0], [2.0, 1.0, 3.0], [3.0, 4.0, 2.0]])
    terminated = torch.tensor([[False, False, False], [False, True, False], [False, False, False]])
    truncated = torch.tensor([[False, False, True], [False, False, False], [False, False, False]])
    algo = _shac_on(ScriptedTask(rewards, terminated, truncated), torch.zeros(3, 3), 8.0, horizon=3, gamma=0.5)
    loss, buf = algo.rollout_loss()
    assert float(loss.detach()) == pytest.approx(-25.25 / 9, rel=1e-6)
    # The critic's buffers: the next value is zeroed at the termination only, and the window is
    # cut at both episode ends and at its last step.
    assert torch.stack(buf.val).tolist() == [[8.0, 8.0, 8.0], [8.0, 0.0, 8.0], [8.0, 8.0, 8.0]]
    assert torch.stack(buf.cut).tolist() == [[False, False, True], [False, True, False], [True, True, True]]
    assert torch.equal(torch.stack(buf.rew), rewards)


def test_td_lambda_targets_where_gamma_and_lambda_differ() -> None:
    """gamma 0.9, lambda 0.5, one agent, no cut but the window end:
        G2 = 3 + 0.9 * 30 = 30
        G1 = 2 + 0.9 * (0.5 * 20 + 0.5 * 30)   = 24.5
        G0 = 1 + 0.9 * (0.5 * 10 + 0.5 * 24.5) = 16.525
    (with the two swapped G2 would be 3 + 0.5 * 30 = 18). A second agent truncated at step 0
    bootstraps there only: G0 = 1 + 0.9 * 10 = 10."""
    r = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    v = torch.tensor([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]])
    cut = torch.tensor([[False, True], [False, False], [True, True]])
    g = td_lambda_targets(r, v, cut, gamma=0.9, lam=0.5)
    assert g[:, 0].tolist() == pytest.approx([16.525, 24.5, 30.0], rel=1e-6)
    assert g[:, 1].tolist() == pytest.approx([10.0, 24.5, 30.0], rel=1e-6)


def test_critic_regresses_on_the_targets_of_its_own_gamma_and_lambda(monkeypatch) -> None:
    """The trainer passes (gamma, lambda) in that order: the critic's regression targets for the
    buffers above, with gamma 0.9 and td_lambda 0.5 configured, are the hand values above."""
    import stabletracker.algorithms.shac.trainer as trainer

    seen = []

    def recording(*args, **kwargs):
        out = td_lambda_targets(*args, **kwargs)
        seen.append(out)
        return out

    monkeypatch.setattr(trainer, "td_lambda_targets", recording)
    algo = SHAC(dataclasses.replace(preset("tiny"), gamma=0.9, td_lambda=0.5), seed=0)
    r = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    v = torch.tensor([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]])
    cut = torch.tensor([[False, True], [False, False], [True, True]])
    algo._update_critic(torch.zeros(3, 2, OBS_DIM), r, v, cut)
    (targets,) = seen
    assert torch.allclose(targets, torch.tensor([[16.525, 10.0], [24.5, 24.5], [30.0, 30.0]]), rtol=1e-6, atol=0)


def test_target_critic_after_one_window_is_the_polyak_blend() -> None:
    """target <- (1 - polyak) target + polyak critic, once per window (config.py). The target is
    moved away from the critic first so that the blend's direction matters (polyak 0.2)."""
    algo = SHAC(preset("tiny"), seed=0)
    with torch.no_grad():
        for p in algo.target_critic.parameters():
            p.add_(0.5)
    old = [p.detach().clone() for p in algo.target_critic.parameters()]
    algo.window()
    polyak = algo.cfg.target_polyak
    assert polyak == 0.2
    for p_t, p_old, p in zip(algo.target_critic.parameters(), old, algo.critic.parameters(), strict=True):
        assert torch.allclose(p_t, (1 - polyak) * p_old + polyak * p.detach(), rtol=0, atol=1e-6)
        assert not torch.allclose(p_t, polyak * p_old + (1 - polyak) * p.detach(), rtol=0, atol=1e-4)


@pytest.mark.parametrize(
    ("frac", "scale"),
    [
        (0.0, 1.0),  # the initial rates
        (0.25, 0.2 + 0.8 * 0.5 * (1 + math.cos(math.pi / 4))),  # 0.882843
        (0.5, 0.6),  # 0.2 + 0.8 * 0.5
        (1.0, 0.2),  # lr_final_fraction
        (2.0, 0.2),  # held after the end
    ],
)
def test_learning_rate_follows_the_cosine_from_1_to_the_final_fraction(frac: float, scale: float) -> None:
    cfg = dataclasses.replace(preset("tiny"), total_steps=1000, actor_lr=1e-3, critic_lr=4e-4, lr_final_fraction=0.2)
    algo = SHAC(cfg, seed=0)
    algo.global_steps = int(frac * cfg.total_steps)
    lr = algo._set_lr()
    assert lr == pytest.approx(1e-3 * scale, rel=1e-12)
    assert [g["lr"] for g in algo.actor_opt.param_groups] == pytest.approx([1e-3 * scale], rel=1e-12)
    assert [g["lr"] for g in algo.critic_opt.param_groups] == pytest.approx([4e-4 * scale], rel=1e-12)


@pytest.mark.parametrize("decay", [1.0, 0.5])
def test_gradient_decay_scales_the_state_gradient_per_step(decay: float) -> None:
    """x_{t+1} = x_t + 1, r_t = sum(x_{t+1}), constant critic: d r_t / d x_0 = a^t per component
    (the decay a is applied once per step after it). Horizon 3, gamma 0.5, 2 agents:
    d loss / d x_0 = -(1 + 0.5 a + 0.25 a^2) / (3 * 2): a = 1 -> -1.75 / 6, a = 0.5 -> -1.3125 / 6."""
    h, n = 3, 2
    none = torch.zeros(h, n, dtype=torch.bool)
    task = ScriptedTask(torch.zeros(h, n), none, none, reward_from_state=True, keep_graph=True)
    x0 = torch.zeros(n, 3, requires_grad=True)
    algo = _shac_on(task, x0, 5.0, horizon=h, gamma=0.5, gradient_decay=decay)
    loss, _ = algo.rollout_loss()
    (grad,) = torch.autograd.grad(loss, [x0])
    want = -(1 + 0.5 * decay + 0.25 * decay**2) / (h * n)
    assert torch.allclose(grad, torch.full((n, 3), want), rtol=1e-6, atol=0), grad
    # the decay changes gradients only: the loss value is the same for every a
    assert float(loss.detach()) == pytest.approx(-(3 * (1 + 0.5 * 2 + 0.25 * 3) + 0.125 * 5.0) * n / (h * n), rel=1e-6)
