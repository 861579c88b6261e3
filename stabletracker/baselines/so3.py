"""Geometric SO(3) position controller with a CTBR output (shared by the follower and planner).

Desired acceleration a = Kp e_p + Kv e_v + a_ff + g e3 (world), collective thrust
f = m a . z_B, desired attitude R_d from z_d = a/|a| and the desired yaw, attitude error
e_R = vee(R_d^T R - R^T R_d)/2 (Lee et al. 2010), and a body-rate command w = -K_R e_R + w_ff.
The last step (attitude error -> body-rate setpoint) is what lets an attitude controller drive
the CTBR interface of the learned policies; it is our addition to the classical design.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from stabletracker.dynamics import Quadrotor, QuadState
from stabletracker.dynamics.rotations import quat_to_rotmat, vee


@dataclass(frozen=True)
class SO3Gains:
    kp_per_s2: tuple[float, float, float] = (4.0, 4.0, 6.0)  # position gain, (m/s^2)/m
    kv_per_s: tuple[float, float, float] = (3.0, 3.0, 4.0)  # velocity gain, (m/s^2)/(m/s)
    k_att_per_s: tuple[float, float, float] = (8.0, 8.0, 4.0)  # attitude error -> body rate
    max_tilt_deg: float = 60.0  # the desired acceleration is limited to this tilt


def desired_rotation(acc_w: Tensor, yaw_rad: Tensor) -> Tensor:
    """R_d (N, 3, 3) with body z along ``acc_w`` (N, 3) and body x toward ``yaw_rad`` (N,)."""
    z_b = acc_w / acc_w.norm(dim=-1, keepdim=True)
    x_c = torch.stack((torch.cos(yaw_rad), torch.sin(yaw_rad), torch.zeros_like(yaw_rad)), -1)
    y_b = torch.linalg.cross(z_b, x_c, dim=-1)
    y_b = y_b / y_b.norm(dim=-1, keepdim=True)
    x_b = torch.linalg.cross(y_b, z_b, dim=-1)
    return torch.stack((x_b, y_b, z_b), dim=-1)


def so3_ctbr(
    quad: Quadrotor,
    state: QuadState,
    pos_des_w: Tensor,
    vel_des_w: Tensor,
    acc_ff_w: Tensor,
    yaw_des_rad: Tensor,
    gains: SO3Gains,
    yaw_rate_ff_radps: Tensor | None = None,
) -> Tensor:
    """CTBR action (N, 4) in [-1, 1] tracking the reference (all (N, 3) world, yaw (N,))."""
    g = quad.sim.gravity_mps2
    t = dict(dtype=state.pos_w.dtype, device=state.pos_w.device)
    acc = (
        torch.tensor(gains.kp_per_s2, **t) * (pos_des_w - state.pos_w)
        + torch.tensor(gains.kv_per_s, **t) * (vel_des_w - state.vel_w)
        + acc_ff_w
    )
    acc = acc + torch.tensor([0.0, 0.0, g], **t)
    # Keep some upward acceleration and limit the tilt, so the attitude stays well defined.
    az = acc[:, 2].clamp(min=0.2 * g)
    horiz = acc[:, :2]
    max_h = az * torch.tan(torch.deg2rad(torch.tensor(gains.max_tilt_deg, **t)))
    scale = (max_h / horiz.norm(dim=-1).clamp(min=1e-9)).clamp(max=1.0)
    acc = torch.cat((horiz * scale.unsqueeze(-1), az.unsqueeze(-1)), dim=-1)
    rot = quat_to_rotmat(state.quat_wxyz)
    thrust_n = quad.mass_kg * (acc * rot[:, :, 2]).sum(-1)
    rot_d = desired_rotation(acc, yaw_des_rad)
    e_rot = 0.5 * vee(rot_d.transpose(-1, -2) @ rot - rot.transpose(-1, -2) @ rot_d)
    omega_cmd = -torch.tensor(gains.k_att_per_s, **t) * e_rot
    if yaw_rate_ff_radps is not None:
        omega_cmd = omega_cmd + torch.stack(
            (torch.zeros_like(yaw_rate_ff_radps), torch.zeros_like(yaw_rate_ff_radps), yaw_rate_ff_radps), -1
        )
    u0 = 2.0 * thrust_n / (quad.mass_kg * quad.max_acc_mps2) - 1.0
    rates = omega_cmd / torch.tensor(quad.max_rate_radps, **t)
    return torch.cat((u0.unsqueeze(-1), rates), dim=-1).clamp(-1.0, 1.0)
