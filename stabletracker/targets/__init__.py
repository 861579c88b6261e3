"""Target motion: the Target protocol, tabulated trajectories and their builders.

* :mod:`base` - ``TargetState`` and the ``Target`` protocol (state at time t, per scene).
* :mod:`sampled` - ``SampledTrajectory``, the one concrete Target (tabulated, torch lookups).
* :mod:`shapes` - the evaluation loops "8", "B", "D" and a circle.
* :mod:`random_paths` - random closed training loops and held-out validation loops.
* :mod:`scenarios` - sudden acceleration/deceleration and the maneuver sequence.
* :mod:`csv_path` - recorded paths from CSV files.
* :mod:`plot` - the top-view figure of the evaluation shapes.
"""

from stabletracker.targets.base import Target, TargetState
from stabletracker.targets.csv_path import load_csv_path
from stabletracker.targets.random_paths import (
    TIGHT_PREFIX,
    VALIDATION_PREFIX,
    RandomPathConfig,
    random_closed_splines,
    validation_loop,
)
from stabletracker.targets.sampled import SampledTrajectory
from stabletracker.targets.scenarios import (
    accel_decel,
    accel_decel_phases,
    maneuver_phases,
    maneuver_sequence,
)
from stabletracker.targets.shapes import SHAPE_NAMES, builtin_shape, circle, shape_geometry

__all__ = [
    "SHAPE_NAMES",
    "TIGHT_PREFIX",
    "VALIDATION_PREFIX",
    "RandomPathConfig",
    "SampledTrajectory",
    "Target",
    "TargetState",
    "accel_decel",
    "accel_decel_phases",
    "builtin_shape",
    "circle",
    "load_csv_path",
    "maneuver_phases",
    "maneuver_sequence",
    "random_closed_splines",
    "shape_geometry",
    "validation_loop",
]
