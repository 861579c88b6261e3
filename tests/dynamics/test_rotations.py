"""Quaternion / rotation helpers against hand-computed products and closed-form matrices.

Conventions under test: quaternions (w, x, y, z), Hamilton product, q maps body -> world
(v_w = R(q) v_b); world ENU, body FLU. All checks in float64.
"""

import math

import pytest
import torch

from stabletracker.dynamics import rotations as R
from stabletracker.dynamics.rotations import (
    cross_parts,
    heading_rotation,
    quat_conj,
    quat_from_axis_angle,
    quat_from_euler,
    quat_from_yaw,
    quat_mul,
    quat_mul_parts,
    quat_normalize,
    quat_to_rotmat,
    rotate,
    rotate_inv,
    rotate_inv_parts,
    rotate_parts,
    rotmat_parts,
    rotmat_to_quat,
    skew,
    vee,
    yaw_of,
)

F64 = torch.float64
S2 = math.sqrt(0.5)


def _t(*v: float) -> torch.Tensor:
    return torch.tensor(v, dtype=F64)


def _random_quats(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return quat_normalize(torch.randn(n, 4, generator=g, dtype=F64))


def _axis_angle_matrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues: R = I + sin(a) K + (1 - cos(a)) K^2 with K = [axis]_x (independent formula)."""
    k = skew(axis)
    eye = torch.eye(3, dtype=F64).expand_as(k)
    s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
    return eye + s * k + (1 - c) * (k @ k)


def test_quat_mul_known_products() -> None:
    qz90 = _t(S2, 0, 0, S2)  # 90 deg about z: (cos 45, 0, 0, sin 45)
    # 90 + 90 = 180 deg about z: (cos 90, 0, 0, sin 90) = (0, 0, 0, 1)
    assert torch.allclose(quat_mul(qz90, qz90), _t(0, 0, 0, 1), atol=1e-15)
    # Basis units: i j = k, j i = -k, i i = -1 (Hamilton)
    i, j, k = _t(0, 1, 0, 0), _t(0, 0, 1, 0), _t(0, 0, 0, 1)
    assert torch.equal(quat_mul(i, j), k)
    assert torch.equal(quat_mul(j, i), -k)
    assert torch.equal(quat_mul(i, i), _t(-1, 0, 0, 0))
    # Identity on either side, and q q* = 1 for a unit quaternion
    q = _random_quats(5)
    one = _t(1, 0, 0, 0).expand(5, 4)
    assert torch.allclose(quat_mul(one, q), q, atol=0)
    assert torch.allclose(quat_mul(q, one), q, atol=0)
    assert torch.allclose(quat_mul(q, quat_conj(q)), one, atol=1e-15)
    # Composition order: R(q1 q2) = R(q1) R(q2) (apply q2 first, in the body frame of q1)
    q1, q2 = _random_quats(7, 1), _random_quats(7, 2)
    lhs = quat_to_rotmat(quat_mul(q1, q2))
    assert torch.allclose(lhs, quat_to_rotmat(q1) @ quat_to_rotmat(q2), atol=1e-14)


def test_rotmat_orthonormal_and_matches_axis_angle() -> None:
    q = _random_quats(64)
    r = quat_to_rotmat(q)
    eye = torch.eye(3, dtype=F64)
    assert torch.allclose(r @ r.transpose(-1, -2), eye.expand(64, 3, 3), atol=1e-14)
    assert torch.allclose(torch.linalg.det(r), torch.ones(64, dtype=F64), atol=1e-14)

    g = torch.Generator().manual_seed(3)
    axis = torch.nn.functional.normalize(torch.randn(32, 3, generator=g, dtype=F64), dim=-1)
    angle = torch.rand(32, generator=g, dtype=F64) * 2 * math.pi - math.pi
    r_q = quat_to_rotmat(quat_from_axis_angle(axis, angle))
    assert torch.allclose(r_q, _axis_angle_matrix(axis, angle), atol=1e-14)

    # Hand case: +90 deg about z maps body x (forward) to world y (north), body y to world -x.
    rz = quat_to_rotmat(quat_from_axis_angle(_t(0, 0, 1), _t(math.pi / 2)))
    assert torch.allclose(rz, _t(0, -1, 0, 1, 0, 0, 0, 0, 1).reshape(3, 3), atol=1e-15)
    # +90 deg about x (roll right-wing-down in FLU): body y (left) goes to world z (up).
    rx = quat_to_rotmat(quat_from_axis_angle(_t(1, 0, 0), _t(math.pi / 2)))
    assert torch.allclose(rotate(rx, _t(0, 1, 0)), _t(0, 0, 1), atol=1e-15)


def test_rotate_and_rotate_inv_are_inverse() -> None:
    r = quat_to_rotmat(_random_quats(16))
    g = torch.Generator().manual_seed(4)
    v = torch.randn(16, 3, generator=g, dtype=F64)
    assert torch.allclose(rotate(r, v), (r @ v[..., None])[..., 0], atol=1e-15)
    assert torch.allclose(rotate_inv(r, v), (r.transpose(-1, -2) @ v[..., None])[..., 0], atol=1e-15)
    assert torch.allclose(rotate_inv(r, rotate(r, v)), v, atol=1e-14)
    assert torch.allclose(rotate(r, rotate_inv(r, v)), v, atol=1e-14)


def test_euler_and_yaw_round_trip() -> None:
    g = torch.Generator().manual_seed(5)
    roll = (torch.rand(50, generator=g, dtype=F64) - 0.5) * 2.0  # |roll| < 1 rad
    pitch = (torch.rand(50, generator=g, dtype=F64) - 0.5) * 2.0  # |pitch| < pi/2 avoids gimbal lock
    yaw = (torch.rand(50, generator=g, dtype=F64) - 0.5) * 2 * math.pi * 0.999
    q = quat_from_euler(roll, pitch, yaw)
    assert torch.allclose(q.norm(dim=-1), torch.ones(50, dtype=F64), atol=1e-15)
    assert torch.allclose(yaw_of(q), yaw, atol=1e-13)
    # Z-Y-X: R = Rz(yaw) Ry(pitch) Rx(roll)
    rz = _axis_angle_matrix(_t(0, 0, 1).expand(50, 3), yaw)
    ry = _axis_angle_matrix(_t(0, 1, 0).expand(50, 3), pitch)
    rx = _axis_angle_matrix(_t(1, 0, 0).expand(50, 3), roll)
    assert torch.allclose(quat_to_rotmat(q), rz @ ry @ rx, atol=1e-14)
    # Pure yaw: quat_from_yaw(psi) = (cos psi/2, 0, 0, sin psi/2)
    qy = quat_from_yaw(_t(0.7))
    assert torch.allclose(qy, _t(math.cos(0.35), 0, 0, math.sin(0.35)), atol=1e-15)
    assert yaw_of(qy).item() == pytest.approx(0.7, abs=1e-15)


def test_heading_rotation_is_paper_eq2() -> None:
    psi = _t(0.3, -2.0, math.pi / 2)
    r_wh = heading_rotation(psi)
    c, s = torch.cos(psi), torch.sin(psi)
    # Eq. 2: [[cos, sin, 0], [-sin, cos, 0], [0, 0, 1]]
    assert torch.equal(r_wh[:, 0, 0], c) and torch.equal(r_wh[:, 0, 1], s)
    assert torch.equal(r_wh[:, 1, 0], -s) and torch.equal(r_wh[:, 1, 1], c)
    assert torch.equal(r_wh[:, 2], _t(0, 0, 1).expand(3, 3))
    assert torch.equal(r_wh[:, :2, 2], torch.zeros(3, 2, dtype=F64))
    # A world vector along the drone's heading (its body x, from a yawed quaternion) maps to +x.
    q = quat_from_yaw(psi)
    x_b_world = quat_to_rotmat(q)[..., :, 0]
    assert torch.allclose(rotate(r_wh, x_b_world), _t(1, 0, 0).expand(3, 3), atol=1e-15)
    # For psi = 90 deg: north (world +y) is ahead (+x_H), east (world +x) is to the right (-y_H).
    assert torch.allclose(rotate(r_wh[2], _t(0, 1, 0)), _t(1, 0, 0), atol=1e-15)
    assert torch.allclose(rotate(r_wh[2], _t(1, 0, 0)), _t(0, -1, 0), atol=1e-15)
    # R_WH is the transpose of the yaw-only body->world matrix.
    assert torch.allclose(r_wh, quat_to_rotmat(q).transpose(-1, -2), atol=1e-15)


def test_rotmat_to_quat_round_trip() -> None:
    q = _random_quats(200, seed=6)
    q = torch.where(q[:, :1] < 0, -q, q)  # the function returns the w >= 0 representative
    back = rotmat_to_quat(quat_to_rotmat(q))
    assert torch.allclose(back, q, atol=1e-13)
    # Each Shepperd branch: identity (trace), 180 deg about x, y, z (one diagonal entry largest).
    for expected in (_t(1, 0, 0, 0), _t(0, 1, 0, 0), _t(0, 0, 1, 0), _t(0, 0, 0, 1)):
        got = rotmat_to_quat(quat_to_rotmat(expected))
        # q and -q are the same rotation; for w = 0 compare up to sign.
        assert torch.allclose(got, expected, atol=1e-15) or torch.allclose(got, -expected, atol=1e-15)
    # Sign fix: -q gives the same matrix and the same (w >= 0) answer.
    assert torch.allclose(rotmat_to_quat(quat_to_rotmat(-q)), q, atol=1e-13)
    assert (back[:, 0] >= 0).all()


def test_skew_and_vee() -> None:
    g = torch.Generator().manual_seed(7)
    a, b = torch.randn(2, 10, 3, generator=g, dtype=F64)
    k = skew(a)
    assert torch.allclose(k, -k.transpose(-1, -2), atol=0)
    assert torch.allclose((k @ b[..., None])[..., 0], torch.linalg.cross(a, b), atol=1e-15)
    assert torch.equal(vee(k), a)
    # [x]_x y = z for the basis vectors
    assert torch.equal((skew(_t(1, 0, 0)) @ _t(0, 1, 0)), _t(0, 0, 1))


def test_parts_forms_equal_tensor_forms() -> None:
    q1, q2 = _random_quats(9, 8), _random_quats(9, 9)
    g = torch.Generator().manual_seed(10)
    a, v = torch.randn(2, 9, 3, generator=g, dtype=F64)
    mul = torch.stack(quat_mul_parts(q1.unbind(-1), q2.unbind(-1)), -1)
    assert torch.equal(mul, quat_mul(q1, q2))
    rows = rotmat_parts(q1.unbind(-1))
    r = quat_to_rotmat(q1)
    assert torch.equal(torch.stack([torch.stack(row, -1) for row in rows], -2), r)
    assert torch.allclose(torch.stack(rotate_parts(rows, v.unbind(-1)), -1), rotate(r, v), atol=1e-15)
    assert torch.allclose(torch.stack(rotate_inv_parts(rows, v.unbind(-1)), -1), rotate_inv(r, v), atol=1e-15)
    cross = torch.stack(cross_parts(a.unbind(-1), v.unbind(-1)), -1)
    assert torch.allclose(cross, torch.linalg.cross(a, v), atol=1e-15)


def test_every_rotation_helper_takes_any_leading_shape() -> None:
    """The helpers are documented for (..., k) inputs: on a (2, 3, ...) batch each must equal
    the flat (6, ...) result reshaped (an axis of -1 taken as 1 only agrees for 2-D input)."""
    g = torch.Generator().manual_seed(3)
    axis = torch.nn.functional.normalize(torch.randn(2, 3, 3, generator=g, dtype=torch.float64), dim=-1)
    angle = torch.rand(2, 3, generator=g, dtype=torch.float64) * 3.0
    q = R.quat_from_axis_angle(axis, angle)
    assert torch.equal(q.reshape(6, 4), R.quat_from_axis_angle(axis.reshape(6, 3), angle.reshape(6)))
    euler = [torch.rand(2, 3, generator=g, dtype=torch.float64) for _ in range(3)]
    flat = R.quat_from_euler(*(e.reshape(6) for e in euler))
    assert torch.equal(R.quat_from_euler(*euler).reshape(6, 4), flat)
    assert torch.equal(R.yaw_of(q).reshape(6), R.yaw_of(q.reshape(6, 4)))
    assert torch.equal(R.heading_rotation(angle).reshape(6, 3, 3), R.heading_rotation(angle.reshape(6)))
    rot = R.quat_to_rotmat(q)
    assert torch.allclose(R.rotmat_to_quat(rot).reshape(6, 4), R.rotmat_to_quat(rot.reshape(6, 3, 3)))
    m = torch.randn(2, 3, 3, 3, generator=g, dtype=torch.float64)
    assert torch.equal(R.vee(m).reshape(6, 3), R.vee(m.reshape(6, 3, 3)))
