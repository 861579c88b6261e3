"""Pinhole camera: hand-computed projections for the default 640 x 480, 90 deg camera.

Defaults: fx = fy = (640/2) / tan(45 deg) = 320 px, cx = 320, cy = 240, so
e_h = 2 (u - 320) / 640 = right / depth and e_v = 2 (v - 240) / 480 = (320/240) down / depth.
"""

import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.task.camera import CameraConfig, body_to_camera, project

CFG = CameraConfig()
IDENTITY = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
ORIGIN = torch.zeros(1, 3)


def _pitch_quat(theta_rad: float) -> torch.Tensor:
    """Rotation about body y (left) by theta: positive theta puts the nose DOWN in FLU."""
    return torch.tensor([[math.cos(theta_rad / 2), 0.0, math.sin(theta_rad / 2), 0.0]])


def _close(actual: torch.Tensor, expected: float, tol: float = 1e-5) -> None:
    assert actual.shape == (1,)
    assert abs(actual.item() - expected) < tol, (actual.item(), expected)


def test_config_derived_values() -> None:
    assert CFG.fx_px == pytest.approx(320.0)  # 320 / tan(45 deg)
    assert CFG.fy_px == pytest.approx(320.0)
    assert (CFG.cx_px, CFG.cy_px) == (320.0, 240.0)
    # vfov = 2 atan(240 / 320) = 2 * 36.8699 deg = 73.7398 deg
    assert CFG.vfov_deg == pytest.approx(73.7397953, abs=1e-6)
    # hfov 60 deg: fx = 320 / tan(30 deg) = 554.256
    assert CameraConfig(hfov_deg=60.0).fx_px == pytest.approx(554.2562584, abs=1e-6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width_px": 0},
        {"height_px": -480},
        {"width_px": 640.0},
        {"hfov_deg": 0.0},
        {"hfov_deg": 180.0},
        {"hfov_deg": float("nan")},
        {"mount_pitch_deg": 90.0},
        {"mount_pitch_deg": -95.0},
    ],
)
def test_invalid_config_raises(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        CameraConfig(**kwargs)


def test_body_to_camera_axes() -> None:
    r0 = body_to_camera(CFG)
    # rows: right = -y_b, down = -z_b, depth = x_b
    assert torch.equal(r0, torch.tensor([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]))
    r = body_to_camera(CameraConfig(mount_pitch_deg=30.0), dtype=torch.float64)
    assert r.dtype == torch.float64
    torch.testing.assert_close(r @ r.T, torch.eye(3, dtype=torch.float64))
    assert torch.linalg.det(r).item() == pytest.approx(1.0)
    # optical axis tilted up by 30 deg: (cos 30, 0, sin 30) in body coordinates
    torch.testing.assert_close(r[2], torch.tensor([math.sqrt(3) / 2, 0.0, 0.5], dtype=torch.float64))


def test_target_straight_ahead_is_centred() -> None:
    p = project(CFG, ORIGIN, IDENTITY, torch.tensor([[3.0, 0.0, 0.0]]))
    _close(p.u_px, 320.0)
    _close(p.v_px, 240.0)
    _close(p.e_h, 0.0)
    _close(p.e_v, 0.0)
    assert p.in_front.item() and not p.lost.item()


def test_target_left_and_up() -> None:
    # 1 m left at 3 m: right = -1, u = 320 + 320 * (-1/3) / tan(45) = 213.333, e_h = -1/3
    p = project(CFG, ORIGIN, IDENTITY, torch.tensor([[3.0, 1.0, 0.0]]))
    _close(p.u_px, 320.0 - 320.0 / 3.0, 1e-4)
    _close(p.e_h, -1.0 / 3.0)
    _close(p.e_v, 0.0)
    # 1 m up at 3 m: down = -1, v = 240 - 320/3 = 133.333 (up is toward the top row, v < cy);
    # e_v = 2 (133.333 - 240) / 480 = -(320/240)/3 = -4/9: the 4:3 aspect makes it larger than 1/3
    p = project(CFG, ORIGIN, IDENTITY, torch.tensor([[3.0, 0.0, 1.0]]))
    _close(p.v_px, 240.0 - 320.0 / 3.0, 1e-4)
    _close(p.e_v, -4.0 / 9.0)
    _close(p.e_h, 0.0)


def test_yawed_drone() -> None:
    # yaw 90 deg: q = (cos 45, 0, 0, sin 45); body x = world +y (north), body y = world -x (west)
    q = torch.tensor([[math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]])
    pos = torch.tensor([[1.0, 2.0, 0.5]])
    p = project(CFG, pos, q, pos + torch.tensor([[0.0, 3.0, 0.0]]))
    _close(p.e_h, 0.0)
    _close(p.e_v, 0.0)
    # 1 m west = 1 m to the drone's left at depth 3 -> e_h = -1/3 as above
    p = project(CFG, pos, q, pos + torch.tensor([[-1.0, 3.0, 0.0]]))
    _close(p.e_h, -1.0 / 3.0)
    # 3 m south, 1 m east: behind the camera (depth -3), right = world +x = +1 -> e_h = +1,
    # down = 0 -> e_v = +1 by the zero-counts-as-plus convention
    p = project(CFG, pos, q, pos + torch.tensor([[1.0, -3.0, 0.0]]))
    assert p.lost.item() and not p.in_front.item()
    assert (p.e_h.item(), p.e_v.item()) == (1.0, 1.0)


def test_pitched_down_drone_sees_target_high() -> None:
    # Nose down by theta: body x = (cos t, 0, -sin t), body z = (sin t, 0, cos t) in world.
    # Target at world (D, 0, 0): body coords (D cos t, 0, D sin t), so down = -D sin t and
    # depth = D cos t: v = cy - fy tan t, and e_v = 2 (v - h/2) / h = -2 fy tan t / h
    # = -tan t * (w / h) / tan(hfov / 2) = -0.176327 * (4/3) / 1 = -0.235103.
    theta = math.radians(10.0)
    p = project(CFG, ORIGIN, _pitch_quat(theta), torch.tensor([[3.0, 0.0, 0.0]]))
    expected = -math.tan(theta) * (640 / 480) / math.tan(math.radians(45.0))
    assert expected == pytest.approx(-0.2351026, abs=1e-6)
    _close(p.e_v, expected)
    _close(p.v_px, 240.0 - 320.0 * math.tan(theta), 1e-4)
    _close(p.e_h, 0.0)


def test_mount_pitch_compensates_attitude_pitch() -> None:
    theta = math.radians(10.0)
    tilted = CameraConfig(mount_pitch_deg=10.0)
    # camera tilted up 10 deg on a level drone: the target ahead sits low, e_v = +tan(10) * 4/3
    p = project(tilted, ORIGIN, IDENTITY, torch.tensor([[3.0, 0.0, 0.0]]))
    _close(p.e_v, math.tan(theta) * 4.0 / 3.0)
    # nose down 10 deg + mount up 10 deg: the optical axis is horizontal again -> centred
    p = project(tilted, ORIGIN, _pitch_quat(theta), torch.tensor([[3.0, 0.0, 0.0]]))
    _close(p.e_h, 0.0)
    _close(p.e_v, 0.0)
    assert not p.lost.item()


def test_behind_camera_is_lost_with_unit_errors() -> None:
    # body (-3, 1, -0.5): depth -3, right = -1, down = +0.5 -> e = (sign(-1), sign(0.5)) = (-1, +1)
    p = project(CFG, ORIGIN, IDENTITY, torch.tensor([[-3.0, 1.0, -0.5]]))
    assert not p.in_front.item() and p.lost.item()
    assert math.isnan(p.u_px.item()) and math.isnan(p.v_px.item())
    assert (p.e_h.item(), p.e_v.item()) == (-1.0, 1.0)
    # directly behind: right = down = 0 -> both +1 by convention; depth exactly 0 is also behind
    p = project(CFG, ORIGIN, IDENTITY, torch.tensor([[-3.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert p.e_h.tolist() == [1.0, 1.0] and p.e_v.tolist() == [1.0, 1.0]
    assert p.lost.tolist() == [True, True]


def test_outside_fov_is_lost_with_clipped_errors() -> None:
    targets = torch.tensor(
        [
            [1.0, -3.0, 0.0],  # right 3 at depth 1: u = 320 + 960 = 1280, raw e_h = 3 -> 1
            [1.0, 0.0, 1.0],  # up 1 at depth 1: v = 240 - 320 = -80, raw e_v = -4/3 -> -1
            [3.0, -3.0, 0.0],  # exactly on the right edge: u = 640, e_h = 1, still visible
        ]
    )
    p = project(CFG, ORIGIN.expand(3, 3), IDENTITY.expand(3, 4), targets)
    assert p.in_front.tolist() == [True, True, True]
    assert p.lost.tolist() == [True, True, False]
    torch.testing.assert_close(p.u_px, torch.tensor([1280.0, 320.0, 640.0]))
    torch.testing.assert_close(p.v_px, torch.tensor([240.0, -80.0, 240.0]))
    torch.testing.assert_close(p.e_h, torch.tensor([1.0, 0.0, 1.0]))
    torch.testing.assert_close(p.e_v, torch.tensor([0.0, -1.0, 0.0]))


def _random_inputs(n: int, dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    pos = torch.randn(n, 3, generator=g, dtype=dtype)
    quat = torch.randn(n, 4, generator=g, dtype=dtype)
    quat = quat / quat.norm(dim=-1, keepdim=True)
    target = pos + 4.0 * torch.randn(n, 3, generator=g, dtype=dtype)
    return pos, quat, target


def test_batch_equals_per_sample() -> None:
    cfg = CameraConfig(mount_pitch_deg=15.0)
    pos, quat, target = _random_inputs(32, torch.float32)
    batch = project(cfg, pos, quat, target)
    assert batch.lost.any() and (~batch.lost).any()  # both kinds of sample are exercised
    for i in range(32):
        single = project(cfg, pos[i : i + 1], quat[i : i + 1], target[i : i + 1])
        for b, s in zip(batch, single, strict=True):
            torch.testing.assert_close(b[i : i + 1], s, equal_nan=True)


def test_float64_and_frame_consistency() -> None:
    # Rotating the whole scene (drone attitude and target offset) by one world rotation leaves
    # the image unchanged; checked in float64 to 1e-12.
    pos, quat, target = _random_inputs(16, torch.float64, seed=1)
    p = project(CFG, pos, quat, target)
    assert p.e_h.dtype == torch.float64 and p.u_px.dtype == torch.float64
    qz = torch.tensor([math.cos(0.35), 0.0, 0.0, math.sin(0.35)], dtype=torch.float64)  # yaw 0.7
    w1, v1 = qz[0], qz[1:]
    w2, v2 = quat[:, 0], quat[:, 1:]
    # Hamilton product qz * quat
    quat_rot = torch.cat(
        [
            (w1 * w2 - (v1 * v2).sum(-1)).unsqueeze(-1),
            w1 * v2 + w2.unsqueeze(-1) * v1 + torch.linalg.cross(v1.expand_as(v2), v2),
        ],
        dim=-1,
    )
    c, s = math.cos(0.7), math.sin(0.7)
    rz = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    p2 = project(CFG, pos, quat_rot, pos + (target - pos) @ rz.T)
    for a, b in zip(p, p2, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-9, equal_nan=True)


def test_gradcheck_in_front_of_camera() -> None:
    g = torch.Generator().manual_seed(2)
    dt = torch.float64
    pos = torch.randn(4, 3, generator=g, dtype=dt)
    noise_q = 0.1 * torch.randn(4, 4, generator=g, dtype=dt)
    quat = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=dt) + noise_q
    # 3 m ahead with < 1 m offsets: comfortably inside the image for near-identity attitudes
    noise_t = 0.3 * torch.randn(4, 3, generator=g, dtype=dt)
    offset = torch.tensor([3.0, 0.0, 0.0], dtype=dt) + noise_t
    target = pos + offset
    cfg = CameraConfig(mount_pitch_deg=5.0)
    p = project(cfg, pos, quat, target)
    assert not p.lost.any()

    def f(pos_w, quat_wxyz, target_w):
        # normalise here: gradcheck perturbs the quaternion off the unit sphere
        quat_unit = quat_wxyz / quat_wxyz.norm(dim=-1, keepdim=True)
        out = project(cfg, pos_w, quat_unit, target_w)
        return out.e_h, out.e_v, out.u_px

    inputs = tuple(t.clone().requires_grad_(True) for t in (pos, quat, target))
    assert torch.autograd.gradcheck(f, inputs)

    # Analytic check at identity attitude: e_h = right / depth = -y / x, so
    # d e_h / d target = (y / x^2, -1 / x, 0) = (0, -1/3, 0) at (3, 0, 0).
    t = torch.tensor([[3.0, 0.0, 0.0]], dtype=dt, requires_grad=True)
    (grad,) = torch.autograd.grad(project(CFG, ORIGIN.to(dt), IDENTITY.to(dt), t).e_h.sum(), t)
    torch.testing.assert_close(grad, torch.tensor([[0.0, -1.0 / 3.0, 0.0]], dtype=dt))


def test_gradient_finite_with_targets_behind() -> None:
    # Samples behind the camera (one at exactly zero depth) must not poison the batch gradient.
    target = torch.tensor([[3.0, 0.5, 0.2], [0.0, 1.0, 0.0], [-2.0, 0.0, 0.0]], requires_grad=True)
    p = project(CFG, ORIGIN.expand(3, 3), IDENTITY.expand(3, 4), target)
    (grad,) = torch.autograd.grad((p.e_h + p.e_v).sum(), target)
    assert torch.isfinite(grad).all()
    assert torch.equal(grad[1:], torch.zeros(2, 3))  # saturated errors carry no gradient
