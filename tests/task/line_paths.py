"""Shared test helper (not a test file): straight-line target paths, known in closed form."""

from __future__ import annotations

import numpy as np

from stabletracker.targets import SampledTrajectory

HEIGHT_M = 1.5  # the line's height


def line_target(n_scenes: int, vel=(1.0, 0.0, 0.0), duration_s: float = 40.0) -> SampledTrajectory:
    """``n_scenes`` copies of p(t) = (0, 0, HEIGHT_M) + v t, tabulated at 10 ms (float32)."""
    dt = 0.01
    t = np.arange(round(duration_s / dt) + 1)[:, None] * dt
    v = np.asarray(vel, float)
    pos = np.array([0.0, 0.0, HEIGHT_M]) + v * t
    one = SampledTrajectory.from_arrays(pos, np.tile(v, (len(t), 1)), np.zeros_like(pos), np.zeros(len(t)),
                                        dt_s=dt, periodic=False, name="line")  # fmt: skip
    return SampledTrajectory.stack([one] * n_scenes)
