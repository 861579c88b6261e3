"""SHAC's bookkeeping, each against a count or a sum done by hand: the consecutive non-finite
update counter and its limit, the spike detector's boundaries, what one window logs, the critic
switch, the checkpoint's counters and defaults for old files, and the policy file's record."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.algorithms.shac import SHAC, preset
from stabletracker.config import to_dict
from stabletracker.errors import NonFiniteError
from stabletracker.task.reward import RewardTerms

LOG_KEYS = {
    "losses/actor", "losses/critic", "losses/actor_grad_norm", "charts/lr", "charts/skipped_update",
    "charts/spike_skipped_update", "reward/mean_per_step", "charts/episode_ends_per_window", "charts/policy_std",
    *(f"reward/{k}" for k in RewardTerms._fields),
}  # fmt: skip


def _tiny(**kw) -> SHAC:
    return SHAC(dataclasses.replace(preset("tiny"), **kw), seed=0)


def _poison(algo: SHAC) -> None:
    with torch.no_grad():  # a NaN normaliser makes every action, so the loss, NaN
        algo.actor.norm.mean.fill_(float("nan"))


def test_consecutive_non_finite_updates_count_one_each_and_stop_exactly_at_the_limit() -> None:
    algo = _tiny(max_bad_updates=3)
    _poison(algo)
    for expected in (1, 2):
        out = algo.window()
        assert out["charts/skipped_update"] == 1.0 and algo.bad_updates == expected
    with pytest.raises(NonFiniteError, match="^3 consecutive non-finite actor updates; lower the learning"):
        algo.window()
    # A good update resets the count.
    algo = _tiny(max_bad_updates=3)
    norm = {k: v.clone() for k, v in algo.actor.norm.state_dict().items()}
    _poison(algo)
    algo.window()
    assert algo.bad_updates == 1
    algo.actor.norm.load_state_dict(norm)  # healthy again (the skipped window updated it with NaN)
    algo.window()
    assert algo.bad_updates == 0


def test_spike_detection_starts_after_exactly_20_accepted_updates_and_is_strict() -> None:
    algo = _tiny(grad_spike_factor=1.0, spike_max_skips=5)
    for _ in range(19):
        assert not algo._is_spike(1.0)
    assert not algo._is_spike(1.0)  # the 20th: still warming up (19 accepted before it)
    assert algo.accepted_updates == 20 and algo.grad_norm_mean == pytest.approx(1.0)
    # A factor of exactly 1 is a valid, active setting: twice the mean is a spike ...
    assert algo._is_spike(2.0) and algo.spike_skips == 1
    # ... and a norm equal to factor x mean is not (strictly greater only).
    assert not algo._is_spike(1.0) and algo.spike_skips == 0 and algo.accepted_updates == 21


def test_one_window_logs_its_documented_values() -> None:
    algo = _tiny()
    out = algo.window()
    assert set(out) == LOG_KEYS
    # The per-term means over the window add up to the mean reward per step (reward = sum of terms).
    terms = sum(out[f"reward/{k}"] for k in RewardTerms._fields)
    assert terms == pytest.approx(out["reward/mean_per_step"], rel=1e-5, abs=1e-7)
    assert out["charts/spike_skipped_update"] == 0.0 and out["charts/skipped_update"] == 0.0
    assert out["losses/critic"] > 0.0
    assert out["charts/lr"] == pytest.approx(algo.actor_opt.param_groups[0]["lr"])
    assert out["charts/policy_std"] == pytest.approx(float(algo.actor.log_std.detach().exp().mean()))


def test_without_the_critic_it_is_neither_trained_nor_logged() -> None:
    algo = _tiny(use_critic=False)
    before = [p.detach().clone() for p in algo.critic.parameters()]
    out = algo.window()
    assert out["losses/critic"] == 0.0
    assert all(torch.equal(a, p) for a, p in zip(before, algo.critic.parameters(), strict=True))


def test_checkpoint_counters_round_trip_and_old_files_get_zero_defaults() -> None:
    algo = _tiny(grad_spike_factor=5.0)
    algo.grad_norm_mean, algo.accepted_updates, algo.spike_skips = 2.5, 7, 3
    data = algo.state_dict()
    assert data["algo"] == "shac" and data["config"] == to_dict(algo.cfg)
    fresh = _tiny(grad_spike_factor=5.0)
    fresh.load_state_dict(data)
    assert (fresh.grad_norm_mean, fresh.accepted_updates, fresh.spike_skips) == (2.5, 7, 3)
    assert torch.equal(fresh.task.agent_keys, algo.state.noise_key)
    # A checkpoint from before spike rejection and the re-draw counter: every counter starts at 0.
    old = algo.state_dict()
    for key in ("grad_norm_mean", "accepted_updates", "spike_skips"):
        del old["counters"][key]
    # Such files kept each record as a tensor list and no re-draw counter in the state.
    ts = old["task_state"]
    old["task_state"] = {**{k: v for k, v in ts.items() if k not in ("quad", "redraw_step")},
                         "quad": list(ts["quad"].values())}  # fmt: skip
    fresh.load_state_dict(old)
    assert (fresh.grad_norm_mean, fresh.accepted_updates, fresh.spike_skips, fresh.state.redraw_step) == (0.0, 0, 0, 0)
    assert isinstance(fresh.grad_norm_mean, float) and isinstance(fresh.spike_skips, int)


def test_the_policy_file_records_the_algorithm_network_and_steps(tmp_path: Path) -> None:
    algo = _tiny()
    algo.window()
    algo.save(tmp_path, {"seed": 0})
    data = torch.load(tmp_path / "policy.pt", weights_only=True)
    assert data["algo"] == "shac" and data["layer_norm"] == algo.cfg.layer_norm
    assert data["hidden"] == list(algo.cfg.actor_hidden)
    assert data["meta"] == {"seed": 0, "global_steps": algo.global_steps} and algo.global_steps > 0
    policy = LearnedPolicy.load(tmp_path / "policy.pt")
    obs = algo.obs[:3]
    with torch.no_grad():
        assert torch.equal(policy.actor(obs), algo.actor(obs))


def test_non_finite_rows_never_reach_the_normaliser_or_the_critic() -> None:
    """A non-finite window skips the actor step; its observations and targets must not poison
    the running statistics or the critic either (NaN there would stay for good)."""
    algo = _tiny()
    norm, ref = algo.actor.norm, _tiny().actor.norm
    x = torch.randn(6, 5, norm.mean.shape[0])
    bad = x.clone()
    bad[2, 1, 0] = float("nan")
    norm.update(bad)
    ref.update(torch.cat((x[:2].reshape(-1, x.shape[-1]), x[2, [0, 2, 3, 4]], x[3:].reshape(-1, x.shape[-1]))))
    assert torch.allclose(norm.mean, ref.mean) and torch.allclose(norm.var, ref.var)
    norm.update(torch.full_like(x, float("inf")))  # nothing finite: unchanged
    assert torch.allclose(norm.mean, ref.mean) and torch.isfinite(norm.var).all()
    # The critic step of a window whose rewards are NaN is skipped.
    critic = [p.detach().clone() for p in algo.critic.parameters()]
    t, n = 4, algo.task.num_agents
    obs = torch.randn(t, n, norm.mean.shape[0])
    nan_rew, cut = torch.full((t, n), float("nan")), torch.zeros(t, n, dtype=torch.bool)
    loss = algo._update_critic(obs, nan_rew, torch.zeros(t, n), cut)
    assert loss == 0.0
    assert all(torch.equal(a, p) for a, p in zip(critic, algo.critic.parameters(), strict=True))


def test_the_seed_drives_the_tasks_generator_and_defaults_to_zero() -> None:
    cfg = preset("tiny")
    default, zero, other = SHAC(cfg), SHAC(cfg, seed=0), SHAC(cfg, seed=3)
    assert torch.equal(default.task.target.pos_w, zero.task.target.pos_w)
    assert torch.equal(_params_of(default), _params_of(zero))
    assert not torch.equal(other.task.target.pos_w, zero.task.target.pos_w)


def _params_of(algo: SHAC) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in algo.actor.parameters()])


def test_episode_ends_are_counted_over_the_whole_window() -> None:
    # Horizon 8, episodes of 3 steps: each of the 4 agents ends at steps 3 and 6 of the window.
    base = preset("tiny")
    algo = SHAC(dataclasses.replace(base, task=dataclasses.replace(base.task, episode_steps=3)), seed=0)
    assert algo.cfg.horizon == 8 and algo.task.num_agents == 4
    out = algo.window()
    assert out["charts/episode_ends_per_window"] == 8.0


def test_construction_passes_the_config_to_every_part() -> None:
    """Non-default values, each visible in the object built from it."""
    algo = _tiny(layer_norm=False, betas=(0.8, 0.9), weight_decay=0.03, init_std=0.3)
    for opt in (algo.actor_opt, algo.critic_opt):
        group = opt.param_groups[0]
        assert group["betas"] == (0.8, 0.9) and group["weight_decay"] == 0.03
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in [*algo.actor.modules(), *algo.critic.modules()])
    default = _tiny()
    assert any(isinstance(m, torch.nn.LayerNorm) for m in default.actor.modules())
    assert any(isinstance(m, torch.nn.LayerNorm) for m in default.critic.modules())
    assert float(algo.actor.log_std.exp().mean()) == pytest.approx(0.3)
    # The actor starts at the hover command (its output bias), whatever the observation.
    hover = algo.task.quad.hover_action
    assert torch.allclose(torch.tanh(algo.actor.action_bias), hover, atol=1e-6)
    assert all(not p.requires_grad for p in algo.target_critic.parameters())
    # The trainer's task takes the compiled path when the config asks (lazy: nothing compiles here).
    assert _tiny(compile_dynamics=True).task.quad.compiled and not _tiny().task.quad.compiled
