"""A run of an evaluation: what is flown (trajectory, speed, distance, start, duration), checked
at the door, and its one-scene target."""

from __future__ import annotations

import math
from dataclasses import dataclass

from stabletracker.errors import ConfigError
from stabletracker.targets import SampledTrajectory
from stabletracker.targets.names import trajectory_by_name


@dataclass(frozen=True)
class RunSpec:
    trajectory: str  # "8", "B", "D", "circle", "accel", "maneuver", "valK" or a CSV path
    speed_mps: float
    distance_m: float = 3.0
    perspective_deg: float = 0.0
    duration_s: float = 30.0
    start_tilt_deg: float = 0.0  # start banked by this about the drone's forward axis (recovery)
    # Changes of the desired distance during the run: ((t_s, d_m), ...), t increasing; d is
    # distance_m (the start distance) before the first.
    distance_schedule: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        # Finite as well as positive: inf/nan would give NaN metrics (invalid JSON) or a crash.
        if not 0 < self.speed_mps < math.inf:
            raise ConfigError(f"speed must be > 0 m/s and finite, got {self.speed_mps}")
        if not 0 < self.distance_m < math.inf:
            raise ConfigError(f"distance must be > 0 m and finite, got {self.distance_m}")
        if not 0 < self.duration_s < math.inf:
            raise ConfigError(f"duration must be > 0 s and finite, got {self.duration_s}")
        if not math.isfinite(self.perspective_deg):
            raise ConfigError(f"perspective must be a finite angle in deg, got {self.perspective_deg}")
        if not 0 <= self.start_tilt_deg <= 180:
            raise ConfigError(f"start tilt must lie in [0, 180] deg, got {self.start_tilt_deg}")
        times = [t for t, _ in self.distance_schedule]
        if any(not (0 <= t < self.duration_s) for t in times) or times != sorted(set(times)):
            raise ConfigError(
                f"distance schedule times must increase and lie in [0, {self.duration_s:g}) s, got {times}"
            )
        if any(not 0 < d < math.inf for _, d in self.distance_schedule):
            raise ConfigError("distance schedule distances must be > 0 m and finite")


def build_target(spec: RunSpec) -> SampledTrajectory:
    """One-scene target of a run: the trajectory its name resolves to (targets/names.py) at the
    run's speed."""
    return trajectory_by_name(spec.trajectory, spec.speed_mps)
