"""The paper's reward, term by term, on hand-computed examples (float64).

R = c0 R_per + c1 R_dis + R_sta + c, R_per = x_B . (p_t - p)/|p_t - p|, R_dis = -||p_t - p| - d|,
R_sta = -c2 |v_W| - c3 |Omega| - c4 |a_k - a_{k-1}|; default weights (VisFly's tracking code, docs/sources.md):
c = 0.1, c0 = 0.05, c1 = 0.02, c2 = 0.002, c3 = 0.004, c4 = 0.001.
"""

import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.task.reward import RewardWeights, reward_terms, safe_norm

W = RewardWeights()
F64 = torch.float64
IDENTITY = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=F64)  # body x = world +x
ZERO3 = torch.zeros(1, 3, dtype=F64)
ZERO4 = torch.zeros(1, 4, dtype=F64)


def _v(*xs: float) -> torch.Tensor:
    return torch.tensor([xs], dtype=F64)


def _terms(
    target=(3.0, 0.0, 0.0),
    quat=IDENTITY,
    vel=ZERO3,
    omega=ZERO3,
    action=ZERO4,
    prev=ZERO4,
    distance_m=3.0,
    pos=ZERO3,
):
    return reward_terms(W, distance_m, pos, quat, vel, omega, _v(*target), action, prev)


def _close(actual: torch.Tensor, expected: float, tol: float = 1e-9) -> None:
    assert actual.shape == (1,)
    assert abs(actual.item() - expected) < tol, (actual.item(), expected)


def test_default_weights_are_the_reference_set() -> None:
    assert (W.alive, W.perception, W.distance) == (0.1, 0.05, 0.02)
    assert (W.velocity, W.body_rate, W.action_change) == (0.002, 0.004, 0.001)


def test_target_straight_ahead_at_the_desired_distance() -> None:
    # Drone at the origin facing +x, target at (3, 0, 0), d = 3: R_per = x_B . e = 1, R_dis = 0.
    t = _terms()
    _close(t.perception, 0.05 * 1.0)
    _close(t.distance, 0.0, tol=1e-9)  # safe_norm: sqrt(9 + 1e-12) - 3 ~ 1.7e-13
    _close(t.velocity, 0.0, tol=1e-8)  # at rest: -0.002 * sqrt(1e-12) = -2e-9
    _close(t.body_rate, 0.0, tol=1e-8)
    _close(t.action_change, 0.0, tol=1e-8)
    _close(t.alive, 0.1)
    _close(t.total(), 0.1 + 0.05, tol=1e-8)


def test_target_to_the_side_one_metre_too_far() -> None:
    # Target at (0, 4, 0): x_B = (1, 0, 0) is perpendicular -> R_per = 0;
    # |p_t - p| = 4, d = 3 -> R_dis = -|4 - 3| = -1 -> c1 R_dis = -0.02.
    t = _terms(target=(0.0, 4.0, 0.0))
    _close(t.perception, 0.0)
    _close(t.distance, -0.02)


def test_target_behind_and_too_close() -> None:
    # Target at (-2, 0, 0): R_per = -1 -> -0.05; R_dis = -|2 - 3| = -1 -> -0.02.
    t = _terms(target=(-2.0, 0.0, 0.0))
    _close(t.perception, -0.05)
    _close(t.distance, -0.02)


def test_perception_uses_the_body_x_axis_of_the_quaternion() -> None:
    # Yaw +90 deg: q = (cos 45, 0, 0, sin 45), x_B = world +y.
    # Target at (3, 3, 0), |rel| = 3 sqrt 2:
    # R_per = (0, 1, 0) . (3, 3, 0) / (3 sqrt 2) = 1/sqrt 2; R_dis = -(3 sqrt 2 - 3).
    h = math.sqrt(0.5)
    t = _terms(target=(3.0, 3.0, 0.0), quat=_v(h, 0.0, 0.0, h))
    _close(t.perception, 0.05 / math.sqrt(2.0))
    _close(t.distance, -0.02 * (3.0 * math.sqrt(2.0) - 3.0))


def test_stability_terms() -> None:
    # |v_W| = |(3, 4, 0)| = 5 -> -0.002 * 5 = -0.010
    # |Omega| = |(2, 3, 6)| = 7 -> -0.004 * 7 = -0.028
    # |a_k - a_{k-1}| = |(0.5, 2, -1, 4) - (-0.5, 0, 1, 0)| = |(1, 2, -2, 4)| = 5
    #   -> -0.001 * 5 = -0.005
    t = _terms(
        vel=_v(3.0, 4.0, 0.0),
        omega=_v(2.0, 3.0, 6.0),
        action=_v(0.5, 2.0, -1.0, 4.0),
        prev=_v(-0.5, 0.0, 1.0, 0.0),
    )
    _close(t.velocity, -0.010)
    _close(t.body_rate, -0.028)
    _close(t.action_change, -0.005)
    # total = 0.05 (facing, R_per = 1) + 0 (d = 3) - 0.010 - 0.028 - 0.005 + 0.1 = 0.107
    _close(t.total(), 0.107)


def test_velocity_penalty_uses_the_world_norm_at_any_attitude() -> None:
    # |v| does not depend on the frame: same -0.01 with the drone yawed by 90 deg.
    h = math.sqrt(0.5)
    t = _terms(vel=_v(3.0, 4.0, 0.0), quat=_v(h, 0.0, 0.0, h))
    _close(t.velocity, -0.010)


def test_per_agent_distance_tensor() -> None:
    # Both agents 4 m from their targets; d = (3, 4.5): R_dis = (-1, -0.5) -> (-0.02, -0.01).
    pos = torch.zeros(2, 3, dtype=F64)
    target = torch.tensor([[4.0, 0.0, 0.0], [0.0, 0.0, 4.0]], dtype=F64)
    quat = IDENTITY.expand(2, 4)
    z3, z4 = torch.zeros(2, 3, dtype=F64), torch.zeros(2, 4, dtype=F64)
    t = reward_terms(W, torch.tensor([3.0, 4.5], dtype=F64), pos, quat, z3, z3, target, z4, z4)
    assert t.distance.shape == (2,)
    assert torch.allclose(t.distance, torch.tensor([-0.02, -0.01], dtype=F64), atol=1e-9)
    # Second target straight up: x_B . (0, 0, 1) = 0.
    assert torch.allclose(t.perception, torch.tensor([0.05, 0.0], dtype=F64), atol=1e-12)


def test_custom_weights_scale_each_term() -> None:
    w = RewardWeights(alive=1.0, perception=2.0, distance=3.0, velocity=4.0, body_rate=5.0, action_change=6.0)
    t = reward_terms(
        w,
        3.0,
        ZERO3,
        IDENTITY,
        _v(3.0, 4.0, 0.0),
        _v(2.0, 3.0, 6.0),
        _v(0.0, 4.0, 0.0),
        _v(1.0, 2.0, 2.0, 4.0),
        ZERO4,
    )
    # R_per 0 (target to the side), R_dis -1, |v| 5, |Omega| 7, |da| 5.
    vals = [t.alive, t.perception, t.distance, t.velocity, t.body_rate, t.action_change]
    for got, want in zip(vals, [1.0, 0.0, -3.0, -20.0, -35.0, -30.0], strict=True):
        _close(got, want, tol=1e-8)


@pytest.mark.parametrize("n", [1, 5])
def test_gradient_is_finite_at_rest(n: int) -> None:
    # Zero velocity, zero rates, unchanged action: |x| has no gradient at 0, safe_norm gives 0.
    vel = torch.zeros(n, 3, dtype=F64, requires_grad=True)
    omega = torch.zeros(n, 3, dtype=F64, requires_grad=True)
    action = torch.zeros(n, 4, dtype=F64, requires_grad=True)
    pos = torch.zeros(n, 3, dtype=F64, requires_grad=True)
    target = torch.tensor([[3.0, 0.0, 0.0]], dtype=F64).expand(n, 3)
    t = reward_terms(
        W, 3.0, pos, IDENTITY.expand(n, 4), vel, omega, target, action, torch.zeros(n, 4, dtype=F64)
    )
    t.total().sum().backward()
    for g in (vel.grad, omega.grad, action.grad, pos.grad):
        assert g is not None and torch.isfinite(g).all()
    # d/dv of -c2 sqrt(|v|^2 + eps) at v = 0 is exactly 0 (no direction is preferred).
    assert torch.equal(vel.grad, torch.zeros_like(vel))
    # R_per = 1 is at its maximum, so it adds no lateral gradient: dR/dp_y = dR/dp_z = 0.
    assert pos.grad[:, 1:].abs().max() < 1e-12


def test_gradient_of_distance_term_points_toward_the_desired_distance() -> None:
    # Target 5 m ahead with d = 3: R_dis = -(|p_t - p| - 3), dR/dp_x = +c1 (flying closer helps).
    pos = torch.zeros(1, 3, dtype=F64, requires_grad=True)
    t = reward_terms(W, 3.0, pos, IDENTITY, ZERO3, ZERO3, _v(5.0, 0.0, 0.0), ZERO4, ZERO4)
    t.distance.sum().backward()
    assert abs(pos.grad[0, 0].item() - 0.02) < 1e-9


def test_safe_norm_value_and_gradient() -> None:
    x = torch.tensor([[3.0, 4.0], [0.0, 0.0]], dtype=F64, requires_grad=True)
    n = safe_norm(x)
    # sqrt(25 + 1e-12) = 5 + 1e-13; sqrt(1e-12) = 1e-6.
    assert torch.allclose(n, torch.tensor([5.0, 1e-6], dtype=F64), atol=1e-12)
    n.sum().backward()
    # d|x|/dx = x/|x|: (0.6, 0.8) and 0 at the origin.
    assert torch.allclose(x.grad, torch.tensor([[0.6, 0.8], [0.0, 0.0]], dtype=F64), atol=1e-12)


def _roll_quat(angle_rad: float, requires_grad: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """The roll angle (a leaf, rad) and its (1, 4) quaternion about body x."""
    a = torch.tensor(angle_rad, dtype=F64, requires_grad=requires_grad)
    return a, torch.stack((torch.cos(a / 2), torch.sin(a / 2), torch.zeros_like(a), torch.zeros_like(a))).unsqueeze(0)


@pytest.mark.parametrize(
    ("roll_deg", "want"),
    # -c (cos 60 - cos roll)+ with c = 2: free up to 60 deg, then -2 (0.5 - cos).
    [(0.0, 0.0), (45.0, 0.0), (60.0, 0.0), (90.0, -1.0), (120.0, -2.0), (180.0, -3.0)],
)
def test_tilt_penalty_is_a_hinge_on_the_cosine(roll_deg: float, want: float) -> None:
    w = RewardWeights(tilt=2.0, tilt_free_deg=60.0)
    _, quat = _roll_quat(math.radians(roll_deg))
    t = reward_terms(w, 3.0, ZERO3, quat, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4)
    _close(t.tilt, want, tol=1e-9)
    # Off by default: the paper's reward is unchanged.
    assert _terms(quat=quat).tilt.item() == 0.0


def test_tilt_penalty_gradient_matches_the_analytic_derivative() -> None:
    # d/droll of -c (cos 60 - cos roll) = -c sin roll beyond 60 deg, exactly 0 below (and upright).
    w = RewardWeights(tilt=2.0, tilt_free_deg=60.0)
    for roll_deg, want in ((75.0, -2.0 * math.sin(math.radians(75.0))), (30.0, 0.0), (0.0, 0.0)):
        a, quat = _roll_quat(math.radians(roll_deg), requires_grad=True)
        t = reward_terms(w, 3.0, ZERO3, quat, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4)
        (g,) = torch.autograd.grad(t.tilt.sum(), a)
        assert abs(g.item() - want) < 1e-9, roll_deg


def test_tilt_weights_are_checked() -> None:
    with pytest.raises(ConfigError, match="tilt"):
        RewardWeights(tilt=-1.0)
    with pytest.raises(ConfigError, match="tilt_free_deg"):
        RewardWeights(tilt=1.0, tilt_free_deg=200.0)


# ----------------------------------------------------------------------------- image centring (ours)
def _cam(right: float, down: float, depth: float) -> torch.Tensor:
    return torch.tensor([[right, down, depth]], dtype=F64)


@pytest.mark.parametrize(
    ("cam", "angles"),
    # Angular offsets atan2(right, depth) and atan2(down, depth): atan2(1, 3) = 0.32175 rad,
    # atan2(-0.5, 3) = -0.16515 rad.
    [((0.0, 0.0, 3.0), (0.0, 0.0)), ((1.0, -0.5, 3.0), (math.atan2(1.0, 3.0), math.atan2(-0.5, 3.0))),
     ((0.0, 1.0, -1.0), (math.pi, math.atan2(1.0, -1.0)))],  # behind: the offsets exceed 90 deg
)
def test_image_term_is_the_smoothed_l1_of_the_angular_offsets(cam, angles) -> None:
    w = RewardWeights(image=0.5, image_smooth_rad=0.02)
    t = reward_terms(w, 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4, _cam(*cam))
    s = lambda x: math.sqrt(x * x + 0.02**2) - 0.02  # noqa: E731
    _close(t.image, -0.5 * (s(angles[0]) + s(angles[1])), tol=1e-12)
    _close(t.total() - t.image, (t.total() - t.image).item())  # the other terms are untouched
    assert _terms().image.item() == 0.0  # off by default: the paper's reward


def test_image_term_pulls_with_a_constant_force_unlike_the_cosine() -> None:
    # Far beyond delta the slope of the image term is c per rad whatever the offset; the slope
    # of c0 cos(angle) vanishes at the optimum (why a steady offset survived, docs/training.md).
    w = RewardWeights(image=0.5, image_smooth_rad=0.02)
    for down in (0.3, 0.6):
        a = torch.tensor(math.atan2(down, 3.0), dtype=F64, requires_grad=True)
        cam = torch.stack((torch.zeros((), dtype=F64), 3.0 * torch.tan(a), torch.tensor(3.0, dtype=F64))).unsqueeze(0)
        t = reward_terms(w, 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4, cam)
        (g,) = torch.autograd.grad(t.image.sum(), a)
        want = -0.5 * a.item() / math.sqrt(a.item() ** 2 + 0.02**2)
        assert abs(g.item() - want) < 1e-9 and abs(g.item() + 0.5) < 0.01  # 98-99.9 % of c at 0.1-0.2 rad


def test_image_term_gradient_is_finite_with_the_target_in_the_lens_plane() -> None:
    w = RewardWeights(image=1.0)
    cam = torch.tensor([[0.0, 0.0, 0.0]], dtype=F64, requires_grad=True)
    t = reward_terms(w, 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4, cam)
    (g,) = torch.autograd.grad(t.image.sum(), cam)
    assert torch.isfinite(g).all()


def test_image_weights_are_checked_and_need_the_camera_vector() -> None:
    with pytest.raises(ConfigError, match="image"):
        RewardWeights(image=-0.1)
    with pytest.raises(ConfigError, match="image_smooth_rad"):
        RewardWeights(image=0.1, image_smooth_rad=0.0)
    with pytest.raises(ValueError, match="target_cam"):
        reward_terms(RewardWeights(image=0.1), 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4)


@pytest.mark.parametrize(
    ("target_speed_mps", "extra"),
    # The extra vertical weight: full up to 1.5 m/s of target speed, linear to 0 at 2.5 m/s.
    [(0.0, 0.4), (1.5, 0.4), (2.0, 0.2), (2.25, 0.1), (2.5, 0.0), (4.0, 0.0)],
)
def test_slow_vertical_pull_fades_with_the_target_speed(target_speed_mps: float, extra: float) -> None:
    w = RewardWeights(image=0.5, image_smooth_rad=0.02, image_slow_vertical=0.4)
    s = lambda x: math.sqrt(x * x + 0.02**2) - 0.02  # noqa: E731
    h, v = math.atan2(1.0, 3.0), math.atan2(-0.5, 3.0)
    # The target's velocity in any direction: only its speed counts.
    vel = _v(0.6 * target_speed_mps, 0.0, -0.8 * target_speed_mps)
    t = reward_terms(w, 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4, _cam(1.0, -0.5, 3.0), vel)
    _close(t.image, -0.5 * (s(h) + s(v)) - extra * s(v), tol=1e-12)


def test_slow_vertical_pull_is_checked_and_needs_the_target_velocity() -> None:
    with pytest.raises(ConfigError, match="image_slow_vertical"):
        RewardWeights(image=0.1, image_slow_vertical=-0.1)
    with pytest.raises(ConfigError, match="image_fast_speed_mps"):
        RewardWeights(image=0.1, image_slow_vertical=0.1, image_slow_speed_mps=2.0, image_fast_speed_mps=2.0)
    w = RewardWeights(image=0.1, image_slow_vertical=0.1)
    with pytest.raises(ValueError, match="target_vel_w"):
        reward_terms(w, 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4, _cam(0.0, 0.1, 3.0))


@pytest.mark.parametrize(
    ("target_speed_mps", "weight"),
    # 0.02 at every speed plus 0.03 up to 1.5 m/s of target speed, linear to 0 at 2.5 m/s.
    [(0.0, 0.05), (1.5, 0.05), (2.0, 0.035), (2.25, 0.0275), (2.5, 0.02), (4.0, 0.02)],
)
def test_slow_relative_velocity_weight_fades_with_the_target_speed(target_speed_mps: float, weight: float) -> None:
    w = RewardWeights(relative_velocity=0.02, relative_velocity_slow=0.03)
    target_vel = _v(0.6 * target_speed_mps, 0.0, -0.8 * target_speed_mps)  # only the speed counts
    drone_vel = target_vel + _v(0.0, 2.0, 2.0)  # 2.828 m/s relative to the target
    t = reward_terms(w, 3.0, ZERO3, IDENTITY, drone_vel, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4,
                     target_vel_w=target_vel)  # fmt: skip
    _close(t.relative_velocity, -weight * math.sqrt(8.0), tol=1e-9)
    alone = RewardWeights(relative_velocity_slow=0.03)  # the slow pull alone, without the base weight
    t = reward_terms(alone, 3.0, ZERO3, IDENTITY, drone_vel, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4,
                     target_vel_w=target_vel)  # fmt: skip
    _close(t.relative_velocity, -(weight - 0.02) * math.sqrt(8.0), tol=1e-9)
    with pytest.raises(ConfigError, match="relative_velocity_slow"):
        RewardWeights(relative_velocity_slow=-0.1)
    with pytest.raises(ValueError, match="target_vel_w"):
        reward_terms(alone, 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4)


def test_relative_velocity_term_is_the_norm_of_the_velocity_difference() -> None:
    # Drone (1, 2, 2) m/s, target (1, 0, 0) m/s: |v - v_t| = |(0, 2, 2)| = 2.828 m/s; c = 0.02.
    w = RewardWeights(relative_velocity=0.02)
    t = reward_terms(w, 3.0, ZERO3, IDENTITY, _v(1.0, 2.0, 2.0), ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4,
                     target_vel_w=_v(1.0, 0.0, 0.0))  # fmt: skip
    _close(t.relative_velocity, -0.02 * math.sqrt(8.0), tol=1e-9)
    # Following the target exactly costs nothing (the paper's |v_W| term still does).
    same = reward_terms(w, 3.0, ZERO3, IDENTITY, _v(1.0, 0.0, 0.0), ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4,
                        target_vel_w=_v(1.0, 0.0, 0.0))  # fmt: skip
    _close(same.relative_velocity, 0.0, tol=3e-8)  # safe_norm: -0.02 * sqrt(1e-12) = -2e-8
    assert _terms().relative_velocity.item() == 0.0  # off by default
    with pytest.raises(ConfigError, match="relative_velocity"):
        RewardWeights(relative_velocity=-1.0)
    with pytest.raises(ValueError, match="target_vel_w"):
        reward_terms(w, 3.0, ZERO3, IDENTITY, ZERO3, ZERO3, _v(3.0, 0.0, 0.0), ZERO4, ZERO4)


@pytest.mark.parametrize(
    ("z_m", "vz_mps", "want"),
    [
        (2.0, 0.0, 0.0),  # high and level: no cost
        (0.3, 0.0, -2.0 * (0.5 - 0.3)),  # 0.2 m inside the margin
        (1.0, -2.0, -2.0 * (0.5 - (1.0 - 0.5 * 2.0))),  # sinking at 2 m/s: looks 1 m ahead -> 0 m
        (0.3, 3.0, -2.0 * (0.5 - 0.3)),  # climbing: no look-ahead credit, the height alone counts
        (1.4, -1.0, 0.0),  # looks ahead to 0.9 m, above the margin
    ],
)
def test_ground_term_is_a_hinge_on_the_height_looked_ahead(z_m: float, vz_mps: float, want: float) -> None:
    # -c_g max(0, margin - (z - z_crash + T min(v_z, 0))), c_g = 2 per m, margin 0.5 m, T 0.5 s.
    w = RewardWeights(ground=2.0, ground_margin_m=0.5, ground_lookahead_s=0.5)
    pos = _v(0.0, 0.0, z_m)
    t = reward_terms(w, 3.0, pos, IDENTITY, _v(0.0, 0.0, vz_mps), ZERO3, _v(3.0, 0.0, z_m), ZERO4, ZERO4)
    _close(t.ground, want)
    # The crash height moves the reference: 1 m higher ground sees z = 2 m as 1 m up.
    raised = reward_terms(w, 3.0, _v(0.0, 0.0, z_m + 1.0), IDENTITY, _v(0.0, 0.0, vz_mps), ZERO3,
                          _v(3.0, 0.0, z_m), ZERO4, ZERO4, crash_height_m=1.0)  # fmt: skip
    _close(raised.ground, want)


def test_ground_term_gradient_pushes_up_and_against_the_sink_rate() -> None:
    # Inside the margin d/dz = +c_g and d/dv_z = +c_g T (sinking); the other terms are off.
    w = RewardWeights(alive=0.0, perception=0.0, distance=0.0, velocity=0.0, body_rate=0.0, action_change=0.0,
                      ground=2.0, ground_margin_m=0.5, ground_lookahead_s=0.4)  # fmt: skip
    pos = _v(0.0, 0.0, 0.6).requires_grad_(True)
    vel = _v(0.0, 0.0, -1.0).requires_grad_(True)
    t = reward_terms(w, 3.0, pos, IDENTITY, vel, ZERO3, _v(3.0, 0.0, 1.0), ZERO4, ZERO4)
    _close(t.ground, -2.0 * (0.5 - (0.6 - 0.4)))
    t.total().sum().backward()
    assert torch.allclose(pos.grad, _v(0.0, 0.0, 2.0)) and torch.allclose(vel.grad, _v(0.0, 0.0, 0.8))


def test_ground_term_is_off_by_default_and_checked() -> None:
    assert _terms(pos=_v(0.0, 0.0, 0.01), target=(3.0, 0.0, 0.01)).ground.item() == 0.0
    for bad in ({"ground": -1.0}, {"ground_margin_m": -0.1}, {"ground_lookahead_s": -1.0}):
        with pytest.raises(ConfigError, match="^reward ground, ground_margin_m and ground_lookahead_s must be >= 0$"):
            RewardWeights(**bad)
