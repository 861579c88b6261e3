"""Realistic perception inside the task step (training with the sensor): the observation is what
the drone believes, built exactly as evaluation builds it next to an ideal task; resets restart
a locked track; cut detaches the filter; gradients pass through it; the config takes it as an
override. (A SHAC run with it resumes bit-identically: tests/algorithms/test_resume_wiring.py.)"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from stabletracker.algorithms.shac.run import resolve_config
from stabletracker.errors import ConfigError
from stabletracker.records import tensors
from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.observation import observation
from stabletracker.task.perception import PerceptionConfig, perception_reset, perception_step

REAL = PerceptionConfig.from_spec("realistic")


def _task(perception: PerceptionConfig, episode_steps: int = 200) -> TrackingTask:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=3, episode_steps=episode_steps, perception=perception)
    return TrackingTask(cfg, generator=torch.Generator().manual_seed(5))


def _actions(k: int, n: int) -> torch.Tensor:
    # A fixed, varied command sequence (small rates, near-hover thrust), the same for both tasks.
    g = torch.Generator().manual_seed(100 + k)
    return 0.3 * (2 * torch.rand(n, 4, generator=g) - 1)


def test_the_observation_is_the_one_evaluation_builds_next_to_an_ideal_task() -> None:
    """Independent reference: an ideal task stepped with the same actions and, beside it,
    ``perception_reset`` / ``perception_step`` driven by hand as evaluation/rollout.py does; the
    observation is then :func:`observation` of the believed state. Equal to float round-off
    (the same functions, so bit-identical here) at every step, and unlike the ideal one."""
    real, ideal = _task(REAL), _task(PerceptionConfig())
    s_r, obs_r = real.reset()
    s_i, _ = ideal.reset()
    tgt = ideal.target_state(s_i.time_s)
    pstate, seen = perception_reset(REAL, ideal.dt_s, s_i.quad, tgt.pos_w, tgt.vel_w, s_i.noise_key)
    ref = observation(seen.quad, seen.tgt_pos_w, seen.tgt_vel_w)
    assert torch.equal(obs_r, ref)
    differs = 0
    for k in range(40):
        a = _actions(k, real.num_agents)
        res_r = real.step(s_r, a, auto_reset=False)
        res_i = ideal.step(s_i, a, auto_reset=False)
        s_r, s_i = res_r.state, res_i.state
        tgt = ideal.target_state(s_i.time_s)
        pstate, seen = perception_step(
            REAL, ideal.cfg.camera, ideal.dt_s, pstate, s_i.quad, tgt.pos_w, s_i.noise_key, s_i.noise_step
        )
        ref = observation(seen.quad, seen.tgt_pos_w, seen.tgt_vel_w)
        assert torch.equal(res_r.obs, ref), k
        assert torch.equal(res_r.reward, res_i.reward)  # the reward reads the true state
        differs += int(not torch.allclose(res_r.obs, res_i.obs, atol=1e-3))
    assert differs == 40
    # The filter was fed: every agent had detections delivered (random commands turn some away).
    assert (s_r.perception.kalman.since_detection_steps < 38).all()


def test_a_distance_conditioned_observation_keeps_its_18_numbers_under_the_sensor() -> None:
    """The believed observation appends d and the range error from the believed range, as the
    policy's training layout asks (``obs_distance``)."""
    cfg = TaskConfig(num_scenes=2, agents_per_scene=3, perception=REAL, obs_distance=True, distance_m=2.5)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(5))
    state, obs = task.reset()
    res = task.step(state, _actions(0, task.num_agents))
    for o in (obs, res.obs):
        assert o.shape == (6, 18) and torch.equal(o[:, 16], torch.full((6,), 2.5))
    seen = res.perceived
    ref = observation(seen.quad, seen.tgt_pos_w, seen.tgt_vel_w, None, res.state.distance_m)
    assert torch.equal(res.obs, ref)


def test_a_reset_agent_restarts_a_locked_track_and_the_others_keep_theirs() -> None:
    task = _task(REAL, episode_steps=7)
    state, _ = task.reset()
    for k in range(6):
        state = task.step(state, _actions(k, task.num_agents)).state
    before = state
    res = task.step(before, _actions(6, task.num_agents))
    assert res.truncated.all()  # every agent hits the 7-step limit here
    p = res.state.perception
    # A fresh track: no frames in flight, filter at the target carried back by the latency.
    assert not p.sensor.pending.valid.any() and (p.kalman.since_detection_steps == 0).all()
    tgt = task.target_state(res.state.time_s)
    fresh, seen = perception_reset(
        REAL, task.dt_s, res.state.quad, tgt.pos_w, tgt.vel_w, res.state.noise_key, res.state.noise_step
    )
    assert all(torch.equal(a, b) for a, b in zip(tensors(p), tensors(fresh), strict=True))
    assert torch.equal(res.obs, observation(seen.quad, seen.tgt_pos_w, seen.tgt_vel_w))
    # A restart in the middle of a run draws a new filter start (not the run's first one again).
    first, _ = perception_reset(REAL, task.dt_s, res.state.quad, tgt.pos_w, tgt.vel_w, res.state.noise_key)
    assert not torch.equal(first.kalman.x, p.kalman.x)

    # Only the done rows are replaced: one agent truncated, the others go on with their filter.
    done_one = before._replace(episode_step=torch.tensor([6, 0, 0, 0, 0, 0]))
    res = task.step(done_one, _actions(6, task.num_agents))
    assert res.truncated.tolist() == [True] + [False] * 5
    plain = task.step(done_one, _actions(6, task.num_agents), auto_reset=False)
    kept = res.state.perception.kalman.x[1:]
    assert torch.equal(kept, plain.state.perception.kalman.x[1:])
    row0 = res.state.perception  # row 0 is fresh: nothing in flight, just locked
    assert not row0.sensor.pending.valid[0].any() and int(row0.kalman.since_detection_steps[0]) == 0
    assert plain.state.perception.sensor.pending.valid[0].any()  # (it had frames in flight)
    assert torch.equal(res.obs[1:], plain.obs[1:])


def test_gradients_pass_through_the_filter_and_cut_detaches_it() -> None:
    task = _task(REAL)
    state, _ = task.reset()
    a0 = _actions(0, task.num_agents).requires_grad_()
    state = task.step(state, a0).state
    for k in range(1, 12):
        state = task.step(state, _actions(k, task.num_agents)).state
    # The filter's estimate now depends on the first action through the poses of every frame.
    est = state.perception.kalman.x[:, :3].sum()
    (grad,) = torch.autograd.grad(est, a0)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    cut = task.cut(state)
    assert not any(t.requires_grad for t in tensors(cut.perception))
    assert all(torch.equal(a, b) for a, b in zip(tensors(cut.perception), tensors(state.perception), strict=True))


def test_a_perception_fraction_mixes_believing_and_true_observers_per_agent_and_episode() -> None:
    """With ``perception_fraction`` f, each agent at each (re)start observes through the sensor
    with probability f, else the true state with the task's noise, exactly as an ideal task would
    show it; the draw is counter-based (the generator's stream of starts is unchanged)."""
    cfg = TaskConfig(num_scenes=64, agents_per_scene=8, episode_steps=2, perception=REAL, perception_fraction=0.3)
    mixed = TrackingTask(cfg, generator=torch.Generator().manual_seed(5))
    ideal_cfg = dataclasses.replace(cfg, perception=PerceptionConfig())
    ideal = TrackingTask(ideal_cfg, generator=torch.Generator().manual_seed(5))
    s_m, obs_m = mixed.reset()
    s_i, obs_i = ideal.reset()
    active = s_m.perception.active
    assert abs(active.float().mean().item() - 0.3) < 0.05  # 512 agents
    assert torch.equal(obs_m[~active], obs_i[~active])
    assert not torch.allclose(obs_m[active], obs_i[active], atol=1e-3)
    assert torch.equal(s_m.quad.pos_w, s_i.quad.pos_w)  # same starts: the draw used no generator
    for k in range(2):  # the 2nd step truncates everyone: a new draw per agent
        a = _actions(k, mixed.num_agents)
        res_m, res_i = mixed.step(s_m, a), ideal.step(s_i, a)
        if k < 1:
            assert torch.equal(res_m.obs[~active], res_i.obs[~active])
        s_m, s_i = res_m.state, res_i.state
    again = s_m.perception.active
    assert abs(again.float().mean().item() - 0.3) < 0.05 and not torch.equal(again, active)
    assert torch.equal(res_m.obs[~again], res_i.obs[~again])
    with pytest.raises(ConfigError, match="perception_fraction"):
        TaskConfig(perception_fraction=1.5)


def test_the_perception_is_a_config_override_with_one_line_errors() -> None:
    cfg = resolve_config("tiny", {"task": {"perception": {"sensor": {"kind": "realistic", "latency_steps": 3}}}})
    assert cfg.task.perception.realistic and cfg.task.perception.sensor.latency_steps == 3
    assert not resolve_config("tiny").task.perception.realistic  # ideal by default
    with pytest.raises(ConfigError, match="kind"):
        resolve_config("tiny", {"task": {"perception": {"sensor": {"kind": "lidar"}}}})
