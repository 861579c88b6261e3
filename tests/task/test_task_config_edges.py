"""The task's configuration and construction at their edges, by hand: each validation's message and
boundary, what the constructor keeps (plant, wind, believed camera, default generator, the
compiled path, the targets' dtype), consecutive noise keys, the exact start attitude, tilted
random starts, and the observation's noise sign."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from line_paths import line_target

from stabletracker.dynamics import Plant
from stabletracker.errors import ConfigError
from stabletracker.task import RewardWeights, TaskConfig, TrackingTask
from stabletracker.task.camera import CameraConfig
from stabletracker.task.observation import observation
from stabletracker.task.starts import random_start
from stabletracker.task.wind import WindConfig


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"num_scenes": 0}, "^num_scenes and agents_per_scene must be >= 1$"),
        ({"num_scenes": 10**8}, "^num_scenes x agents_per_scene must be at most 1,048,576 agents .*got 800,000,000$"),
        (
            {"start_distance_min_m": 3.0, "start_distance_max_m": 2.0},
            r"^need 0 < start_distance_min_m <= start_distance_max_m$",
        ),
        ({"start_tilt_max_deg": 181.0}, r"^start_tilt_max_deg must lie in \[0, 180\]$"),
        ({"drag_scale_min": 2.0, "drag_scale_max": 1.0}, "^need 0 <= drag_scale_min <= drag_scale_max$"),
        ({"distance_m": 0.0}, "^need distance_m > 0 and max_distance_m > start_distance_max_m$"),
        ({"episode_steps": 0}, "^episode_steps must be >= 1 and redraw_every_steps >= 0$"),
        ({"distance_range_m": (2.0, 12.0)}, r"^need 0 < distance_range_m\[0\] <= distance_range_m\[1\] < max_dist"),
        ({"distance_range_m": (0.0, 3.0)}, r"^need 0 < distance_range_m\[0\]"),
        ({"distance_changes_per_s": -1.0}, "^distance_changes_per_s must be >= 0$"),
        ({"distance_changes_per_s": 1.0}, "^distance_changes_per_s > 0 needs a distance_range_m to draw from$"),
        ({"obs_attitude": "body"}, "^obs_attitude must be one of world, heading, got 'body'$"),
    ],
)
def test_each_validation_names_its_rule(fields: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        TaskConfig(**fields)


def test_the_validations_accept_their_boundaries() -> None:
    TaskConfig(start_distance_min_m=2.0, start_distance_max_m=2.0)  # min == max: a fixed start distance
    TaskConfig(start_tilt_max_deg=180.0)
    TaskConfig(drag_scale_min=0.0, drag_scale_max=0.0)  # no drag at all
    TaskConfig(drag_scale_min=1.0, drag_scale_max=1.0)
    TaskConfig(distance_m=0.5)  # below 1 m is allowed
    TaskConfig(distance_range_m=(2.0, 2.0))  # a single distance
    TaskConfig(perception_fraction=0.0)  # nobody observes through the sensor
    TaskConfig(num_scenes=2**17, agents_per_scene=8)  # exactly the largest batch (2**20 agents)


def _line(n: int):
    return line_target(n, duration_s=4.0)


def test_the_constructor_keeps_what_it_is_given_and_defaults_the_rest() -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=1)
    plain = TrackingTask(cfg, target=_line(2))
    assert plain.wind is None and plain.believed_camera == cfg.camera and plain.quad.compiled is False
    assert plain.quad.body_mass_kg == plain.quad.mass_kg
    wind = WindConfig(speed_mps=2.0)
    cam = dataclasses.replace(CameraConfig(), mount_pitch_deg=7.0)
    task = TrackingTask(cfg, target=_line(2), plant=Plant(mass_scale=1.5), wind=wind, believed_camera=cam,
                        dtype=torch.float64)  # fmt: skip
    assert task.wind == wind and task.believed_camera == cam
    assert task.quad.body_mass_kg == pytest.approx(1.5 * task.quad.mass_kg)
    assert TrackingTask(cfg, target=_line(2), wind=WindConfig()).wind is None  # calm air: no wind at all
    assert task.target.pos_w.dtype == torch.float64  # float32 paths, float64 task
    # No generator: seed 0, the same as an explicit one.
    a, b = TrackingTask(cfg), TrackingTask(cfg, generator=torch.Generator().manual_seed(0))
    assert torch.equal(a.target.pos_w, b.target.pos_w) and torch.equal(a.agent_keys, b.agent_keys)
    # The compiled path is the sub-step one (lazy: nothing compiles until a step runs).
    fast = TrackingTask(cfg, target=_line(2), compile_dynamics=True)
    assert fast.quad.compiled and fast.quad._controlled_substep != fast.quad._controlled_substep_eager


def test_noise_keys_are_consecutive_and_stored_as_int64() -> None:
    task = TrackingTask(TaskConfig(num_scenes=2, agents_per_scene=3), generator=torch.Generator().manual_seed(2))
    assert torch.equal(torch.diff(task.agent_keys), torch.ones(5, dtype=torch.long))
    state, _ = task.reset_at(torch.zeros(6), torch.full((6,), 3.0), noise_key=torch.arange(6, dtype=torch.int32))
    assert state.noise_key.dtype == torch.long and state.noise_key.tolist() == list(range(6))


def test_a_start_in_front_faces_back_with_the_exact_quaternion() -> None:
    """In front of a target moving +x the drone yaws by pi: q = (cos(pi/2), 0, 0, sin(pi/2))."""
    task = TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=1), target=_line(1), dtype=torch.float64)
    state, _ = task.reset_at(torch.zeros(1), torch.full((1,), 3.0))
    assert torch.allclose(state.quad.quat_wxyz, torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64), atol=1e-15)


def test_random_starts_tilt_even_for_a_small_maximum() -> None:
    cfg = TaskConfig(num_scenes=8, agents_per_scene=8, start_tilt_max_deg=0.5)
    state, _ = TrackingTask(cfg, generator=torch.Generator().manual_seed(1)).reset()
    q = state.quad.quat_wxyz
    tilt_sin = 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)  # 1 - cos(tilt) of the body z axis
    assert (tilt_sin > 0).sum() > 50 and (tilt_sin < 1 - np.cos(np.radians(0.5)) + 1e-7).all()


def test_the_observation_adds_the_noise_to_the_relative_target() -> None:
    """Drone at the origin, level, yaw 0 (heading frame = world): the relative position and
    velocity are target minus drone plus the noise, exactly."""
    task = TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=1), target=_line(1), dtype=torch.float64)
    quad = task.quad.initial_state(1)
    tgt_p, tgt_v = (
        torch.tensor([[3.0, 1.0, 0.5]], dtype=torch.float64),
        torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64),
    )
    n_p, n_v = (
        torch.tensor([[0.1, -0.2, 0.3]], dtype=torch.float64),
        torch.tensor([[-0.05, 0.02, 0.01]], dtype=torch.float64),
    )
    obs = observation(quad, tgt_p, tgt_v, (n_p, n_v))
    assert torch.allclose(obs[:, 10:13], tgt_p + n_p, atol=1e-15) and torch.allclose(
        obs[:, 13:16], tgt_v + n_v, atol=1e-15
    )


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: CameraConfig(width_px=0), r"^camera\.width_px must be a positive integer, got 0$"),
        (lambda: CameraConfig(hfov_deg=0.0), r"^camera\.hfov_deg must be in \(0, 180\), got 0\.0$"),
        (lambda: CameraConfig(mount_pitch_deg=95.0), r"^camera\.mount_pitch_deg must be in \(-90, 90\), got 95\.0$"),
        (lambda: RewardWeights(tilt_free_deg=180.5), r"^reward tilt must be >= 0 and tilt_free_deg in \[0, 180\]$"),
        (lambda: RewardWeights(relative_velocity=-1.0), "^reward relative_velocity must be >= 0$"),
        (lambda: RewardWeights(image=-1.0), "^reward image must be >= 0 and image_smooth_rad > 0$"),
        (lambda: RewardWeights(image_slow_speed_mps=2.5, image_fast_speed_mps=2.5),
         "^reward image_slow_vertical must be >= 0 and 0 <= image_slow_speed_mps < image_fast_speed_mps$"),
    ],
)  # fmt: skip
def test_camera_and_reward_validations_name_their_rule(make, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        make()


def test_camera_and_reward_validations_accept_their_boundaries() -> None:
    CameraConfig(width_px=1, height_px=1)  # a one-pixel camera is odd but valid
    CameraConfig(hfov_deg=0.5)
    for free in (0.0, 0.5, 180.0):
        RewardWeights(tilt_free_deg=free)
    RewardWeights(image_slow_speed_mps=0.0, image_fast_speed_mps=0.1)


def test_a_float64_task_starts_and_draws_in_float64() -> None:
    """Clocks, desired distances and the random start values in the task's dtype: a float32 draw
    or clock would round every start (and the clock would drift over a long episode)."""
    task = TrackingTask(TaskConfig(num_scenes=2, agents_per_scene=2), generator=torch.Generator().manual_seed(0),
                        dtype=torch.float64)  # fmt: skip
    state, _ = task.reset()
    assert state.time_s.dtype == torch.float64 and state.distance_m.dtype == torch.float64
    assert all(v.dtype == torch.float64 for v in random_start(task.cfg, task.generator, task.dtype))


@pytest.mark.parametrize(("pos_m", "vel_mps"), [(0.02, 0.0), (0.0, 0.05), (0.0, 0.0)])
def test_observation_noise_is_on_when_either_part_is(pos_m: float, vel_mps: float) -> None:
    cfg = TaskConfig(num_scenes=1, agents_per_scene=2, obs_noise_pos_m=pos_m, obs_noise_vel_mps=vel_mps)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(0))
    state, _ = task.reset()
    diff = task.observe(state) - task.observe(state, noise=False)
    assert bool((diff[:, 10:13] != 0).any()) == (pos_m > 0) and bool((diff[:, 13:16] != 0).any()) == (vel_mps > 0)
    assert (diff[:, :10] == 0).all()
