"""The batched tracking task: observation layout, resets, termination/truncation, autograd.

Targets are hand-built straight lines p(t) = p0 + v t (tabulated at 10 ms, exact under the
task's linear interpolation) unless a test needs the random generator or the built-in circle.
Camera defaults (640 x 480, hfov 90 deg): fx = fy = 320 px, so e_h = right/depth and
e_v = (320/240) down/depth.
"""

import math

import numpy as np
import pytest
import torch

from stabletracker.dynamics.rotations import quat_from_yaw, yaw_of
from stabletracker.errors import ConfigError
from stabletracker.targets import SampledTrajectory, builtin_shape
from stabletracker.task import OBS_DIM, TaskConfig, TaskState, TrackingTask

H = 1.5  # target flight height, m


def _lines(p0s, vels, duration_s: float = 40.0) -> SampledTrajectory:
    """One non-periodic scene per (p0, v): p(t) = p0 + v t for t in [0, duration_s]."""
    dt = 0.01
    t = np.arange(int(round(duration_s / dt)) + 1)[:, None] * dt
    scenes = []
    for i, (p0, v) in enumerate(zip(p0s, vels, strict=True)):
        p0, v = np.asarray(p0, float), np.asarray(v, float)
        pos, vel = p0 + v * t, np.tile(v, (len(t), 1))
        scenes.append(
            SampledTrajectory.from_arrays(
                pos, vel, np.zeros_like(pos), np.zeros(len(t)), dt_s=dt, periodic=False, name=f"l{i}"
            )
        )
    return SampledTrajectory.stack(scenes)


def _task(p0s, vels, agents: int = 1, **cfg) -> TrackingTask:
    c = TaskConfig(num_scenes=len(p0s), agents_per_scene=agents, **cfg)
    return TrackingTask(c, target=_lines(p0s, vels), generator=torch.Generator().manual_seed(1))


def _state(
    task: TrackingTask, pos, yaw=None, vel=None, omega=None, episode_step=None, distance_m=None
) -> TaskState:
    pos = torch.as_tensor(pos, dtype=torch.float32)
    n = pos.shape[0]
    yaw = torch.zeros(n) if yaw is None else torch.as_tensor(yaw, dtype=torch.float32)
    quad = task.quad.initial_state(
        n,
        pos_w=pos,
        quat_wxyz=quat_from_yaw(yaw),
        vel_w=None if vel is None else torch.as_tensor(vel, dtype=torch.float32),
        omega_b=None if omega is None else torch.as_tensor(omega, dtype=torch.float32),
    )
    steps = torch.zeros(n, dtype=torch.long) if episode_step is None else torch.as_tensor(episode_step)
    dist = torch.full((n,), task.cfg.distance_m) if distance_m is None else torch.as_tensor(distance_m)
    keys = torch.arange(n, dtype=torch.long)
    return TaskState(
        quad, torch.zeros(task.cfg.num_scenes), _hover(n, task), steps, dist, keys, torch.zeros_like(keys),
        0,
    )


def _hover(n: int, task: TrackingTask) -> torch.Tensor:
    return task.quad.hover_action.expand(n, 4).clone()


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))


def _horizontal(v: torch.Tensor) -> torch.Tensor:
    return v[:, :2].norm(dim=-1)


# ----------------------------------------------------------------------------- observation
def test_observation_layout_in_the_heading_frame() -> None:
    # Target at (0, 4, 1.5) moving with (1, 0, 0); drone at (0, 0, 1.5), yaw +90 deg,
    # v_W = (1, 2, 3), Omega = (0.1, 0.2, 0.3).
    # R_WH (Eq. 2) for yaw 90: rows (cos, sin, 0) = (0, 1, 0) and (-sin, cos, 0) = (-1, 0, 0):
    # v_H = (v_y, -v_x, v_z) = (2, -1, 3); p^t_H = R_WH (0, 4, 0) = (4, 0, 0);
    # v^t_H = R_WH ((1, 0, 0) - (1, 2, 3)) = R_WH (0, -2, -3) = (-2, 0, -3).
    task = _task([(0.0, 4.0, H)], [(1.0, 0.0, 0.0)])
    state = _state(task, [[0.0, 0.0, H]], yaw=[math.pi / 2], vel=[[1.0, 2.0, 3.0]], omega=[[0.1, 0.2, 0.3]])
    obs = task.observe(state, noise=False)
    assert obs.shape == (1, OBS_DIM) == (1, 16)
    h = math.sqrt(0.5)
    expected = torch.tensor([[2.0, -1.0, 3.0, h, 0.0, 0.0, h, 0.1, 0.2, 0.3, 4.0, 0.0, 0.0, -2.0, 0.0, -3.0]])
    assert torch.allclose(obs, expected, atol=1e-6), obs


@pytest.mark.parametrize("sigma_p, sigma_v", [(0.02, 0.05), (0.1, 0.3)])
def test_observation_noise_has_the_configured_std(sigma_p: float, sigma_v: float) -> None:
    n = 4096
    task = _task(
        [(0.0, 0.0, H)], [(1.0, 0.0, 0.0)], agents=n, obs_noise_pos_m=sigma_p, obs_noise_vel_mps=sigma_v
    )
    state, _ = task.reset()
    noise = task.observe(state) - task.observe(state, noise=False)
    # Drone velocity, attitude and rates carry no noise.
    assert noise[:, :10].abs().max() < 1e-6
    for sl, sigma in ((slice(10, 13), sigma_p), (slice(13, 16), sigma_v)):
        e = noise[:, sl].double()
        # Per axis n = 4096 samples: sd(sample std) ~ sigma / sqrt(2n) = 1.1 % of sigma, and
        # sd(mean) ~ sigma / sqrt(n) = 1.6 %; tolerances are 5 of those standard errors.
        assert torch.all((e.std(0) / sigma - 1.0).abs() < 5 / math.sqrt(2 * n)), e.std(0)
        assert torch.all(e.mean(0).abs() < 5 * sigma / math.sqrt(n)), e.mean(0)


def test_zero_noise_config_gives_clean_observations() -> None:
    task = _task([(0.0, 0.0, H)], [(1.0, 0.0, 0.0)], agents=8, obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0)
    state, obs = task.reset()
    assert torch.equal(obs, task.observe(state, noise=False))


# ----------------------------------------------------------------------------- resets
def test_reset_starts_around_the_target_facing_it() -> None:
    vels = [(1.0, 0.0, 0.0), (0.0, -2.0, 0.0), (0.0, 0.0, 0.0), (1.0, 1.0, 0.5)]
    task = _task([(0.0, 0.0, H), (50.0, 0.0, H), (0.0, 50.0, H), (50.0, 50.0, H)], vels, agents=256)
    state, obs = task.reset()
    q = state.quad
    tgt = task.target_state(state.time_s)
    rel = tgt.pos_w - q.pos_w
    d_h = _horizontal(rel)
    assert d_h.min() >= 1.0 - 1e-4 and d_h.max() <= 5.0 + 1e-4
    assert d_h.min() < 1.1 and d_h.max() > 4.9  # the whole 1-5 m range is used
    # Height offset in [-0.5, 1.0] m (targets at 1.5 m, so the 0.3 m floor never binds).
    dz = q.pos_w[:, 2] - tgt.pos_w[:, 2]
    assert dz.min() >= -0.5 - 1e-5 and dz.max() <= 1.0 + 1e-5
    # Every bearing: the drone->target direction falls in all four quadrants, ~256 each of 1024
    # (binomial sd ~ 14), so > 200 each.
    bearing = torch.atan2(-rel[:, 1], -rel[:, 0])  # target -> drone
    quadrant = torch.floor(torch.remainder(bearing, 2 * math.pi) / (math.pi / 2)).long()
    assert torch.bincount(quadrant, minlength=4).min() > 200
    assert torch.equal(q.vel_w, tgt.vel_w)  # starts with the target's velocity
    # Facing the target: yaw = bearing drone -> target, level attitude, at rest in rotation.
    assert _wrap(yaw_of(q.quat_wxyz) - torch.atan2(rel[:, 1], rel[:, 0])).abs().max() < 1e-5
    assert q.quat_wxyz[:, 1:3].abs().max() < 1e-7 and q.omega_b.abs().max() == 0
    assert torch.equal(state.episode_step, torch.zeros(1024, dtype=torch.long))
    assert torch.equal(state.time_s, torch.zeros(4))
    assert torch.equal(state.prev_action, _hover(1024, task))
    assert obs.shape == (1024, 16) and torch.isfinite(obs).all()


def test_reset_at_clock_angles_around_a_target_moving_along_x() -> None:
    # Target heading +x: 0 deg in front -> +x of it, 90 its left -> +y, 180 behind, 270 right.
    task = _task([(0.0, 0.0, H)] * 4, [(2.0, 0.0, 0.0)] * 4)
    d = torch.tensor([3.0, 2.0, 4.0, 1.5])
    state, _ = task.reset_at(torch.tensor([0.0, 90.0, 180.0, 270.0]), d)
    q = state.quad
    expected = torch.tensor([[3.0, 0.0, H], [0.0, 2.0, H], [-4.0, 0.0, H], [0.0, -1.5, H]])
    assert torch.allclose(q.pos_w, expected, atol=1e-6), q.pos_w
    yaw = torch.tensor([math.pi, -math.pi / 2, 0.0, math.pi / 2])  # looking back at the target
    assert _wrap(yaw_of(q.quat_wxyz) - yaw).abs().max() < 1e-5
    assert torch.allclose(q.vel_w, torch.tensor([[2.0, 0.0, 0.0]]).expand(4, 3))
    # Nominal drag unless a scale is given.
    nominal = torch.tensor(task.quad.airframe.drag_lin_nspm)
    assert torch.allclose(q.drag_lin_nspm, nominal.expand(4, 3))
    state2, _ = task.reset_at(torch.zeros(4), d, drag_scale=torch.tensor([0.5, 1.0, 1.5, 2.0]))
    expected_lin = 0.005 * torch.tensor([0.5, 1.0, 1.5, 2.0])  # nominal k_lin,x = 0.005 N s/m
    assert torch.allclose(state2.quad.drag_lin_nspm[:, 0], expected_lin)


def test_reset_at_on_the_builtin_circle() -> None:
    # The circle (r 3 m, counter-clockwise) starts at (3, 0, 1.5) moving +y, so its heading is
    # 90 deg: in front = (3, 3), its left = -x = (0, 0) (the centre), behind = (3, -3),
    # right = (6, 0).
    circle = builtin_shape("circle", 1.5)
    cfg = TaskConfig(num_scenes=4, agents_per_scene=1)
    task = TrackingTask(cfg, target=SampledTrajectory.stack([circle] * 4))
    tgt0 = task.target_state(torch.zeros(4))
    assert torch.allclose(tgt0.pos_w[0], torch.tensor([3.0, 0.0, H]), atol=1e-5)
    assert torch.allclose(tgt0.vel_w[0], torch.tensor([0.0, 1.5, 0.0]), atol=2e-3)
    state, _ = task.reset_at(torch.tensor([0.0, 90.0, 180.0, 270.0]), torch.full((4,), 3.0))
    expected = torch.tensor([[3.0, 3.0, H], [0.0, 0.0, H], [3.0, -3.0, H], [6.0, 0.0, H]])
    assert torch.allclose(state.quad.pos_w, expected, atol=1e-5), state.quad.pos_w
    yaw = torch.tensor([-math.pi / 2, 0.0, math.pi / 2, math.pi])
    assert _wrap(yaw_of(state.quad.quat_wxyz) - yaw).abs().max() < 1e-5


def test_agents_see_their_own_scene() -> None:
    # 3 scenes x 2 agents: agent i belongs to scene i // 2.
    p0s = [(0.0, 0.0, H), (100.0, 0.0, H), (0.0, 100.0, H)]
    task = _task(p0s, [(0.0, 0.0, 0.0)] * 3, agents=2)
    assert task.scene_of_agent.tolist() == [0, 0, 1, 1, 2, 2]
    tgt = task.target_state(torch.zeros(3))
    assert torch.equal(tgt.pos_w, torch.tensor(p0s).repeat_interleave(2, dim=0))
    state, _ = task.reset()
    d_h = _horizontal(tgt.pos_w - state.quad.pos_w)  # within 5 m of its own target (100 m apart)
    assert d_h.max() <= 5.0 + 1e-4
    # All drones at the origin, yaw 0: p^t_H = own target - origin.
    at_origin = _state(task, torch.zeros(6, 3))
    obs = task.observe(at_origin, noise=False)
    assert torch.allclose(obs[:, 10:13], tgt.pos_w, atol=1e-5)


# ----------------------------------------------------------------------------- termination
def _four_agents(**cfg) -> tuple[TrackingTask, TaskState, torch.Tensor]:
    """Static target at the origin (height 1.5); agents: 0 fine, 1 crashing, 2 too far, 3 NaN."""
    task = _task(
        [(0.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=4, obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0, **cfg
    )
    pos = [[3.0, 0.0, H], [3.0, 0.0, 0.05], [13.0, 0.0, H], [0.0, 3.0, H]]
    vel = [[0.0, 0.0, 0.0], [0.0, 0.0, -5.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    state = _state(task, pos, yaw=[math.pi, math.pi, math.pi, -math.pi / 2], vel=vel)
    action = _hover(4, task)
    action[0, 3] = 0.1  # a small yaw rate, so agent 0's step is not trivial
    action[3, 1] = float("nan")
    return task, state, action


def test_crash_too_far_and_nan_terminate_and_reset() -> None:
    task, state, action = _four_agents()
    plain = task.step(state, action, auto_reset=False)
    # Agent 1 falls 5 m/s * 0.03 s = 0.15 m from 0.05 m: below ground. Agent 2 is 13 m > 12 m away.
    assert plain.terminated.tolist() == [False, True, True, True]
    assert plain.state.quad.pos_w[1, 2] < 0.0
    res = task.step(state, action)
    assert res.terminated.tolist() == [False, True, True, True]
    assert not res.truncated.any()
    # No NaN anywhere in what the learner consumes; the NaN agent earns 0.
    assert all(torch.isfinite(t).all() for t in res.state.quad)
    assert torch.isfinite(res.obs).all() and torch.isfinite(res.reward).all()
    assert res.reward[3] == 0.0 and res.reward[0] > 0.0
    assert all(torch.isfinite(t).all() and t[3] == 0.0 for t in res.terms)  # logged means stay finite
    # The terminated agents start over (1-5 m from the target, step 0, hover as last action).
    rel = task.target_state(res.state.time_s).pos_w - res.state.quad.pos_w
    assert (_horizontal(rel[1:]) <= 5.0 + 1e-4).all() and (_horizontal(rel[1:]) >= 1.0 - 1e-4).all()
    assert res.state.episode_step.tolist() == [1, 0, 0, 0]
    assert torch.equal(res.state.prev_action[1:], _hover(3, task))
    assert torch.equal(res.state.prev_action[0], action[0])
    # Agent 0 is untouched by its neighbours' resets: same as the step without auto-reset.
    for a, b in zip(res.state.quad, plain.state.quad, strict=True):
        assert torch.equal(a[0], b[0])
    assert torch.equal(res.obs[0], plain.obs[0]) and torch.equal(res.final_obs[0], res.obs[0])
    # final_obs holds the observation before the reset (noise is off: deterministic).
    # (agent 3's pre-reset observation is NaN: it is reported as is, never fed back as obs)
    torch.testing.assert_close(res.final_obs, plain.obs, rtol=0.0, atol=0.0, equal_nan=True)
    assert torch.isnan(res.final_obs[3]).any()
    assert not torch.allclose(res.obs[1:3], res.final_obs[1:3])


def test_truncation_at_the_time_limit_is_not_termination() -> None:
    task = _task(
        [(0.0, 0.0, H)],
        [(0.0, 0.0, 0.0)],
        agents=2,
        episode_steps=3,
        obs_noise_pos_m=0.0,
        obs_noise_vel_mps=0.0,
    )
    state = _state(task, [[3.0, 0.0, H], [0.0, 3.0, H]], yaw=[math.pi, -math.pi / 2])
    hover = _hover(2, task)
    for k in (1, 2):
        res = task.step(state, hover)
        assert not res.truncated.any() and not res.terminated.any()
        assert res.state.episode_step.tolist() == [k, k]
        state = res.state
    plain = task.step(state, hover, auto_reset=False)
    res = task.step(state, hover)
    assert res.truncated.all() and not res.terminated.any()  # step 3 = episode_steps
    assert res.state.episode_step.tolist() == [0, 0]
    assert torch.equal(res.final_obs, plain.obs)  # observation of the pre-reset state
    # Hovering 3 steps in place: the pre-reset drones are still ~3 m out; the new ones anywhere.
    assert torch.allclose(plain.obs[:, 10:13].norm(dim=-1), torch.tensor([3.0, 3.0]), atol=1e-3)
    # A drone that crashes on the last step is terminated, not truncated.
    crash = _state(task, [[3.0, 0.0, -1.0], [0.0, 3.0, H]], yaw=[math.pi, -math.pi / 2], episode_step=[2, 2])
    res = task.step(crash, hover)
    assert res.terminated.tolist() == [True, False] and res.truncated.tolist() == [False, True]


# ----------------------------------------------------------------------------- autograd
def test_reward_gradient_wrt_action_is_finite_and_non_zero() -> None:
    task = _task([(0.0, 0.0, H)], [(1.0, 0.0, 0.0)], agents=4)
    state, _ = task.reset()
    action = _hover(4, task).requires_grad_(True)
    res = task.step(state, action)
    res.reward.sum().backward()
    assert torch.isfinite(action.grad).all() and action.grad.abs().sum() > 0
    assert res.obs.requires_grad  # the next observation carries the graph too (BPTT)


def test_cut_stops_the_gradient() -> None:
    task = _task([(0.0, 0.0, H)], [(1.0, 0.0, 0.0)], agents=2)
    state, _ = task.reset()
    a1 = (_hover(2, task) + 0.1).requires_grad_(True)
    s1 = task.step(state, a1).state
    r2 = task.step(s1, _hover(2, task)).reward.sum()
    (g,) = torch.autograd.grad(r2, [a1])  # without the cut, step 1's action affects step 2
    assert torch.isfinite(g).all() and g.abs().sum() > 0
    cut = TrackingTask.cut(s1)
    assert not any(t.requires_grad for t in cut.quad) and not cut.prev_action.requires_grad
    for a, b in zip(cut.quad, s1.quad, strict=True):
        assert torch.equal(a, b)  # values unchanged
    a2 = _hover(2, task).requires_grad_(True)
    r2_cut = task.step(cut, a2).reward.sum()
    g1, g2 = torch.autograd.grad(r2_cut, [a1, a2], allow_unused=True)
    assert g1 is None and g2 is not None  # only the action after the cut gets a gradient


def test_backward_through_a_mid_window_reset() -> None:
    task, state, _ = _four_agents()
    weights = torch.zeros(4, 16, requires_grad=True)  # linear policy around hover
    loss = torch.zeros(())
    obs = task.observe(state)
    terminated = []
    for _ in range(4):
        action = _hover(4, task) + 0.01 * torch.tanh(obs @ weights.T)
        res = task.step(state, action)
        terminated.append(res.terminated)
        loss = loss - res.reward.sum()
        state, obs = res.state, res.obs
    assert terminated[0][1:3].all()  # agents 1 and 2 reset after the first step
    loss.backward()
    assert torch.isfinite(weights.grad).all() and weights.grad.abs().sum() > 0


# ----------------------------------------------------------------------------- randomisation
def test_redraw_replaces_targets_and_truncates_everyone() -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=2, redraw_every_steps=2)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(3))
    old = task.target.pos_w.clone()
    state, _ = task.reset()
    hover = _hover(4, task)
    res = task.step(state, hover)
    assert not res.truncated.any() and torch.equal(task.target.pos_w, old)
    res = task.step(res.state, hover)
    assert res.truncated.all() and not res.terminated.any()
    assert task.target.pos_w.shape != old.shape or not torch.allclose(task.target.pos_w, old)
    assert res.state.episode_step.tolist() == [0, 0, 0, 0]
    # The restarted agents are placed around the NEW targets.
    rel = task.target_state(res.state.time_s).pos_w - res.state.quad.pos_w
    assert (_horizontal(rel) <= 5.0 + 1e-4).all() and (_horizontal(rel) >= 1.0 - 1e-4).all()
    # A fixed (given) target is never re-drawn.
    fixed = _task([(0.0, 0.0, H)], [(1.0, 0.0, 0.0)], agents=2, redraw_every_steps=1)
    s, _ = fixed.reset()
    assert not fixed.step(s, _hover(2, fixed)).truncated.any()


def _tilt_deg(quat: torch.Tensor) -> torch.Tensor:
    """Angle between body z and world z, deg: cos = 1 - 2 (qx^2 + qy^2)."""
    cos = 1 - 2 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)
    return torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0)))


def test_tilted_starts_cover_the_range_and_keep_the_rest_of_the_draw() -> None:
    args = ([(0.0, 0.0, H)], [(1.0, 0.0, 0.0)])
    level = _task(*args, agents=1024).reset()[0].quad
    tilted_task = _task(*args, agents=1024, start_tilt_max_deg=60.0)
    tilted = tilted_task.reset()[0].quad
    tilt = _tilt_deg(tilted.quat_wxyz)
    assert tilt.max() <= 60.0 + 1e-3 and tilt.max() > 59.0 and tilt.min() < 1.0  # uniform in [0, 60]
    assert abs(tilt.mean().item() - 30.0) < 2.0  # mean of U(0, 60); sd of the mean ~0.5
    # The tilt axis is horizontal and any direction: body z leans towards all four quadrants.
    z_body = torch.stack((
        2 * (tilted.quat_wxyz[:, 1] * tilted.quat_wxyz[:, 3] + tilted.quat_wxyz[:, 0] * tilted.quat_wxyz[:, 2]),
        2 * (tilted.quat_wxyz[:, 2] * tilted.quat_wxyz[:, 3] - tilted.quat_wxyz[:, 0] * tilted.quat_wxyz[:, 1]),
    ), -1)  # fmt: skip
    quadrant = torch.floor(torch.remainder(torch.atan2(z_body[:, 1], z_body[:, 0]), 2 * math.pi) / (math.pi / 2))
    assert torch.bincount(quadrant.long(), minlength=4).min() > 200
    # The tilt is drawn after everything else, so positions, velocities and drag are unchanged.
    assert torch.equal(level.pos_w, tilted.pos_w) and torch.equal(level.drag_lin_nspm, tilted.drag_lin_nspm)
    assert _tilt_deg(level.quat_wxyz).max() < 1e-3
    # Mid-run resets are tilted too: push every drone below ground and step once.
    state = tilted_task.reset()[0]
    low = state.quad._replace(pos_w=state.quad.pos_w - torch.tensor([0.0, 0.0, 10.0]))
    out = tilted_task.step(state._replace(quad=low), _hover(1024, tilted_task))
    assert out.terminated.all() and _tilt_deg(out.state.quad.quat_wxyz).max() > 55.0


@pytest.mark.parametrize("lo, hi", [(0.5, 1.5), (0.8, 0.9)])
def test_drag_randomisation_range(lo: float, hi: float) -> None:
    task = _task([(0.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=512, drag_scale_min=lo, drag_scale_max=hi)
    q = task.reset()[0].quad
    lin = q.drag_lin_nspm / torch.tensor(task.quad.airframe.drag_lin_nspm)
    quad = q.drag_quad_ns2pm2 / torch.tensor(task.quad.airframe.drag_quad_ns2pm2)
    assert torch.allclose(lin, quad) and torch.allclose(lin, lin[:, :1].expand(-1, 3))  # one scale
    s = lin[:, 0]
    assert s.min() >= lo - 1e-6 and s.max() <= hi + 1e-6
    # 512 uniform draws: the extremes come within 2 % of the range of its ends.
    assert s.min() < lo + 0.02 * (hi - lo) and s.max() > hi - 0.02 * (hi - lo)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_scenes": 0},
        {"agents_per_scene": 0},
        {"start_distance_min_m": 0.0},
        {"start_distance_min_m": 6.0},
        {"drag_scale_min": -0.1},
        {"drag_scale_min": 2.0},
        {"distance_m": 0.0},
        {"max_distance_m": 5.0},
        {"episode_steps": 0},
        {"redraw_every_steps": -1},
        {"start_tilt_max_deg": -1.0},
        {"start_tilt_max_deg": 181.0},
    ],
)
def test_invalid_config_raises_config_error(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        TaskConfig(**kwargs)


def test_target_scene_count_must_match() -> None:
    two = _lines([(0.0, 0.0, H)] * 2, [(0.0, 0.0, 0.0)] * 2)
    with pytest.raises(ConfigError, match="2 scenes"):
        TrackingTask(TaskConfig(num_scenes=3, agents_per_scene=1), target=two)
    task = TrackingTask(TaskConfig(num_scenes=2, agents_per_scene=1), target=two)
    with pytest.raises(ConfigError):
        task.set_target(two.select([0]))


# ----------------------------------------------------------------------------- metrics
def test_metrics_by_hand() -> None:
    # Static target at (3, 0, 1.5); yaw 0 except agent 3 (yaw pi, facing away).
    # 0: (0, 0, 1.5): straight ahead, 3 m -> e_h = e_v = 0, e_d = 0.
    # 1: (0, -1, 1.5): rel (3, 1, 0), left 1 -> right -1: e_h = -1/3; e_d = sqrt(10) - 3.
    # 2: (0, 0, 0.5): rel (3, 0, 1), up 1 -> down -1: e_v = (320/240)(-1/3) = -4/9;
    #    e_d = sqrt 10 - 3.
    # 3: facing away: lost, e_h = sign(right) = sign(-0) -> +1 (zero counts as +1).
    task = _task([(3.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=4)
    state = _state(
        task, [[0.0, 0.0, H], [0.0, -1.0, H], [0.0, 0.0, 0.5], [0.0, 0.0, H]], yaw=[0.0, 0.0, 0.0, math.pi]
    )
    e_h, e_v, e_d, lost = task.metrics(state)
    r10 = math.sqrt(10.0) - 3.0
    assert torch.allclose(e_h[:3], torch.tensor([0.0, -1.0 / 3.0, 0.0]), atol=1e-6)
    assert torch.allclose(e_v[:3], torch.tensor([0.0, 0.0, -4.0 / 9.0]), atol=1e-6)
    assert torch.allclose(e_d, torch.tensor([0.0, r10, r10, 0.0]), atol=1e-5)
    assert lost.tolist() == [False, False, False, True] and e_h[3].abs() == 1.0
    # Per-agent desired distance (the state's, as evaluation sets it): e_d = |p_t - p| - d_i.
    state = state._replace(distance_m=torch.tensor([1.5, 3.0, 4.5, 3.0]))
    e_d = task.metrics(state)[2]
    assert torch.allclose(e_d, torch.tensor([1.5, r10, math.sqrt(10.0) - 4.5, 0.0]), atol=1e-5)


def test_step_advances_the_scene_clock() -> None:
    # Target moving +x at 2 m/s: after one 30 ms step it is 0.06 m further; hovering drone
    # 3 m in front sees it at 3 - 0.06 = 2.94 m (noise off).
    task = _task([(0.0, 0.0, H)], [(2.0, 0.0, 0.0)], obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0)
    assert task.cfg.sim.ctrl_dt_s == 0.03
    res = task.step(_state(task, [[3.0, 0.0, H]], yaw=[math.pi]), _hover(1, task))
    assert torch.allclose(res.state.time_s, torch.tensor([0.03]))
    assert abs(res.obs[0, 10:13].norm().item() - 2.94) < 1e-3


@pytest.mark.slow  # compiles the dynamics and the task math with autograd: ~1 min on 2 cores
def test_compiled_task_step_equals_eager_with_resets_and_gradients() -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=4, episode_steps=15, max_distance_m=6.0)
    eager = TrackingTask(cfg, generator=torch.Generator().manual_seed(5))
    comp = TrackingTask(cfg, generator=torch.Generator().manual_seed(5), compile_dynamics=True)
    (se, obs_e), (sc, obs_c) = eager.reset(), comp.reset()
    assert torch.equal(obs_e, obs_c)  # resets run eager in both
    g = torch.Generator().manual_seed(2)
    a0 = torch.zeros(8, 4, requires_grad=True)
    loss_e = loss_c = 0.0
    resets = 0
    for _ in range(40):
        action = torch.tanh(a0 + 0.5 * torch.randn(8, 4, generator=g))
        re, rc = eager.step(se, action), comp.step(sc, action)
        assert torch.equal(re.terminated, rc.terminated) and torch.equal(re.truncated, rc.truncated)
        torch.testing.assert_close(rc.obs, re.obs, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(rc.reward, re.reward, rtol=1e-4, atol=1e-5)
        loss_e, loss_c = loss_e + re.reward.sum(), loss_c + rc.reward.sum()
        resets += int((re.terminated | re.truncated).sum())
        se, sc = re.state, rc.state
    assert resets >= 8  # the time limit alone resets every agent twice
    (grad_e,) = torch.autograd.grad(loss_e, a0, retain_graph=True)  # the actions are shared
    (grad_c,) = torch.autograd.grad(loss_c, a0)
    assert float(grad_e.abs().sum()) > 0
    torch.testing.assert_close(grad_c, grad_e, rtol=1e-3, atol=1e-5)


# ----------------------------------------------------------------------------- desired distance
def test_distance_observation_appends_d_and_the_range_error() -> None:
    # Drone at the origin facing +x, target at (4, 0, H - 0) i.e. 4 m ahead level: range 4 m.
    # Desired 2.5 m: the two extra numbers are d = 2.5 and |p^t_H| - d = 1.5; the first 16 are
    # the paper's observation unchanged.
    task = _task([(4.0, 0.0, H)], [(0.0, 0.0, 0.0)], obs_distance=True)
    assert task.cfg.obs_dim == 18 and TaskConfig().obs_dim == 16
    state = _state(task, [[0.0, 0.0, H]], distance_m=[2.5])
    obs = task.observe(state, noise=False)
    assert obs.shape == (1, 18)
    paper = _task([(4.0, 0.0, H)], [(0.0, 0.0, 0.0)]).observe(state, noise=False)
    assert torch.equal(obs[:, :16], paper)
    assert torch.allclose(obs[0, 16:], torch.tensor([2.5, 1.5]), atol=1e-6)


def test_desired_distance_is_drawn_per_agent_at_reset_and_kept_by_fixed_d_tasks() -> None:
    gen = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    base = TaskConfig(num_scenes=4, agents_per_scene=64)
    ranged = TaskConfig(num_scenes=4, agents_per_scene=64, distance_range_m=(1.0, 6.0))
    s_fixed, _ = TrackingTask(base, generator=gen()).reset()
    s_range, _ = TrackingTask(ranged, generator=gen()).reset()
    assert torch.equal(s_fixed.distance_m, torch.full((256,), 3.0))
    d = s_range.distance_m
    assert d.min() >= 1.0 and d.max() <= 6.0 and d.std() > 1.0  # uniform on [1, 6]: std 1.44
    # d is drawn after every other start value: the starts themselves are the fixed-d task's.
    assert torch.equal(s_fixed.quad.pos_w, s_range.quad.pos_w)


def test_reward_metrics_and_observation_read_the_state_distance() -> None:
    # Hovering 4 m in front of a static target: e_d and the distance reward use each agent's d.
    task = _task([(4.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=2, obs_distance=True,
                 obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0)  # fmt: skip
    state = _state(task, [[0.0, 0.0, H], [0.0, 0.0, H]], distance_m=[2.0, 4.0])
    assert torch.allclose(task.metrics(state)[2], torch.tensor([2.0, 0.0]), atol=1e-5)
    res = task.step(state, _hover(2, task))
    assert torch.allclose(res.terms.distance, -0.02 * res.obs[:, 17].abs(), atol=1e-6)  # the range error
    assert res.terms.distance[0] < -0.039 and res.terms.distance[1] > -1e-3
    assert torch.equal(res.state.distance_m, state.distance_m)


def test_mid_episode_distance_changes_follow_the_configured_rate() -> None:
    # Rate 2 /s at 30 ms: each agent changes with probability 0.06 per step; over 50 steps x 512
    # agents the count is binomial(25600, 0.06) = 1536 +- 38 (one std), drawn in [1, 6].
    task = _task([(0.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=512, distance_range_m=(1.0, 6.0),
                 distance_changes_per_s=2.0, episode_steps=10_000)  # fmt: skip
    state, _ = task.reset()
    changes = 0
    for _ in range(50):
        res = task.step(state, _hover(512, task))
        changes += int((res.state.distance_m != state.distance_m).sum())
        state = res.state
    assert abs(changes - 1536) < 4 * 38
    assert state.distance_m.min() >= 1.0 and state.distance_m.max() <= 6.0
    with pytest.raises(ConfigError, match="distance_range_m"):
        TaskConfig(distance_changes_per_s=1.0)
    with pytest.raises(ConfigError, match="distance_range_m"):
        TaskConfig(distance_range_m=(4.0, 2.0))


def test_auto_reset_redraws_d_for_the_reset_agents_only() -> None:
    # Two agents at the time limit on the next step, two not: only the first two get new d.
    task = _task([(0.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=4, distance_range_m=(1.0, 6.0), episode_steps=5)
    state = _state(task, [[3.0, 0.0, H]] * 4, yaw=[math.pi] * 4, episode_step=[4, 4, 0, 0],
                   distance_m=[7.5, 7.5, 7.5, 7.5])  # fmt: skip (7.5: outside the range, so a re-draw shows)
    res = task.step(state, _hover(4, task))
    assert res.truncated.tolist() == [True, True, False, False]
    d = res.state.distance_m
    assert (d[:2] <= 6.0).all() and torch.equal(d[2:], torch.tensor([7.5, 7.5]))
    assert torch.equal(res.state.episode_step, torch.tensor([0, 0, 1, 1]))


def test_cut_keeps_the_distance() -> None:
    task = _task([(4.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=2)
    state = _state(task, [[0.0, 0.0, H]] * 2, distance_m=[2.0, 5.0])
    assert torch.equal(TrackingTask.cut(state).distance_m, torch.tensor([2.0, 5.0]))


def test_heading_attitude_removes_the_yaw_and_the_quaternion_sign() -> None:
    # Roll 0.3 rad, pitch -0.2 rad at yaw 0, 2.0 and -2.5 rad (and its negated quaternion, the same
    # rotation): the heading-frame attitude is always the yaw-free q(roll, pitch, 0) with w >= 0.
    from stabletracker.dynamics.rotations import quat_from_euler

    roll, pitch = torch.tensor(0.3), torch.tensor(-0.2)
    want = quat_from_euler(roll, pitch, torch.tensor(0.0))
    task = _task([(4.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=4, obs_attitude="heading")
    world = _task([(4.0, 0.0, H)], [(0.0, 0.0, 0.0)], agents=4)
    state = _state(task, [[0.0, 0.0, H]] * 4)
    quats = [quat_from_euler(roll, pitch, torch.tensor(y)) for y in (0.0, 2.0, -2.5)]
    quats.append(-quats[1])
    state = state._replace(quad=state.quad._replace(quat_wxyz=torch.stack(quats)))
    obs = task.observe(state, noise=False)
    assert torch.allclose(obs[:, 3:7], want.expand(4, 4), atol=1e-6)
    # The other 12 numbers are the paper's; the paper's attitude is q_W itself.
    ref = world.observe(state, noise=False)
    assert torch.equal(obs[:, :3], ref[:, :3]) and torch.equal(obs[:, 7:], ref[:, 7:])
    assert torch.equal(ref[:, 3:7], state.quad.quat_wxyz)
    with pytest.raises(ConfigError, match="obs_attitude"):
        TaskConfig(obs_attitude="body")
