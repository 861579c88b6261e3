"""Wiring of the tracking task: what the step feeds the reward (the previous action), and which way
an evaluation start is banked. Expected values are worked out by hand or with scipy's rotations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from line_paths import HEIGHT_M, line_target
from scipy.spatial.transform import Rotation

from stabletracker.errors import ConfigError
from stabletracker.task import RewardWeights, TaskConfig, TrackingTask
from stabletracker.task.observation import observation

H = HEIGHT_M  # target height, m


def _line_task(n_scenes: int, vel=(1.0, 0.0, 0.0), **cfg) -> TrackingTask:
    """Every scene a straight line p(t) = (0, 0, H) + v t, tabulated at 10 ms for 40 s."""
    c = TaskConfig(num_scenes=n_scenes, agents_per_scene=1, **cfg)
    return TrackingTask(c, target=line_target(n_scenes, vel), generator=torch.Generator().manual_seed(0))


def test_action_change_term_is_the_change_from_the_state_previous_action() -> None:
    """Agent k steps with a_k = a_prev,k + d_k, |d_k| chosen: the logged action-change term must be
    -c4 sqrt(|d_k|^2 + 1e-12) (reward.safe_norm), whatever the two actions themselves are. With
    c4 = 0.5: d = (0.2, 0.4, -0.4, 0.8) has |d| = 1 -> -0.5; d = 0 -> -0.5e-6; d = (0, 0.3, 0, 0.4)
    -> -0.25. A step that fed the action as its own previous action would log -0.5e-6 for all."""
    task = _line_task(3, reward=RewardWeights(action_change=0.5), obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0)
    state, _ = task.reset_at(torch.zeros(3), torch.full((3,), 3.0))
    hover = task.quad.hover_action
    prev = hover + torch.tensor([[0.1, -0.2, 0.3, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.1, 0.0, -0.1]])
    d = torch.tensor([[0.2, 0.4, -0.4, 0.8], [0.0, 0.0, 0.0, 0.0], [0.0, 0.3, 0.0, 0.4]])
    state = state._replace(prev_action=prev)
    res = task.step(state, prev + d)
    want = torch.tensor([-0.5, -0.5 * 1e-6, -0.25])
    assert torch.allclose(res.terms.action_change, want, rtol=0, atol=1e-6), res.terms.action_change
    # Not done: the next state's previous action is this step's action, and the next step's term
    # is measured from it.
    assert not (res.terminated | res.truncated).any()
    assert torch.equal(res.state.prev_action, prev + d)
    res2 = task.step(res.state, prev + d + torch.tensor([0.0, 0.0, 0.6, 0.0]))
    assert torch.allclose(res2.terms.action_change, torch.full((3,), -0.3), rtol=0, atol=1e-6)
    # and the total reward contains exactly that term
    others = sum(t for name, t in zip(res.terms._fields, res.terms, strict=True) if name != "action_change")
    assert torch.allclose(res.reward, others + want, rtol=0, atol=1e-6)


def _body_axes_world(quat_wxyz: torch.Tensor) -> np.ndarray:
    """(N, 3, 3) rotation matrices with scipy (scalar-last quaternions): columns are body x, y, z."""
    q = quat_wxyz.detach().double().numpy()
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


@pytest.mark.parametrize("perspective_deg", [0.0, 90.0, 180.0, 270.0])
def test_reset_at_banks_right_side_down_about_the_forward_axis(perspective_deg: float) -> None:
    """reset_at(tilt_deg=t) banks by t about the drone's forward axis, right side down: body y
    (FLU: left) then points up by sin(t), body x stays horizontal and still points at the target,
    and body z leans to the drone's right (world z of body z = cos t)."""
    task = _line_task(3)
    tilt = torch.tensor([0.0, 45.0, 75.0])
    state, _ = task.reset_at(torch.full((3,), perspective_deg), torch.full((3,), 3.0), tilt_deg=tilt)
    r = _body_axes_world(state.quad.quat_wxyz)
    rad = np.radians(tilt.numpy())
    x_b, y_b, z_b = r[:, :, 0], r[:, :, 1], r[:, :, 2]
    np.testing.assert_allclose(y_b[:, 2], np.sin(rad), atol=1e-6)  # left side up = right side down
    np.testing.assert_allclose(z_b[:, 2], np.cos(rad), atol=1e-6)
    np.testing.assert_allclose(x_b[:, 2], 0.0, atol=1e-6)
    to_target = task.target_state(state.time_s).pos_w.double().numpy() - state.quad.pos_w.double().numpy()
    to_target /= np.linalg.norm(to_target, axis=1, keepdims=True)
    np.testing.assert_allclose((x_b * to_target).sum(1), 1.0, atol=1e-6)
    # body z leans towards the drone's right, i.e. -y_level = forward x up (horizontal part)
    right = np.cross(x_b, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose((z_b * right).sum(1), np.sin(rad), atol=1e-6)


def test_recovery_runs_start_right_side_down_through_the_evaluation_rollout() -> None:
    """The recovery suite's bank reaches the simulator with its sign: after the first 30 ms step
    the body-y axis of a 75 deg run still points up by about sin 75 = 0.966 (the follower's roll
    rate is at most 3 rad/s, 5.2 deg in one step: >= sin 69.8 = 0.939)."""
    from stabletracker.baselines.follower import FollowerPolicy
    from stabletracker.evaluation.rollout import RunSpec, evaluate
    from stabletracker.evaluation.suites import suite_specs

    spec = next(s for s in suite_specs("recovery") if s.start_tilt_deg == 75.0)
    short = RunSpec(spec.trajectory, spec.speed_mps, spec.distance_m, spec.perspective_deg, 0.06,
                    start_tilt_deg=spec.start_tilt_deg)  # fmt: skip
    result = evaluate(FollowerPolicy(), [short])
    y_up = _body_axes_world(torch.as_tensor(result.drone_quat_wxyz[:, 0]))[0, 2, 1]
    assert y_up >= math.sin(math.radians(75.0 - 5.2)), y_up


def test_metrics_are_the_papers_image_errors_range_error_and_lost_by_hand() -> None:
    """TrackingTask.metrics on hand-placed drones (level, facing +x; default camera 640 x 480,
    90 deg horizontal FOV, so fx = fy = 320 px): target at (3, 0.3, -0.2) m relative -> right
    -0.3, down 0.2, depth 3 -> e_H = 2 * 320 * (-0.1) / 640 = -0.1, e_V = 2 * 320 * (0.2 / 3) / 480
    = 0.0889, e_d = |(3, 0.3, -0.2)| - d. Target behind (-3, 0.3, 0.2): lost, e_H = sign(right) =
    -1, e_V = sign(down) = -1. Target at depth 1 m, 2 m to the left (right = -2): e_H raw -2,
    outside the image, so lost and clipped to -1; e_V 0. d per agent 3, 2.5 and 4 m."""
    task = _line_task(3)
    state, _ = task.reset_at(torch.zeros(3), torch.tensor([3.0, 2.5, 4.0]))
    tgt = task.target_state(state.time_s).pos_w
    rel = torch.tensor([[3.0, 0.3, -0.2], [-3.0, 0.3, 0.2], [1.0, 2.0, 0.0]])
    level = torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(3, 4)
    state = state._replace(quad=state.quad._replace(pos_w=tgt - rel, quat_wxyz=level.clone()))
    e_h, e_v, e_d, lost = task.metrics(state)
    want_d = torch.tensor([math.sqrt(9.13) - 3.0, math.sqrt(9.13) - 2.5, math.sqrt(5.0) - 4.0])
    assert torch.allclose(e_h, torch.tensor([-0.1, -1.0, -1.0]), atol=1e-6), e_h
    assert torch.allclose(e_v, torch.tensor([0.2 / 3 * 640 / 480, -1.0, 0.0]), atol=1e-6), e_v
    assert torch.allclose(e_d, want_d, atol=1e-5), e_d
    assert lost.tolist() == [False, True, True]


def _float64_line_task(n_scenes: int) -> TrackingTask:
    """_line_task's scenes in a float64 task (its targets and inputs stay float32)."""
    line = _line_task(n_scenes)
    c = TaskConfig(num_scenes=n_scenes, agents_per_scene=1)
    return TrackingTask(c, target=line.target, generator=torch.Generator().manual_seed(0), dtype=torch.float64)


def test_reset_at_places_each_run_by_hand_in_the_tasks_dtype_with_its_own_noise_key() -> None:
    """Target on the line at (0, 0, H) moving +x: perspective 90 deg is its left (+y). Inputs
    are float32; a float64 task must hold every start value in float64 (a float32 value would
    round the start: ~1e-7 relative, 30 s of flight makes that visible)."""
    task = _float64_line_task(2)
    keys = torch.tensor([11, -5])
    # The inputs' own values (float32 2.1 m is 2.0999999 m) must then be used in float64: the
    # angles especially, whose float32 sine and cosine are ~1e-8 off.
    dist = torch.tensor([2.1, 3.3])
    d64 = dist.double()
    state, obs = task.reset_at(torch.tensor([90.0, 180.0]), dist, drag_scale=torch.tensor([0.5, 1.5]), noise_key=keys)
    q = state.quad
    for name, t in [*q._asdict().items(), ("time_s", state.time_s), ("distance_m", state.distance_m), ("obs", obs)]:
        assert t.dtype == torch.float64, name
    expected = torch.tensor([[0.0, float(d64[0]), H], [-float(d64[1]), 0.0, H]], dtype=torch.float64)
    assert torch.allclose(q.pos_w, expected, atol=1e-12, rtol=0)
    assert torch.equal(state.distance_m, d64)
    # A bank of 20.1 deg about the forward axis: the body z axis tilts to cos(20.1 deg) up.
    tilt = torch.tensor([20.1, 20.1])
    tilted, _ = task.reset_at(torch.tensor([90.0, 180.0]), dist, tilt_deg=tilt)
    up = _body_axes_world(tilted.quad.quat_wxyz)[:, :, 2][:, 2]
    assert np.allclose(up, math.cos(math.radians(float(tilt[0]))), atol=1e-12, rtol=0)
    assert torch.equal(state.noise_key, keys) and not torch.equal(state.noise_key, task.agent_keys)
    nominal = task.quad.initial_state(1).drag_lin_nspm  # the airframe's coefficients
    assert torch.allclose(q.drag_lin_nspm, torch.tensor([[0.5], [1.5]], dtype=torch.float64) * nominal)
    # Without a drag scale: nominal (1) in the task's dtype; the drone faces the target, level.
    state, _ = task.reset_at(torch.tensor([0.0, 90.0]), torch.tensor([3.0, 3.0]))
    assert torch.equal(state.quad.drag_lin_nspm, nominal.expand(2, 3))
    yaw = [math.degrees(2 * math.atan2(float(w[3]), float(w[0]))) % 360 for w in state.quad.quat_wxyz]
    assert yaw == pytest.approx([180.0, 270.0])  # in front looks back along -x; at the left, along -y


def test_set_target_replaces_the_paths_in_the_tasks_dtype_and_checks_the_scene_count() -> None:
    task = _float64_line_task(2)
    other = _line_task(2, vel=(0.0, 2.0, 0.0)).target  # float32, moving +y at 2 m/s
    task.set_target(other)
    ts = task.target_state(torch.tensor([1.0, 2.0], dtype=torch.float64))
    assert ts.pos_w.dtype == torch.float64
    assert torch.allclose(ts.pos_w, torch.tensor([[0.0, 2.0, H], [0.0, 4.0, H]], dtype=torch.float64), atol=1e-5)
    with pytest.raises(ConfigError, match="^target has 3 scenes, task expects 2$"):
        task.set_target(_line_task(3).target)


def test_a_restart_in_training_starts_at_the_targets_velocity_with_the_after_reset_noise() -> None:
    """Paper Sec. III-D: a (re)started drone moves with the target. Every agent truncates at the
    3-step limit: the new state's velocity is the target's (+1 m/s along x), and its observation
    carries the noise of stream 1 at that step (task/noise.py), not stream 0's and not none."""
    task = _line_task(4, episode_steps=3)
    state, _ = task.reset()
    for _ in range(2):
        state = task.step(state, task.quad.hover_action.expand(4, 4)).state
    res = task.step(state, task.quad.hover_action.expand(4, 4))
    assert res.truncated.all() and (res.state.episode_step == 0).all()
    assert torch.allclose(res.state.quad.vel_w, torch.tensor([[1.0, 0.0, 0.0]] * 4))
    tgt = task.target_state(res.state.time_s)
    after_reset = task._noise(res.state.noise_key, res.state.noise_step, 1)
    expected = observation(res.state.quad, tgt.pos_w, tgt.vel_w, after_reset)
    assert torch.equal(res.obs, expected)
    assert not torch.allclose(res.obs, observation(res.state.quad, tgt.pos_w, tgt.vel_w), atol=1e-4)


def test_ground_term_is_measured_from_the_task_crash_height() -> None:
    """The task hands its own crash height (TaskConfig.min_height_m) to the ground term: with the
    floor 0.2 m below the target's height H, a 0.5 m margin and no look-ahead, an agent flying at
    height z pays -(0.5 - (z - (H - 0.2))) per step, ~-0.3; measured from z = 0 it would pay 0."""
    w = RewardWeights(ground=1.0, ground_margin_m=0.5, ground_lookahead_s=0.0)
    task = _line_task(2, reward=w, min_height_m=H - 0.2, obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0)
    state, _ = task.reset_at(torch.zeros(2), torch.full((2,), 3.0))
    res = task.step(state, task.quad.hover_action.expand(2, -1))
    z_m = res.state.quad.pos_w[:, 2]
    assert not res.terminated.any()
    assert torch.allclose(res.terms.ground, -(0.5 - (z_m - (H - 0.2))), rtol=0, atol=1e-6), res.terms.ground
    assert (res.terms.ground < -0.25).all()
