"""Quaternion and rotation helpers, batched over leading dimensions.

Quaternions are (w, x, y, z), Hamilton convention, and ``q`` maps body vectors to world vectors:
``v_w = R(q) v_b``. All functions are pure, out-of-place and differentiable (no in-place writes),
so they can sit inside an autograd graph.
"""

from __future__ import annotations

import torch
from torch import Tensor

Parts = tuple[Tensor, ...]  # a vector or quaternion as its component tensors, e.g. (w, x, y, z)


def quat_mul_parts(q1: Parts, q2: Parts) -> Parts:
    """Hamilton product on components (w, x, y, z); each component any (broadcastable) shape.

    The component form is what the simulator step uses: torch.compile fuses it into one loop
    with no intermediate (N, 4) buffers. The tensor form below wraps it.
    """
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def quat_mul(q1: Tensor, q2: Tensor) -> Tensor:
    """Hamilton product ``q1 ⊗ q2``; (..., 4) x (..., 4) -> (..., 4)."""
    return torch.stack(quat_mul_parts(q1.unbind(-1), q2.unbind(-1)), dim=-1)


def cross_parts(a: Parts, b: Parts) -> Parts:
    """Cross product a x b on components."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def quat_conj(q: Tensor) -> Tensor:
    """Conjugate (inverse for unit quaternions); (..., 4)."""
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: Tensor) -> Tensor:
    """Unit quaternion; (..., 4)."""
    return q / q.norm(dim=-1, keepdim=True)


def rotmat_parts(q: Parts) -> tuple[Parts, Parts, Parts]:
    """Rows of the body->world rotation matrix of a unit quaternion, on components."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        (1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)),
        (2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)),
        (2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)),
    )


def rotate_parts(rows: tuple[Parts, Parts, Parts], v: Parts) -> Parts:
    """R v on components (rows of R)."""
    return tuple(r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in rows)


def rotate_inv_parts(rows: tuple[Parts, Parts, Parts], v: Parts) -> Parts:
    """R^T v on components (rows of R): world -> body when R is body -> world."""
    return tuple(rows[0][i] * v[0] + rows[1][i] * v[1] + rows[2][i] * v[2] for i in range(3))


def quat_to_rotmat(q: Tensor) -> Tensor:
    """Rotation matrix body->world of a unit quaternion; (..., 4) -> (..., 3, 3)."""
    rows = rotmat_parts(q.unbind(-1))
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def rotate(rotmat: Tensor, v: Tensor) -> Tensor:
    """``R v`` for (..., 3, 3) and (..., 3)."""
    return (rotmat * v.unsqueeze(-2)).sum(-1)


def rotate_inv(rotmat: Tensor, v: Tensor) -> Tensor:
    """``R^T v`` for (..., 3, 3) and (..., 3): world -> body when R is body -> world."""
    return (rotmat * v.unsqueeze(-1)).sum(-2)


def quat_from_axis_angle(axis: Tensor, angle_rad: Tensor) -> Tensor:
    """Unit quaternion rotating by ``angle_rad`` (...,) about unit ``axis`` (..., 3)."""
    half = 0.5 * angle_rad
    return torch.cat((torch.cos(half).unsqueeze(-1), axis * torch.sin(half).unsqueeze(-1)), dim=-1)


def quat_from_euler(roll_rad: Tensor, pitch_rad: Tensor, yaw_rad: Tensor) -> Tensor:
    """Z-Y-X (yaw, then pitch, then roll) Euler angles to a quaternion; (...,) each -> (..., 4)."""
    cr, sr = torch.cos(roll_rad / 2), torch.sin(roll_rad / 2)
    cp, sp = torch.cos(pitch_rad / 2), torch.sin(pitch_rad / 2)
    cy, sy = torch.cos(yaw_rad / 2), torch.sin(yaw_rad / 2)
    return torch.stack(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ),
        dim=-1,
    )


def quat_from_yaw(yaw_rad: Tensor) -> Tensor:
    """Pure yaw rotation about world z; (...,) -> (..., 4)."""
    zero = torch.zeros_like(yaw_rad)
    return quat_from_euler(zero, zero, yaw_rad)


def yaw_of(q: Tensor) -> Tensor:
    """Yaw angle (rad, about world z) of the body x axis; (..., 4) -> (...,)."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def heading_rotation(yaw_rad: Tensor) -> Tensor:
    """R_WH of the paper's Eq. 2: maps world vectors into the heading (yaw-only) frame; (...,) -> (..., 3, 3)."""
    c, s = torch.cos(yaw_rad), torch.sin(yaw_rad)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack(
        (
            torch.stack((c, s, zero), -1),
            torch.stack((-s, c, zero), -1),
            torch.stack((zero, zero, one), -1),
        ),
        dim=-2,
    )


def rotmat_to_quat(r: Tensor) -> Tensor:
    """Unit quaternion (w >= 0) of a rotation matrix; (..., 3, 3) -> (..., 4).

    Uses the max-trace branch selection (Shepperd) with masked selects, so it stays batched.
    Not used inside the differentiable step; for set-up and controllers.
    """
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    cand = torch.stack(
        (
            torch.stack(
                (
                    1 + tr,
                    r[..., 2, 1] - r[..., 1, 2],
                    r[..., 0, 2] - r[..., 2, 0],
                    r[..., 1, 0] - r[..., 0, 1],
                ),
                -1,
            ),
            torch.stack(
                (
                    r[..., 2, 1] - r[..., 1, 2],
                    1 + m00 - m11 - m22,
                    r[..., 0, 1] + r[..., 1, 0],
                    r[..., 0, 2] + r[..., 2, 0],
                ),
                -1,
            ),
            torch.stack(
                (
                    r[..., 0, 2] - r[..., 2, 0],
                    r[..., 0, 1] + r[..., 1, 0],
                    1 - m00 + m11 - m22,
                    r[..., 1, 2] + r[..., 2, 1],
                ),
                -1,
            ),
            torch.stack(
                (
                    r[..., 1, 0] - r[..., 0, 1],
                    r[..., 0, 2] + r[..., 2, 0],
                    r[..., 1, 2] + r[..., 2, 1],
                    1 - m00 - m11 + m22,
                ),
                -1,
            ),
        ),
        dim=-2,
    )  # (..., 4 candidates, 4): candidate k is 4 q_k * q
    diag = torch.stack((tr, m00, m11, m22), -1)
    idx = diag.argmax(-1, keepdim=True).unsqueeze(-1).expand(*diag.shape[:-1], 1, 4)
    q = torch.gather(cand, -2, idx).squeeze(-2)
    q = quat_normalize(q)
    return torch.where(q[..., :1] < 0, -q, q)


def skew(v: Tensor) -> Tensor:
    """Skew-symmetric matrix [v]_x with [v]_x u = v x u; (..., 3) -> (..., 3, 3)."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack(
        (torch.stack((zero, -z, y), -1), torch.stack((z, zero, -x), -1), torch.stack((-y, x, zero), -1)),
        dim=-2,
    )


def vee(m: Tensor) -> Tensor:
    """Inverse of :func:`skew` for a skew-symmetric matrix; (..., 3, 3) -> (..., 3)."""
    return torch.stack((m[..., 2, 1], m[..., 0, 2], m[..., 1, 0]), dim=-1)
