"""Bottom layer: airframe parameters, state record, rotations and the batched differentiable step."""

from stabletracker.dynamics.actuation import allocation_matrix
from stabletracker.dynamics.columns import clamp_straight_through
from stabletracker.dynamics.params import Airframe, Plant, SimConfig, builtin_airframes
from stabletracker.dynamics.quadrotor import Quadrotor
from stabletracker.dynamics.state import AgentPlant, QuadState

__all__ = [
    "AgentPlant",
    "Airframe",
    "Plant",
    "QuadState",
    "Quadrotor",
    "SimConfig",
    "allocation_matrix",
    "builtin_airframes",
    "clamp_straight_through",
]
