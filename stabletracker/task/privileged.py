"""What an asymmetric critic sees: the policy's observation and what only the simulator knows.

A policy that flies from the realistic sensor observes a lagging, noisy estimate, and no policy
observes its vehicle's drawn mass, delay or motor lag. Its value, though, depends on them: the
same estimate is worth less on a target that is turning away, or on a drone that answers 60 ms
late. A critic used only in training may read the simulator's state (an asymmetric actor-critic,
Pinto et al. 2018; docs/sources.md), which makes its TD targets cheaper to fit and, in SHAC, makes
the terminal value's gradient flow through the true state instead of the estimate.

Layout of :func:`critic_observation`, per agent (the policy's observation first, so that a
critic input is never shorter than the actor's):

``[policy obs (obs_dim), true obs without noise (base obs), target acceleration a^t_H (3) m/s^2,
mass, inertia and thrust scales (3), motor time constant (1) s, command delay (1) steps,
mean wind in H (2) m/s, gust RMS (1) m/s, sensing flag (1), sensor latency (1) steps,
pixel noise (1) px, range noise (1) fraction, dropout probability (1)]``

H is the heading frame of the observation (task/observation.py). Agents without a drawn world fly
the nominal vehicle in still air (scales 1, the simulator's motor lag and delay); agents that
observe the true state have the sensing flag and the sensor's numbers at 0. An evaluation's
``--perturb`` plant and wind are not read: the critic exists in training only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from stabletracker.dynamics.rotations import heading_rotation, rotate, yaw_of
from stabletracker.task.config import TaskConfig
from stabletracker.task.observation import task_observation
from stabletracker.task.state import TaskState

if TYPE_CHECKING:  # the task imports nothing from here; the trainer passes it in
    from stabletracker.task.tracking import TrackingTask

WORLD_DIM = 3 + 1 + 1 + 2 + 1  # scales, motor lag, delay, wind in H, gusts
SENSOR_DIM = 5  # flag, latency, pixel noise, range noise, dropout


def critic_dim(cfg: TaskConfig) -> int:
    """Length of :func:`critic_observation` for a task configured by ``cfg``."""
    return cfg.obs_dim + cfg.base_obs_dim + 3 + WORLD_DIM + SENSOR_DIM


def critic_observation(task: TrackingTask, state: TaskState, obs: Tensor) -> Tensor:
    """(N, :func:`critic_dim`) critic input for ``state``, whose policy observation is ``obs``
    (N, obs_dim). Differentiable w.r.t. the state and ``obs`` (pure; reads no generator)."""
    cfg, q = task.cfg, state.quad
    n, like = obs.shape[0], q.pos_w
    tgt = task.target_state(state.time_s)
    r_wh = heading_rotation(yaw_of(q.quat_wxyz))
    true_obs = task_observation(cfg, q, tgt.pos_w, tgt.vel_w, None, state.distance_m)
    world = state.world
    if world is None:
        ones = torch.ones(n, dtype=like.dtype, device=like.device)
        plant = [ones, ones, ones, ones * task.quad.motor_time_constant_s, ones * cfg.sim.command_delay_steps]
        wind = [torch.zeros(n, 3, dtype=like.dtype, device=like.device)]
    else:
        p = world.plant
        plant = [p.mass_scale, p.inertia_scale, p.thrust_scale, p.motor_time_constant_s, p.delay_steps.to(like.dtype)]
        mean_w = torch.stack(
            (world.wind_mps * torch.cos(world.wind_dir_rad), world.wind_mps * torch.sin(world.wind_dir_rad),
             torch.zeros_like(world.wind_mps)), dim=-1,
        )  # fmt: skip
        wind = [rotate(r_wh, mean_w)[:, :2], world.gust_mps.unsqueeze(-1)]
    return torch.cat(
        [obs, true_obs, rotate(r_wh, tgt.acc_w), torch.stack(plant, dim=-1).to(like.dtype), *wind,
         _sensor_part(cfg, state, n, like)], dim=-1,
    )  # fmt: skip


def _sensor_part(cfg: TaskConfig, state: TaskState, n: int, like: Tensor) -> Tensor:
    """(N, 5): 1 and the agent's sensor (drawn, else the configured one) where it senses, else 0."""
    p = state.perception
    if p is None:
        return torch.zeros(n, SENSOR_DIM, dtype=like.dtype, device=like.device)
    s = cfg.perception.sensor
    if p.draw is None:
        full = lambda v: torch.full((n,), float(v), dtype=like.dtype, device=like.device)  # noqa: E731
        numbers = [full(s.latency_steps), full(s.pixel_noise_px), full(s.range_noise_frac), full(s.dropout_prob)]
    else:
        d = p.draw
        numbers = [d.latency_steps, d.pixel_noise_px, d.range_noise_frac, d.dropout_prob]
    active = p.active.to(like.dtype)
    part = torch.stack([torch.ones_like(active), *(x.to(like.dtype) for x in numbers)], dim=-1)
    return part * active.unsqueeze(-1)
