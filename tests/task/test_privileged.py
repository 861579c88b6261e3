"""The asymmetric critic's input (task/privileged.py): each block by hand values, and its
gradient w.r.t. the true state by finite differences."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from stabletracker.dynamics import AgentPlant
from stabletracker.dynamics.rotations import quat_from_yaw
from stabletracker.targets import SampledTrajectory
from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.privileged import SENSOR_DIM, WORLD_DIM, critic_dim, critic_observation
from stabletracker.task.randomisation import AgentWorld, RandomisationConfig
from stabletracker.task.sensing import SensorDraw


def _accelerating_target(dtype: torch.dtype = torch.float32) -> SampledTrajectory:
    """A target that starts at (0, 0, 1.5) m at rest and accelerates at 2 m/s^2 along +x (5 s)."""
    t = np.arange(0, 5.0, 0.01)
    pos = np.stack([t * t, 0 * t, 0 * t + 1.5], -1)
    vel = np.stack([2 * t, 0 * t, 0 * t], -1)
    acc = np.stack([0 * t + 2.0, 0 * t, 0 * t], -1)
    return SampledTrajectory.from_arrays(pos, vel, acc, 0 * t, dt_s=0.01, periodic=False, name="accel", dtype=dtype)


def _task(**kw) -> TrackingTask:
    cfg = TaskConfig(num_scenes=1, agents_per_scene=2, obs_distance=True, **kw)
    return TrackingTask(cfg, target=_accelerating_target())


def _yawed(state, yaw_rad: float):
    """The state with every drone at yaw ``yaw_rad`` (level)."""
    n = state.quad.pos_w.shape[0]
    quat = quat_from_yaw(torch.full((n,), yaw_rad))
    return state._replace(quad=state.quad._replace(quat_wxyz=quat))


def _split(task: TrackingTask, x: torch.Tensor) -> dict[str, torch.Tensor]:
    c, i = task.cfg, 0
    out = {}
    for name, width in (("obs", c.obs_dim), ("true", c.base_obs_dim), ("acc", 3), ("world", WORLD_DIM),
                        ("sensor", SENSOR_DIM)):  # fmt: skip
        out[name], i = x[:, i : i + width], i + width
    assert i == x.shape[1] == critic_dim(c)
    return out


def test_policy_obs_true_obs_and_the_target_acceleration_in_the_heading_frame() -> None:
    task = _task(obs_noise_pos_m=0.5)  # a noisy policy observation, so "true" differs from it
    state, obs = task.reset()
    state = _yawed(state, math.pi / 2)  # facing +y: world +x is the heading frame's -y
    obs = task.observe(state)
    parts = _split(task, critic_observation(task, state, obs))
    assert torch.equal(parts["obs"], obs)
    assert torch.equal(parts["true"], task.observe(state, noise=False))
    assert not torch.allclose(parts["true"], obs)
    torch.testing.assert_close(parts["acc"], torch.tensor([[0.0, -2.0, 0.0]] * 2), atol=1e-6, rtol=0)


def test_no_drawn_world_is_the_nominal_vehicle_in_still_air_and_no_sensor() -> None:
    task = _task()
    state, obs = task.reset()
    parts = _split(task, critic_observation(task, state, obs))
    tau = task.quad.motor_time_constant_s
    expected = torch.tensor([1.0, 1.0, 1.0, tau, task.cfg.sim.command_delay_steps, 0.0, 0.0, 0.0])
    torch.testing.assert_close(parts["world"], expected.expand(2, -1))
    assert torch.equal(parts["sensor"], torch.zeros(2, SENSOR_DIM))


def test_a_drawn_world_gives_its_vehicle_and_the_wind_in_the_heading_frame() -> None:
    rnd = RandomisationConfig(mass_scale=(0.9, 1.1))
    task = _task(randomisation=rnd)
    state, obs = task.reset()
    plant = AgentPlant(torch.tensor([1.2, 0.9]), torch.tensor([0.7, 1.3]), torch.tensor([0.8, 1.1]),
                       torch.tensor([0.06, 0.02]), torch.tensor([2, 0]))  # fmt: skip
    # Agent 0: 3 m/s blowing towards +x (east), agent 1: 1 m/s towards +y; both drones face +y.
    world = AgentWorld(plant, torch.tensor([3.0, 1.0]), torch.tensor([0.0, math.pi / 2]), torch.tensor([1.5, 0.0]))
    state = _yawed(state._replace(world=world), math.pi / 2)
    parts = _split(task, critic_observation(task, state, obs))
    expected = torch.tensor([[1.2, 0.7, 0.8, 0.06, 2.0, 0.0, -3.0, 1.5],
                             [0.9, 1.3, 1.1, 0.02, 0.0, 1.0, 0.0, 0.0]])  # fmt: skip
    torch.testing.assert_close(parts["world"], expected, atol=1e-6, rtol=0)


def test_the_sensor_part_is_each_sensing_agents_own_sensor_and_zero_for_the_others() -> None:
    task = _task(perception=PerceptionConfig.from_spec("realistic,latency_steps=3,dropout_prob=0.1"))
    state, obs = task.reset()
    assert state.perception is not None
    active = torch.tensor([True, False])
    configured = state.perception._replace(active=active, draw=None)
    parts = _split(task, critic_observation(task, state._replace(perception=configured), obs))
    s = task.cfg.perception.sensor
    torch.testing.assert_close(parts["sensor"], torch.tensor([[1.0, 3.0, s.pixel_noise_px, s.range_noise_frac, 0.1],
                                                             [0.0] * 5]))  # fmt: skip
    draw = SensorDraw(torch.tensor([1, 2]), torch.tensor([4.0, 1.0]), torch.tensor([0.02, 0.1]),
                      torch.tensor([0.15, 0.0], dtype=torch.float64))  # fmt: skip
    drawn = state.perception._replace(active=torch.tensor([False, True]), draw=draw)
    parts = _split(task, critic_observation(task, state._replace(perception=drawn), obs))
    torch.testing.assert_close(parts["sensor"], torch.tensor([[0.0] * 5, [1.0, 2.0, 1.0, 0.1, 0.0]]))


@pytest.mark.parametrize("history", [0, 2])
def test_the_width_is_what_critic_dim_says(history: int) -> None:
    task = _task(obs_history_steps=history)
    state, obs = task.reset()
    assert critic_observation(task, state, obs).shape == (2, critic_dim(task.cfg))
    assert critic_dim(task.cfg) == task.cfg.obs_dim + task.cfg.base_obs_dim + 3 + 8 + 5


def test_gradient_wrt_the_true_position_matches_finite_differences() -> None:
    cfg = TaskConfig(num_scenes=1, agents_per_scene=2, obs_distance=True)
    task = TrackingTask(cfg, target=_accelerating_target(torch.float64), dtype=torch.float64)
    state, obs = task.reset()
    state = _yawed(state, 0.3)
    pos0 = state.quad.pos_w.detach().clone()

    def true_part(pos: torch.Tensor) -> torch.Tensor:
        s = state._replace(quad=state.quad._replace(pos_w=pos))
        return _split(task, critic_observation(task, s, obs))["true"]

    assert torch.autograd.gradcheck(true_part, (pos0.requires_grad_(),), eps=1e-6, atol=1e-7)


def test_the_step_hands_the_state_before_the_reset_with_its_graph() -> None:
    """``StepResult.final_state`` is what ``final_obs`` observes (not the restarted state) and
    carries the gradient to the action: the critic's terminal value needs both."""
    task = TrackingTask(dataclasses.replace(TaskConfig(num_scenes=1, agents_per_scene=2), episode_steps=1))
    state, _ = task.reset()
    action = task.quad.hover_action.expand(2, 4).clone().requires_grad_()
    res = task.step(state, action)
    assert res.truncated.all() and res.final_state is not None  # every agent restarted
    assert torch.equal(task.observe(res.final_state), res.final_obs)
    assert not torch.equal(res.final_state.quad.pos_w, res.state.quad.pos_w)
    true_obs = _split(task, critic_observation(task, res.final_state, res.final_obs))["true"]
    (grad,) = torch.autograd.grad(true_obs.sum(), action)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
