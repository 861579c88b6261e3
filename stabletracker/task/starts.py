"""Where agents (re)start, and what is drawn anew at a (re)start: the start pose, the desired
distance, the random target paths, each agent's vehicle and wind, and whether it observes
through the sensor.

Start poses, distances and paths are drawn from the task's generator (``torch.Generator``, in a
fixed order so that a configuration keeps its random stream when an option it does not use is
added); the vehicle and sensor draws are counter-based per agent (task/noise.py), so they are
the same alone or in any batch and touch no generator.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from torch import Tensor

from stabletracker.dynamics import Quadrotor, QuadState
from stabletracker.dynamics.rotations import quat_from_axis_angle, quat_from_yaw, quat_mul
from stabletracker.targets import SampledTrajectory, TargetState
from stabletracker.targets.agile import random_agile_paths
from stabletracker.targets.random_paths import random_closed_splines
from stabletracker.task import noise
from stabletracker.task import perception as perc
from stabletracker.task.config import TaskConfig
from stabletracker.task.perception import PerceptionConfig, PerceptionState
from stabletracker.task.randomisation import AgentWorld, RandomisationConfig, draw_sensor, draw_world, harsh_agents

PERCEPTION_MIX_FORK = 3  # noise.fork branch of the per-agent perception draw (1, 2: estimator; 7: gusts)


def uniform(gen: torch.Generator, n: int, lo: float, hi: float, dtype: torch.dtype) -> Tensor:
    """(n,) uniform in [lo, hi) from ``gen``, on its device."""
    u = torch.rand(n, generator=gen, device=gen.device, dtype=dtype)
    return lo + (hi - lo) * u


def start_state(
    quad_model: Quadrotor, cfg: TaskConfig, tgt_pos_w: Tensor, tgt_vel_w: Tensor, bearing_rad: Tensor,
    dist_m: Tensor, dz_m: Tensor, drag_scale: Tensor, tilt_axis_rad: Tensor | None = None,
    tilt_rad: Tensor | None = None,
) -> QuadState:  # fmt: skip
    """Drones at ``dist_m`` from the target at world bearing ``bearing_rad``, with the
    target's velocity, yawed to face it (paper Sec. III-D); then, if given, tilted by
    ``tilt_rad`` about the horizontal world axis at angle ``tilt_axis_rad`` (pure)."""
    offset = torch.stack((torch.cos(bearing_rad), torch.sin(bearing_rad), torch.zeros_like(dist_m)), -1)
    pos = tgt_pos_w + dist_m.unsqueeze(-1) * offset
    z = (pos[:, 2] + dz_m).clamp(min=cfg.min_start_height_m)
    pos = torch.stack((pos[:, 0], pos[:, 1], z), -1)
    yaw = bearing_rad + math.pi  # look back at the target
    quat = quat_from_yaw(yaw)
    if tilt_rad is not None and tilt_axis_rad is not None:
        axis = torch.stack((torch.cos(tilt_axis_rad), torch.sin(tilt_axis_rad), torch.zeros_like(tilt_rad)), -1)
        quat = quat_mul(quat_from_axis_angle(axis, tilt_rad), quat)  # world-frame tilt after the yaw
    return quad_model.initial_state(
        pos.shape[0],
        pos_w=pos,
        quat_wxyz=quat,
        vel_w=tgt_vel_w,
        drag_scale=drag_scale.unsqueeze(-1),
    )


def random_start(cfg: TaskConfig, gen: torch.Generator, dtype: torch.dtype) -> tuple[Tensor, ...]:
    """Random start parameters (N,) each: bearing rad, distance m, height offset m, drag scale
    and, with ``start_tilt_max_deg`` > 0, tilt axis rad and tilt rad; always drawn in this
    order (level starts draw no tilt, so their random stream is the paper set-up's)."""
    n = cfg.num_agents
    start = (
        uniform(gen, n, 0.0, 2 * math.pi, dtype),
        uniform(gen, n, cfg.start_distance_min_m, cfg.start_distance_max_m, dtype),
        uniform(gen, n, cfg.start_height_offset_min_m, cfg.start_height_offset_max_m, dtype),
        uniform(gen, n, cfg.drag_scale_min, cfg.drag_scale_max, dtype),
    )
    if cfg.start_tilt_max_deg > 0:
        max_tilt_rad = math.radians(cfg.start_tilt_max_deg)
        start += (uniform(gen, n, 0.0, 2 * math.pi, dtype), uniform(gen, n, 0.0, max_tilt_rad, dtype))
    return start


def evaluation_start(
    quad_model: Quadrotor, cfg: TaskConfig, tgt: TargetState, perspective_deg: Tensor, distance_m: Tensor,
    drag_scale: Tensor, tilt_deg: Tensor | None,
) -> QuadState:  # fmt: skip
    """Each agent at ``distance_m`` (N,) from its target at clock angle ``perspective_deg`` (N,)
    relative to the target's heading (0 in front, 90 its left), level with it, banked by
    ``tilt_deg`` (N,) about its forward axis if given (right side down)."""
    heading = torch.atan2(tgt.vel_w[:, 1], tgt.vel_w[:, 0])  # 0 for a target at rest
    bearing = heading + torch.deg2rad(perspective_deg)
    tilt = None if tilt_deg is None else torch.deg2rad(tilt_deg)
    return start_state(
        quad_model, cfg, tgt.pos_w, tgt.vel_w, bearing, distance_m, torch.zeros_like(distance_m), drag_scale,
        None if tilt is None else bearing + math.pi,  # the drone's forward axis (it faces the target)
        tilt,
    )  # fmt: skip


def random_distance(cfg: TaskConfig, gen: torch.Generator, dtype: torch.dtype) -> Tensor | None:
    """(N,) desired distances drawn from ``distance_range_m``; None (no draw) for a fixed d."""
    rng = cfg.distance_range_m
    return None if rng is None else uniform(gen, cfg.num_agents, rng[0], rng[1], dtype)


def changed_distance(cfg: TaskConfig, gen: torch.Generator, distance_m: Tensor) -> Tensor:
    """Mid-episode re-draws of d (``distance_changes_per_s``): each agent independently with
    probability rate * dt per control step. No draw at all when the rate is 0."""
    rate = cfg.distance_changes_per_s
    if rate <= 0:
        return distance_m
    change = uniform(gen, cfg.num_agents, 0.0, 1.0, distance_m.dtype) < rate * cfg.sim.ctrl_dt_s
    drawn = random_distance(cfg, gen, distance_m.dtype)
    assert drawn is not None  # guaranteed by TaskConfig validation
    return torch.where(change, drawn, distance_m)


def training_targets(
    cfg: TaskConfig, gen: torch.Generator, device: torch.device, dtype: torch.dtype
) -> SampledTrajectory:
    """One random path per scene: closed loops, the last ``agile_fraction`` of the scenes
    drone-like manoeuvres (drawn after the loops, so the loops keep their stream)."""
    seed = int(torch.randint(0, 2**62, (1,), generator=gen, device=gen.device).item())
    cpu_gen = torch.Generator().manual_seed(seed)
    loops = random_closed_splines(cfg.num_scenes, cpu_gen, cfg.paths)
    n_agile = round(cfg.agile_fraction * cfg.num_scenes)
    if n_agile:
        agile = random_agile_paths(n_agile, cpu_gen, dataclasses.replace(cfg.agile, dt_s=cfg.paths.dt_s))
        loops = SampledTrajectory.stack([loops.select(list(range(cfg.num_scenes - n_agile))), agile])
    return loops.to(device, dtype)


def world_start(
    randomisation: RandomisationConfig | None, motor_time_constant_s: float, key: Tensor, step: Tensor,
    dtype: torch.dtype,
) -> AgentWorld | None:  # fmt: skip
    """Each agent's vehicle and wind for a (re)start at ``step`` (None without randomisation)."""
    if randomisation is None:
        return None
    return draw_world(randomisation, motor_time_constant_s, key, step, dtype)


def task_perception(cfg: TaskConfig) -> PerceptionConfig | None:
    """The task's realistic perception (None: ideal), its frame buffer as long as the longest
    latency the randomisation draws (as the simulator's command queue is for the delay)."""
    if not cfg.perception.realistic:
        return None
    return dataclasses.replace(cfg.perception, sensor=cfg.randomisation.sensor_buffer(cfg.perception.sensor))


def perception_start(
    cfg: TaskConfig, perception: PerceptionConfig | None, quad: QuadState, tgt: TargetState, key: Tensor,
    step: Tensor,
) -> PerceptionState | None:  # fmt: skip
    """A locked track on every agent's target, and which agents observe through it
    (``perception_fraction``, a counter-based draw: no generator is touched); None without
    realistic perception."""
    if perception is None:
        return None
    draw = draw_sensor(cfg.randomisation, perception.sensor, key, step, quad.pos_w.dtype)
    state = perc.perception_reset(perception, cfg.sim.ctrl_dt_s, quad, tgt.pos_w, tgt.vel_w, key, step, draw)[0]
    if cfg.perception_fraction < 1.0:  # harsh agents (randomisation.harsh_fraction) always sense
        u = noise.uniform(noise.fork(key, PERCEPTION_MIX_FORK), step, 0, 1)[:, 0]
        state = state._replace(active=(u < cfg.perception_fraction) | harsh_agents(cfg.randomisation, key, step))
    return state
