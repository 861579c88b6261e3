"""Actuation: what a CTBR action means, in one place for the simulator (dynamics/quadrotor.py) and
the flight bridge (deploy/thrust.py), and the X-layout map from rotor thrusts to the body wrench.

The action is four numbers in [-1, 1]: u0 the collective thrust, ``(u0 + 1) / 2 * m * a_max`` N
with ``a_max = ctbr_max_acc_g * g`` the airframe's collective acceleration at full command, and
u1..3 the body rates (FLU) ``u * ctbr_max_rate_radps`` per axis. Each function works on Python
floats, numpy arrays and torch tensors alike.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, TypeVar

import torch
from torch import Tensor

if TYPE_CHECKING:
    from stabletracker.dynamics.params import Airframe

T = TypeVar("T")


def collective_thrust_n(u0: T, mass_kg: float, max_acc_mps2: float) -> T:
    """Collective thrust (N) of the command ``u0`` in [-1, 1]."""
    return (u0 + 1.0) * (0.5 * mass_kg * max_acc_mps2)  # type: ignore[operator]


def collective_command(thrust_n: T, mass_kg: float, max_acc_mps2: float) -> T:
    """The command u0 of a collective thrust (N): the inverse of :func:`collective_thrust_n`."""
    return 2.0 * thrust_n / (mass_kg * max_acc_mps2) - 1.0  # type: ignore[operator]


def hover_command(gravity_mps2: float, max_acc_mps2: float) -> float:
    """The u0 that holds the airframe's own weight: m g = (u0 + 1) / 2 m a_max (the mass cancels)."""
    return 2.0 * gravity_mps2 / max_acc_mps2 - 1.0


def allocation_matrix(airframe: Airframe) -> Tensor:
    """(4, 4) float64 map from rotor thrusts (N) to [collective thrust N, tau_x, tau_y, tau_z N m].

    Rotor i at body (x_i, y_i, 0) pushing +z gives torque r x F = (y_i T_i, -x_i T_i, 0), plus the
    reaction torque s_i k T_i about z with spin signs s = (+1, -1, +1, -1).
    """
    a = airframe.arm_length_m / math.sqrt(2.0)
    x = torch.tensor([a, -a, -a, a], dtype=torch.float64)
    y = torch.tensor([a, a, -a, -a], dtype=torch.float64)
    s = torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=torch.float64)
    return torch.stack((torch.ones(4, dtype=torch.float64), y, -x, s * airframe.yaw_torque_coeff_m))
