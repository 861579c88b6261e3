"""The quadrotor state record: a NamedTuple of batched tensors (leading dim N agents)."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker import records


class QuadState(NamedTuple):
    """State of N quadrotors. Functions return new records; nothing mutates one in place.

    Quaternions are (w, x, y, z) and rotate body vectors into the world frame (ENU, z up).
    The drag coefficients are per-agent constants carried here so that domain randomisation
    and resets are plain masked selects over one record.
    """

    pos_w: Tensor  # (N, 3) m, world
    quat_wxyz: Tensor  # (N, 4) body -> world
    vel_w: Tensor  # (N, 3) m/s, world
    omega_b: Tensor  # (N, 3) rad/s, body
    motor_thrust_n: Tensor  # (N, 4) actual rotor thrusts (the motor-lag state)
    cmd_queue: Tensor  # (N, D, 4) commands waiting out the delay, oldest first; D = delay steps
    drag_lin_nspm: Tensor  # (N, 3) linear drag coefficients, body axes
    drag_quad_ns2pm2: Tensor  # (N, 3) quadratic drag coefficients, body axes

    @property
    def num_agents(self) -> int:
        return self.pos_w.shape[0]

    def detach(self) -> QuadState:
        """Cut the autograd graph (between BPTT windows); values are unchanged."""
        return records.detach(self)

    def where(self, mask: Tensor, other: QuadState) -> QuadState:
        """Per agent: ``other`` where ``mask`` (N,) is true, else self. Differentiable, no in-place."""
        return records.select_rows(mask, other, self)

    def index(self, idx: Tensor | slice) -> QuadState:
        return QuadState(*(t[idx] for t in self))

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> QuadState:
        return records.to(self, device, dtype)

    def is_finite(self) -> Tensor:
        """(N,) bool: every entry of the agent's state is finite."""
        flat = torch.cat([t.reshape(t.shape[0], -1) for t in self], dim=1)
        return torch.isfinite(flat).all(dim=1)


class AgentPlant(NamedTuple):
    """How each agent's true vehicle differs from the airframe its flight controller is set up for:
    :class:`~stabletracker.dynamics.params.Plant`'s keys as (N,) tensors, one vehicle per agent
    (domain randomisation in training). Factors apply on top of the Quadrotor's own plant.
    """

    mass_scale: Tensor  # (N,) true mass / airframe mass
    inertia_scale: Tensor  # (N,) true inertia / airframe inertia, every axis
    thrust_scale: Tensor  # (N,) rotor thrust per unit commanded
    motor_time_constant_s: Tensor  # (N,) s, the rotors' true first-order lag (0: instant)
    delay_steps: Tensor  # (N,) int64 control steps of command delay, 0 .. the simulator's queue length

    @staticmethod
    def nominal(n: int, motor_time_constant_s: float, delay_steps: int, like: Tensor) -> AgentPlant:
        """N agents flying the nominal vehicle (scales 1) with the given lag and delay."""
        ones = torch.ones(n, dtype=like.dtype, device=like.device)
        return AgentPlant(
            ones, ones.clone(), ones.clone(), torch.full_like(ones, motor_time_constant_s),
            torch.full((n,), delay_steps, dtype=torch.long, device=like.device),
        )  # fmt: skip

    def where(self, mask: Tensor, other: AgentPlant) -> AgentPlant:
        """Per agent: ``other`` where ``mask`` (N,) is true, else self."""
        return records.select_rows(mask, other, self)

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> AgentPlant:
        return records.to(self, device, dtype)
