"""Targets that manoeuvre like a drone: sudden stops, reversals and sharp turns.

The training loops (random_paths.py) are smooth splines whose speed changes slowly; a drone
target (the paper's real-world run follows a DJI quadrotor) brakes from 5 m/s to a stop, turns
back and climbs within a second or two. A path here is a sequence of segments of 0.7-3 s, each
commanding a new velocity: a stop, a reversal, or a turn of up to 150 deg at a new speed, with a
climb or descent of up to ``climb_max_mps``. The target follows the command like a vehicle: its
acceleration points at the velocity error, is at most ``acc_max_mps2`` (drawn per path, 5-10 m/s^2)
and changes at most ``jerk_max_mps3`` per second (no jumps in acceleration).

Closed by construction so that it can be looped like the training splines: the path runs
forwards for ``half_duration_s`` from rest to a stop, then retraces itself backwards to the start
(the second half is the first in reverse: positions, negated velocities and the same
accelerations, continuous at both turning points). Tabulated on ``dt_s`` as a periodic
:class:`SampledTrajectory`.

Held-out paths for evaluation, ``agile<K>``, come from their own seed (``AGILE_SEED + K``), which
no training draw uses (training draws from the run seed's generator).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from stabletracker.errors import ConfigError
from stabletracker.targets.sampled import SampledTrajectory, curvature_from_derivatives

AGILE_SEED = 20_261_221
AGILE_PREFIX = "agile"


@dataclass(frozen=True)
class AgileConfig:
    """Drone-like manoeuvres; see the module docstring."""

    speed_max_mps: float = 5.0  # commanded horizontal speeds are drawn in [speed_min_mps, this]
    speed_min_mps: float = 0.5
    acc_max_mps2: tuple[float, float] = (5.0, 10.0)  # the path's acceleration limit, drawn per path
    jerk_max_mps3: float = 40.0
    response_s: float = 0.25  # how fast the target closes its velocity error (before the limits)
    segment_s: tuple[float, float] = (0.7, 3.0)
    stop_prob: float = 0.2  # of a segment: stop (and hover) ...
    reverse_prob: float = 0.2  # ... or turn back; otherwise turn by up to max_turn_deg
    max_turn_deg: float = 150.0
    climb_max_mps: float = 1.0
    height_m: tuple[float, float] = (1.0, 4.0)  # the target stays in this height band
    half_duration_s: float = 20.0  # forwards, then the same backwards: a period of twice this
    dt_s: float = 0.01

    def __post_init__(self) -> None:
        if not 0 < self.speed_min_mps <= self.speed_max_mps < math.inf:
            raise ConfigError(f"agile speeds need 0 < speed_min_mps <= speed_max_mps, got "
                              f"{self.speed_min_mps}, {self.speed_max_mps}")  # fmt: skip
        lo, hi = self.acc_max_mps2
        if not 0 < lo <= hi < math.inf or not 0 < self.jerk_max_mps3 < math.inf:
            raise ConfigError("agile acc_max_mps2 needs 0 < lo <= hi and jerk_max_mps3 > 0 (finite)")
        s_lo, s_hi = self.segment_s
        if not 0 < s_lo <= s_hi < self.half_duration_s or not 0 < self.response_s < math.inf:
            raise ConfigError("agile segment_s needs 0 < lo <= hi < half_duration_s, response_s > 0")
        if not (0 <= self.stop_prob and 0 <= self.reverse_prob and self.stop_prob + self.reverse_prob <= 1):
            raise ConfigError("agile stop_prob and reverse_prob must be >= 0 with a sum <= 1")
        h_lo, h_hi = self.height_m
        if not 0 < h_lo < h_hi < math.inf or not 0 <= self.climb_max_mps < math.inf:
            raise ConfigError("agile height_m needs 0 < lo < hi, climb_max_mps >= 0 (finite)")
        if not 0 < self.dt_s <= 0.05 or not self.half_duration_s <= 600:
            raise ConfigError("agile dt_s must lie in (0, 0.05] s and half_duration_s be <= 600 s")


def _half_paths(rand: np.random.Generator, cfg: AgileConfig, count: int) -> tuple[np.ndarray, ...]:
    """Position, velocity, acceleration (count, n + 1, 3) of ``count`` forward halves, from rest
    to a stop; vectorised over the paths (every path draws at every segment change of any path,
    so the draws are a function of ``rand`` and ``count`` alone)."""
    n, dt, b = round(cfg.half_duration_s / cfg.dt_s), cfg.dt_s, count
    acc_max = rand.uniform(*cfg.acc_max_mps2, size=(b, 1))
    pos, vel, acc = np.zeros((b, n + 1, 3)), np.zeros((b, n + 1, 3)), np.zeros((b, n + 1, 3))
    pos[:, 0, 2] = rand.uniform(*cfg.height_m, size=b)
    heading, v_cmd, t_next = rand.uniform(0, 2 * math.pi, size=b), np.zeros((b, 3)), np.zeros(b)
    stop_from = n - round(2.0 / dt)  # the last 2 s: come to rest, so that the retrace joins smoothly
    flip_z = np.array([1.0, 1.0, -1.0])
    for k in range(n):
        t = k * dt
        if k >= stop_from:
            v_cmd = np.zeros((b, 3))
        else:
            new = t >= t_next
            if new.any():
                seg, kind, speed, turn, climb = (rand.uniform(size=b) for _ in range(5))
                t_next = np.where(new, t + cfg.segment_s[0] + (cfg.segment_s[1] - cfg.segment_s[0]) * seg, t_next)
                speed = cfg.speed_min_mps + (cfg.speed_max_mps - cfg.speed_min_mps) * speed
                speed = np.where(kind < cfg.stop_prob, 0.0, speed)
                reverse = (kind >= cfg.stop_prob) & (kind < cfg.stop_prob + cfg.reverse_prob)
                turned = heading + np.radians(cfg.max_turn_deg * (2 * turn - 1))
                heading = np.where(new, np.where(reverse, heading + math.pi, np.where(kind < cfg.stop_prob,
                                                                                      heading, turned)), heading)
                cmd = np.stack((speed * np.cos(heading), speed * np.sin(heading),
                                cfg.climb_max_mps * (2 * climb - 1)), -1)  # fmt: skip
                v_cmd = np.where(new[:, None], cmd, v_cmd)
        z = pos[:, k, 2]
        out = ((z < cfg.height_m[0]) & (v_cmd[:, 2] < 0)) | ((z > cfg.height_m[1]) & (v_cmd[:, 2] > 0))
        v_cmd = np.where(out[:, None], v_cmd * flip_z, v_cmd)  # turn back into the height band
        want = (v_cmd - vel[:, k]) / cfg.response_s
        want *= np.minimum(1.0, acc_max / np.maximum(np.linalg.norm(want, axis=-1, keepdims=True), 1e-12))
        step = want - acc[:, k]
        jerk = cfg.jerk_max_mps3 * dt
        step *= np.minimum(1.0, jerk / np.maximum(np.linalg.norm(step, axis=-1, keepdims=True), 1e-12))
        acc[:, k + 1] = acc[:, k] + step
        vel[:, k + 1] = vel[:, k] + acc[:, k + 1] * dt
        pos[:, k + 1] = pos[:, k] + vel[:, k + 1] * dt
    acc[:, -1] = 0.0
    vel[:, -1] = 0.0
    return pos, vel, acc


def _closed(pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, cfg: AgileConfig, name: str,
            dtype: torch.dtype) -> SampledTrajectory:  # fmt: skip
    """One forward half (n + 1, 3) closed by its retrace: forwards over samples 0..n, then
    backwards over n-1..1; sample 2n (the period) is sample 0."""
    back = slice(-2, 0, -1)
    pos_w = np.concatenate((pos, pos[back]))
    vel_w = np.concatenate((vel, -vel[back]))
    acc_w = np.concatenate((acc, acc[back]))
    curv = curvature_from_derivatives(vel_w, acc_w)
    return SampledTrajectory.from_arrays(pos_w, vel_w, acc_w, curv, dt_s=cfg.dt_s, periodic=True, name=name,
                                         dtype=dtype)  # fmt: skip


def agile_paths(seed: int, count: int, cfg: AgileConfig = AgileConfig(), prefix: str = AGILE_PREFIX,  # noqa: B008
                dtype: torch.dtype = torch.float32) -> SampledTrajectory:  # fmt: skip
    """``count`` closed drone-like paths (module docstring) named "<prefix>0", ...; the same for
    the same ``seed`` and ``count``."""
    pos, vel, acc = _half_paths(np.random.default_rng(seed), cfg, count)
    return SampledTrajectory.stack([_closed(pos[i], vel[i], acc[i], cfg, f"{prefix}{i}", dtype) for i in range(count)])


def random_agile_paths(
    num_scenes: int, generator: torch.Generator, cfg: AgileConfig = AgileConfig(),  # noqa: B008 (frozen)
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:  # fmt: skip
    """``num_scenes`` drone-like training paths, names "agile_train0", ...; deterministic given ``generator``."""
    seed = int(torch.randint(0, 2**62, (1,), generator=generator).item())
    return agile_paths(seed, num_scenes, cfg, "agile_train", dtype)


def heldout_agile_path(index: int, speed_max_mps: float, dtype: torch.dtype = torch.float32) -> SampledTrajectory:
    """Held-out path ``agile<index>`` with commanded speeds up to ``speed_max_mps``, from its own
    seed (never a training draw: those take 62-bit seeds from the run's generator)."""
    if index < 0:
        raise ConfigError(f"agile path index must be >= 0, got {index}")
    cfg = AgileConfig(speed_max_mps=max(speed_max_mps, AgileConfig.speed_min_mps))
    path = agile_paths(AGILE_SEED + index, 1, cfg, AGILE_PREFIX, dtype)
    return dataclasses.replace(path, names=(f"{AGILE_PREFIX}{index}",))
