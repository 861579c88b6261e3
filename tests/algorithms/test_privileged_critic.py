"""SHAC's asymmetric critic (``privileged_critic``): what it is fed in the window, its own
normaliser, the terminal value on the state before the reset, off by default, and resume."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from stabletracker.algorithms.runner import train
from stabletracker.algorithms.shac import SHAC, preset
from stabletracker.algorithms.shac import trainer as trainer_mod
from stabletracker.algorithms.shac.config import ROBUST_RANDOMISATION
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.privileged import critic_dim, critic_observation


def _cfg(**kw):
    base = preset("tiny")
    task = dataclasses.replace(base.task, episode_steps=4, obs_distance=True, randomisation=ROBUST_RANDOMISATION,
                               perception=PerceptionConfig.from_spec("realistic"), perception_fraction=0.5)  # fmt: skip
    return dataclasses.replace(base, task=task, total_steps=2 * 32, privileged_critic=True, **kw)


def test_off_by_default_the_critic_reads_the_actors_normalised_observation() -> None:
    algo = SHAC(preset("tiny"), seed=0)
    assert algo.cfg.privileged_critic is False
    assert algo.critic_norm is algo.actor.norm
    assert algo.critic.net[0].in_features == algo.cfg.task.obs_dim
    assert "critic_norm" not in algo.state_dict()


def test_the_critic_is_fed_the_privileged_input_of_each_state_acted_on_and_before_each_reset(monkeypatch) -> None:
    cfg = _cfg()
    algo = SHAC(cfg, seed=1)
    assert algo.critic.net[0].in_features == critic_dim(cfg.task) > cfg.task.obs_dim
    assert algo.critic_norm is not algo.actor.norm
    calls = []

    def spy(task, state, obs):
        out = critic_observation(task, state, obs)
        calls.append((state, obs, out))
        return out

    monkeypatch.setattr(trainer_mod, "critic_observation", spy)
    start_state, start_obs = algo.state, algo.obs
    _, buf = algo.rollout_loss()
    # Per step: the terminal value's input (the state before any reset), then the regression's
    # (the state the action was taken in).
    assert len(calls) == 2 * cfg.horizon
    assert torch.equal(buf.critic_in[0], critic_observation(algo.task, start_state, start_obs))
    for t in range(cfg.horizon):
        final_state, final_obs, final_in = calls[2 * t]
        acted_state, acted_obs, acted_in = calls[2 * t + 1]
        assert torch.equal(acted_obs, buf.obs[t]) and torch.equal(acted_in, buf.critic_in[t])
        assert final_in.requires_grad  # the terminal value's gradient reaches the state
        expected_v = algo.target_critic(algo.critic_norm(final_in)).detach()
        cut_by_crash = buf.val[t] == 0
        assert (~cut_by_crash).any()  # the comparison below is not over no agent
        torch.testing.assert_close(buf.val[t][~cut_by_crash], expected_v[~cut_by_crash])
    # Episodes of 4 steps in an 8-step window: after the 4th step every agent restarted, and the
    # terminal input there is of the flown state, not of the restarted one the 5th step acts in.
    flown, restarted = calls[2 * 3][0], calls[2 * 4 + 1][0]
    assert (restarted.episode_step == 0).all()
    assert not torch.isclose(flown.quad.pos_w, restarted.quad.pos_w).all(-1).any()


def test_the_window_regresses_on_the_privileged_inputs_and_updates_their_own_normaliser(monkeypatch) -> None:
    algo = SHAC(_cfg(), seed=2)
    seen = {}
    real = algo._update_critic

    def spy(obs, rew, next_v, cut):
        seen["obs"] = obs.clone()
        return real(obs, rew, next_v, cut)

    monkeypatch.setattr(algo, "_update_critic", spy)
    actor_count, critic_count = float(algo.actor.norm.count), float(algo.critic_norm.count)
    algo.window()
    n, h = algo.task.num_agents, algo.cfg.horizon
    assert seen["obs"].shape == (h, n, critic_dim(algo.cfg.task))
    # Each normaliser took the window's rows: the actor's observations, the critic's inputs.
    assert float(algo.actor.norm.count) - actor_count == h * n
    assert float(algo.critic_norm.count) - critic_count == h * n
    torch.testing.assert_close(algo.critic_norm.mean[: algo.cfg.task.obs_dim].float(),
                               algo.actor.norm.mean.float(), atol=1e-5, rtol=0)  # fmt: skip


def test_a_privileged_run_resumes_bit_identically(tmp_path: Path) -> None:
    cfg = _cfg()
    straight = SHAC(cfg, seed=5)
    train(straight, cfg, tmp_path / "a", 4, "test", progress=False)
    first = SHAC(cfg, seed=5)
    train(first, cfg, tmp_path / "b", 4, "test", progress=False, stop_at_steps=32)
    resumed = SHAC(cfg, seed=5)
    train(resumed, cfg, tmp_path / "b", 4, "test", resume=True, progress=False)
    nets = lambda algo: torch.cat([p.detach().flatten() for net in (algo.actor, algo.critic, algo.target_critic)  # noqa: E731
                                   for p in net.parameters()])  # fmt: skip
    assert torch.equal(nets(resumed), nets(straight))
    for name in ("mean", "var", "count"):
        assert torch.equal(getattr(resumed.critic_norm, name), getattr(straight.critic_norm, name))
