"""The recurrent (GRU) actor: its step by hand, its gradient by finite differences, its memory in
the SHAC window (carried from step to step, zeroed at every reset, cut between windows), in the
checkpoint (bit-identical resume), in the policy file and in evaluation (alone = batched)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from stabletracker.algorithms.common.networks import GaussianActor, RecurrentActor
from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
from stabletracker.algorithms.runner import train
from stabletracker.algorithms.shac import SHAC, preset
from stabletracker.errors import ConfigError
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task import ACT_DIM, TaskConfig
from stabletracker.task.perception import PerceptionConfig


def _actor(obs_dim: int = 18, memory_dim: int = 5) -> RecurrentActor:
    torch.manual_seed(0)
    actor = RecurrentActor(obs_dim, ACT_DIM, (16,), memory_dim, action_bias=torch.tensor([-0.3, 0.0, 0.0, 0.0]))
    with torch.no_grad():
        actor.norm.update(torch.randn(200, obs_dim) * 2 + 1)
        actor.net[-1].weight.normal_(0, 0.5)  # the head starts near zero: make the output depend on its input
    return actor


def _cfg(**kw):
    base = preset("tiny")
    return dataclasses.replace(base, task=dataclasses.replace(base.task, episode_steps=4), actor_memory_dim=6, **kw)


def test_one_step_is_a_gru_on_the_normalised_observation_then_the_mlp_on_both() -> None:
    actor = _actor()
    obs, memory = torch.randn(7, 18), torch.randn(7, 5)
    x = ((obs - actor.norm.mean.float()) / torch.sqrt(actor.norm.var.float() + 1e-8)).clamp(-10, 10)
    w_ih, w_hh, b_ih, b_hh = actor.gru.weight_ih, actor.gru.weight_hh, actor.gru.bias_ih, actor.gru.bias_hh
    gi, gh = x @ w_ih.T + b_ih, memory @ w_hh.T + b_hh
    r = torch.sigmoid(gi[:, :5] + gh[:, :5])
    z = torch.sigmoid(gi[:, 5:10] + gh[:, 5:10])
    n = torch.tanh(gi[:, 10:] + r * gh[:, 10:])
    h = (1 - z) * n + z * memory  # the GRU of Cho et al. 2014 as torch states it
    mu, h_out = actor.mean_step(obs, memory)
    torch.testing.assert_close(h_out, h)
    torch.testing.assert_close(mu, actor.net(torch.cat((x, h), -1)) + actor.action_bias)
    action, h_again = actor(obs, memory)
    torch.testing.assert_close(action, torch.tanh(mu))
    torch.testing.assert_close(h_again, h)
    assert not torch.allclose(actor(obs, torch.zeros(7, 5))[0], action)  # the memory changes the action
    with pytest.raises(TypeError, match="needs its memory"):
        actor.mean_pre_tanh(obs)


def test_the_gradient_through_three_steps_of_memory_matches_finite_differences() -> None:
    actor = _actor(obs_dim=6, memory_dim=3).double()

    def three_steps(obs: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        outs = []
        for k in range(3):
            action, memory = actor(obs[k], memory)
            outs.append(action)
        return torch.cat(outs + [memory], -1)

    obs = torch.randn(3, 2, 6, dtype=torch.float64, requires_grad=True)
    memory = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(three_steps, (obs, memory))


def test_the_window_carries_the_memory_zeroes_it_at_each_reset_and_cuts_it_between_windows(monkeypatch) -> None:
    algo = SHAC(_cfg(), seed=3)
    assert isinstance(algo.actor, RecurrentActor) and algo.memory.shape == (algo.task.num_agents, 6)
    seen, dones = [], []
    real_step, real_task_step = algo.actor.sample_step, algo.task.step

    def spy(obs, memory, generator=None):
        seen.append(memory.detach().clone())
        return real_step(obs, memory, generator)

    def task_spy(state, action, *a, **k):
        res = real_task_step(state, action, *a, **k)
        dones.append((res.terminated | res.truncated).clone())
        return res

    monkeypatch.setattr(algo.actor, "sample_step", spy)
    monkeypatch.setattr(algo.task, "step", task_spy)
    algo.window()  # 8 steps over 4-step episodes: every agent restarts after steps 4 and 8
    first_end = algo.memory
    assert not first_end.requires_grad and first_end.abs().sum() == 0  # the 8th step ended every episode
    algo.window()
    h = algo.cfg.horizon
    assert torch.equal(seen[h], first_end)  # the second window begins from the first one's memory
    for t in range(2 * h - 1):
        if t == h - 1:
            continue  # across the window boundary: checked above
        zeroed = (seen[t + 1] == 0).all(-1)
        assert torch.equal(zeroed, dones[t]), t  # zero exactly where the agent restarted
    assert dones[3].all() and not dones[2].any()  # the comparison covers both cases


def test_bptt_runs_through_the_memory_inside_a_window() -> None:
    # weight_hh multiplies the memory a step receives: it gets a gradient only if one step's
    # memory reaches the next step's action (at the window's first step the memory is zeros).
    algo = SHAC(_cfg(), seed=4)
    loss, _ = algo.rollout_loss()
    loss.backward()
    assert algo.actor.gru.weight_hh.grad is not None and algo.actor.gru.weight_hh.grad.abs().sum() > 0


def test_a_recurrent_run_resumes_bit_identically(tmp_path: Path) -> None:
    cfg = dataclasses.replace(_cfg(), task=preset("tiny").task, total_steps=2 * 32)  # episodes across windows
    straight = SHAC(cfg, seed=5)
    train(straight, cfg, tmp_path / "a", 4, "test", progress=False)
    first = SHAC(cfg, seed=5)
    train(first, cfg, tmp_path / "b", 4, "test", progress=False, stop_at_steps=32)
    assert first.memory.abs().sum() > 0  # the memory the checkpoint must carry is not the start's
    resumed = SHAC(cfg, seed=5)
    train(resumed, cfg, tmp_path / "b", 4, "test", resume=True, progress=False)
    params = lambda algo: torch.cat([p.detach().flatten() for p in algo.actor.parameters()])  # noqa: E731
    assert torch.equal(params(resumed), params(straight)) and torch.equal(resumed.memory, straight.memory)


def test_the_policy_file_rebuilds_the_recurrent_actor(tmp_path: Path) -> None:
    actor = _actor()
    cfg = TaskConfig(obs_distance=True)
    save_policy(tmp_path / "p.pt", actor, "shac", (16,), True, cfg)
    loaded = LearnedPolicy.load(tmp_path / "p.pt").actor
    assert isinstance(loaded, RecurrentActor) and loaded.memory_dim == 5
    obs, memory = torch.randn(4, 18), torch.randn(4, 5)
    for a, b in zip(loaded(obs, memory), actor(obs, memory), strict=True):
        assert torch.equal(a, b)
    memoryless = GaussianActor(18, ACT_DIM, (16,))
    save_policy(tmp_path / "m.pt", memoryless, "shac", (16,), True, cfg)
    assert "memory_dim" not in torch.load(tmp_path / "m.pt", weights_only=True)
    assert type(LearnedPolicy.load(tmp_path / "m.pt").actor) is GaussianActor


def test_evaluation_carries_the_memory_and_a_run_is_the_same_alone_or_batched(tmp_path: Path) -> None:
    actor = _actor()
    save_policy(tmp_path / "p.pt", actor, "shac", (16,), True, TaskConfig(obs_distance=True))
    policy = LearnedPolicy.load(tmp_path / "p.pt")
    specs = [RunSpec("8", s, 3.0, p, 2.0) for s, p in ((1.0, 0), (2.0, 90), (3.0, 180))]
    # Under the robust bar's combined condition: the delay, the motor lag and the realistic sensor.
    hard = {"perturbation": Perturbation.from_items(["command_delay_steps=2", "motor_time_constant_s=0.06"]),
            "perception": PerceptionConfig.from_spec("realistic")}  # fmt: skip
    alone = evaluate(policy, specs[1:2], seed=0, **hard)
    batched = evaluate(policy, specs, seed=0, **hard)
    assert torch.equal(torch.as_tensor(alone.drone_pos_w[0]), torch.as_tensor(batched.drone_pos_w[1]))
    alone = evaluate(policy, specs[1:2], seed=0)
    # The memory is reset per evaluation and carried within it: a second evaluation repeats the first,
    # and the flight differs from one whose memory is zeroed at every step.
    assert torch.equal(torch.as_tensor(evaluate(policy, specs[1:2], seed=0).e_h[0]), torch.as_tensor(alone.e_h[0]))
    real_act = actor.act
    forgetful = LearnedPolicy.load(tmp_path / "p.pt")
    forgetful.actor.act = lambda obs, memory: real_act(obs, torch.zeros_like(memory))  # type: ignore[method-assign]
    assert not torch.equal(torch.as_tensor(evaluate(forgetful, specs[1:2], seed=0).e_h[0]),
                           torch.as_tensor(alone.e_h[0]))  # fmt: skip


@pytest.mark.parametrize("memory_dim", [-1, 100_000])
def test_a_memory_size_out_of_range_is_refused(memory_dim: int) -> None:
    with pytest.raises(ConfigError, match="actor_memory_dim must lie in"):
        dataclasses.replace(preset("tiny"), actor_memory_dim=memory_dim)


def test_test_mode_restarts_the_memory_of_an_agent_that_crashed(monkeypatch) -> None:
    from stabletracker.algorithms import runner

    # Near-zero thrust: every agent falls and crashes (terminated), and test mode restarts it.
    actor = RecurrentActor(16, ACT_DIM, (8,), 3, action_bias=torch.tensor([-0.99, 0.0, 0.0, 0.0]))
    seen, dones = [], []
    real_act = actor.act

    def act(obs, memory):
        seen.append(memory.clone())
        return real_act(obs, memory)

    class Recording(runner.TrackingTask):
        def step(self, state, action, *a, **k):
            res = super().step(state, action, *a, **k)
            dones.append(res.terminated | res.truncated)
            return res

    monkeypatch.setattr(actor, "act", act)
    monkeypatch.setattr(runner, "TrackingTask", Recording)
    runner.test_mode(actor, preset("tiny").task, 60, torch.device("cpu"))
    assert any(bool(d.any()) for d in dones) and not all(bool(d.all()) for d in dones)
    for t in range(len(dones) - 1):
        assert torch.equal((seen[t + 1] == 0).all(-1), dones[t]), t
