"""Scripted, non-periodic target motions: the sudden acceleration test and a maneuver sequence.

Both are chains of segments. Within a segment of duration T (local time tau in [0, T]):

* speed goes from the previous segment's end speed v0 to ``speed_end_mps`` v1 along a raised
  cosine, v = v0 + (v1 - v0) (1 - cos(pi tau / T)) / 2, so the acceleration is finite, zero at
  both ends and peaks at (v1 - v0) pi / (2 T) in the middle; the distance travelled is exactly
  (v0 + v1) T / 2;
* the heading turns by ``turn_rad`` and the height changes by ``climb_m`` with rates shaped as
  (1 - cos(2 pi tau / T)) / T, which start and end at zero, so acceleration stays continuous.

Velocity and acceleration are analytic at the grid samples; position is their integral (fourth
order corrected trapezoid). Both scenarios start at the origin heading +x (east).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from stabletracker.errors import ConfigError
from stabletracker.targets.sampled import SampledTrajectory, curvature_from_derivatives

Phases = list[tuple[str, float, float]]  # (name, start s, end s)


@dataclasses.dataclass(frozen=True)
class Segment:
    """One scripted piece of motion (see the module docstring for the profiles)."""

    name: str
    duration_s: float
    speed_end_mps: float
    turn_rad: float = 0.0
    climb_m: float = 0.0


def segment_phases(segments: list[Segment]) -> Phases:
    """(name, start s, end s) of each segment."""
    ends = np.cumsum([seg.duration_s for seg in segments])
    return [(seg.name, float(e - seg.duration_s), float(e)) for seg, e in zip(segments, ends, strict=True)]


def integrate_segments(
    segments: list[Segment],
    *,
    v_start_mps: float,
    dt_s: float,
    height_m: float,
    name: str,
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:
    """Tabulate a segment chain on the grid t = k dt_s, k = 0 .. floor(total / dt_s)."""
    if any(seg.duration_s <= 0.0 for seg in segments):
        raise ConfigError("every scenario segment needs duration_s > 0")
    dur = np.array([seg.duration_s for seg in segments])
    start = np.concatenate([[0.0], np.cumsum(dur)[:-1]])
    v1 = np.array([seg.speed_end_mps for seg in segments])
    v0 = np.concatenate([[v_start_mps], v1[:-1]])
    turn = np.array([seg.turn_rad for seg in segments])
    climb = np.array([seg.climb_m for seg in segments])
    heading0 = np.concatenate([[0.0], np.cumsum(turn)[:-1]])

    total_s = float(dur.sum())
    t_s = np.arange(int(np.floor(total_s / dt_s + 1e-9)) + 1) * dt_s
    k = np.clip(np.searchsorted(start, t_s, side="right") - 1, 0, len(segments) - 1)
    T, tau = dur[k], np.minimum(t_s - start[k], dur[k])
    half, full = np.pi * tau / T, 2.0 * np.pi * tau / T
    speed = v0[k] + (v1[k] - v0[k]) * 0.5 * (1.0 - np.cos(half))
    dspeed = (v1[k] - v0[k]) * np.pi / (2.0 * T) * np.sin(half)
    heading = heading0[k] + turn[k] / T * (tau - np.sin(full) * T / (2.0 * np.pi))
    rate = turn[k] / T * (1.0 - np.cos(full))
    vz = climb[k] / T * (1.0 - np.cos(full))
    dvz = climb[k] / T * (2.0 * np.pi / T) * np.sin(full)

    c, s = np.cos(heading), np.sin(heading)
    vel = np.column_stack([speed * c, speed * s, vz])
    acc = np.column_stack([dspeed * c - speed * rate * s, dspeed * s + speed * rate * c, dvz])
    # Corrected trapezoid: x_{k+1} = x_k + dt (v_k + v_{k+1}) / 2 + dt^2 (a_k - a_{k+1}) / 12.
    step = 0.5 * dt_s * (vel[1:] + vel[:-1]) + dt_s**2 / 12.0 * (acc[:-1] - acc[1:])
    pos = np.vstack([np.zeros((1, 3)), np.cumsum(step, axis=0)]) + np.array([0.0, 0.0, height_m])
    curvature = curvature_from_derivatives(vel, acc)
    return SampledTrajectory.from_arrays(
        pos, vel, acc, curvature, dt_s=dt_s, periodic=False, name=name, dtype=dtype
    )


def _accel_segments(
    v_low_mps: float, v_high_mps: float, ramp_m: float, hold_s: float, dt_s: float
) -> list[Segment]:
    if not 0.0 <= v_low_mps < v_high_mps:
        raise ConfigError(f"need 0 <= v_low_mps < v_high_mps, got {v_low_mps}, {v_high_mps}")
    if not ramp_m > 0.0 or not hold_s > 0.0:
        raise ConfigError(f"ramp_m and hold_s must be > 0, got {ramp_m}, {hold_s}")
    ramp_s = 2.0 * ramp_m / (v_low_mps + v_high_mps)  # raised cosine covers (v0 + v1) T / 2

    def hold_until_centred(t_now: float) -> float:
        # Stretch the hold by < dt/2 so the next ramp's mid-point (peak |acc|) is a grid sample.
        centre = np.round((t_now + hold_s + 0.5 * ramp_s) / dt_s) * dt_s
        return float(centre - 0.5 * ramp_s - t_now)

    hold1 = hold_until_centred(0.0)
    hold2 = hold_until_centred(hold1 + ramp_s)
    return [
        Segment("hold_low", hold1, v_low_mps),
        Segment("accelerate", ramp_s, v_high_mps),
        Segment("hold_high", hold2, v_high_mps),
        Segment("decelerate", ramp_s, v_low_mps),
        Segment("hold_low_end", hold_s, v_low_mps),
    ]


def accel_decel(
    v_low_mps: float = 0.5,
    v_high_mps: float = 4.0,
    ramp_m: float = 0.2,
    hold_s: float = 6.0,
    *,
    dt_s: float = 0.01,
    height_m: float = 1.5,
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:
    """Straight line along +x: hold v_low, speed up to v_high within ``ramp_m`` of travel, hold,
    slow down to v_low within ``ramp_m``, hold. Scene name "accel".

    Ramp duration T = 2 ramp_m / (v_low + v_high) and peak |acc| = (v_high - v_low) pi / (2 T)
    (defaults: T = 0.0889 s, 61.9 m/s^2, as the paper's "within 0.2 m" implies). The first two
    holds are stretched by less than dt/2 so that each ramp's peak lies on a grid sample.
    """
    segments = _accel_segments(v_low_mps, v_high_mps, ramp_m, hold_s, dt_s)
    return integrate_segments(
        segments, v_start_mps=v_low_mps, dt_s=dt_s, height_m=height_m, name="accel", dtype=dtype
    )


def accel_decel_phases(
    v_low_mps: float = 0.5,
    v_high_mps: float = 4.0,
    ramp_m: float = 0.2,
    hold_s: float = 6.0,
    *,
    dt_s: float = 0.01,
) -> Phases:
    """Segment boundaries of :func:`accel_decel` with the same arguments."""
    return segment_phases(_accel_segments(v_low_mps, v_high_mps, ramp_m, hold_s, dt_s))


# The paper's real-world run: hover, accelerate to 5 m/s, brake to 1.5 m/s, ascend, turn around,
# descend, S-shape, stop. Durations are ours (the paper gives none).
MANEUVER_SEGMENTS: tuple[Segment, ...] = (
    Segment("hover", 3.0, 0.0),
    Segment("accelerate", 3.0, 5.0),
    Segment("hold_fast", 3.0, 5.0),
    Segment("decelerate", 2.0, 1.5),
    Segment("ascend", 3.0, 1.5, climb_m=2.0),
    Segment("turn_around", 3.0, 1.5, turn_rad=np.pi),
    Segment("descend", 3.0, 1.5, climb_m=-2.0),
    Segment("s_shape_left", 4.0, 1.5, turn_rad=np.pi),
    Segment("s_shape_right", 4.0, 1.5, turn_rad=-np.pi),
    Segment("stop", 2.0, 0.0),
    Segment("hover_end", 3.0, 0.0),
)


def maneuver_sequence(
    *, dt_s: float = 0.01, height_m: float = 1.5, dtype: torch.dtype = torch.float32
) -> SampledTrajectory:
    """The real-world style maneuver run (:data:`MANEUVER_SEGMENTS`), 33 s, scene "maneuver".

    Turns have radius v T / turn: 1.43 m for the 180 deg turn-around (3 s at 1.5 m/s) and
    1.91 m for each half of the S. It starts and ends hovering at ``height_m``.
    """
    return integrate_segments(
        list(MANEUVER_SEGMENTS), v_start_mps=0.0, dt_s=dt_s, height_m=height_m,
        name="maneuver", dtype=dtype,
    )  # fmt: skip


def maneuver_phases() -> Phases:
    """Segment boundaries (name, start s, end s) of :func:`maneuver_sequence`."""
    return segment_phases(list(MANEUVER_SEGMENTS))
