"""The constant-velocity Kalman filter (two steps by hand, a long run against its own covariance,
prediction through a 1 s gap), detections back to world points, and the own-state noise."""

import math

import pytest
import torch

from stabletracker.dynamics import Airframe, Quadrotor, SimConfig
from stabletracker.dynamics.rotations import quat_from_euler
from stabletracker.task.camera import CameraConfig
from stabletracker.task.estimator import (
    EstimatorConfig,
    KalmanState,
    detection_to_world,
    extrapolate,
    own_state_estimate,
    predict,
    update,
)
from stabletracker.task.sensing import SensorConfig, measure

F64 = torch.float64


def _state(x: list[float], var: list[float], n: int = 1) -> KalmanState:
    x_t = torch.tensor(x, dtype=F64).expand(n, 6)
    cov = torch.diag_embed(torch.tensor(var, dtype=F64).expand(n, 6))
    return KalmanState(x_t, cov, torch.zeros(n, dtype=torch.long))


def test_two_steps_against_the_hand_computed_filter() -> None:
    # Axes are independent (diagonal start, isotropic R), so each axis is a 2-state filter; by hand
    # on the x axis with dt = 0.1, q = 1, r = 0.25, P0 = diag(1, 4), x0 = (0, 1), z1 = 0.2, z2 = 0.3.
    dt, q, r = 0.1, 1.0, 0.25
    p, c, v, xp, xv = 1.0, 0.0, 4.0, 0.0, 1.0
    for z in (0.2, 0.3):
        # predict: F P F^T + q^2 G G^T with G = (dt^2/2, dt)
        p, c, v = p + 2 * dt * c + dt * dt * v + q * q * dt**4 / 4, c + dt * v + q * q * dt**3 / 2, v + q * q * dt * dt
        xp, xv = xp + dt * xv, xv
        # update: S = p + r, K = (p, c) / S
        s = p + r
        kp, kv = p / s, c / s
        xp, xv = xp + kp * (z - xp), xv + kv * (z - xp)
        p, c, v = (1 - kp) * p, (1 - kp) * c, v - kv * c
    # After step 1: P- = (1.040025, 0.4005, 4.01), K = (0.80620, 0.31046), x = (0.16124, 1.0031)...
    state = _state([0, 0, 0, 1, 0, 0], [1, 1, 1, 4, 4, 4])
    r_cov = r * torch.eye(3, dtype=F64).unsqueeze(0)
    for z in (0.2, 0.3):
        state = update(predict(state, dt, q), torch.tensor([[z, 0.0, 0.0]], dtype=F64), r_cov, torch.tensor([True]))
    assert state.x[0, 0].item() == pytest.approx(xp, abs=1e-12)
    assert state.x[0, 3].item() == pytest.approx(xv, abs=1e-12)
    assert state.cov[0, 0, 0].item() == pytest.approx(p, abs=1e-12)
    assert state.cov[0, 0, 3].item() == pytest.approx(c, abs=1e-12)
    assert state.cov[0, 3, 3].item() == pytest.approx(v, abs=1e-12)
    assert state.cov[0, 0, 1].item() == 0.0 and state.since_detection_steps.item() == 0


def test_a_long_constant_velocity_run_follows_the_filters_covariance() -> None:
    # q = 0 is the exact model of a constant-velocity target: the filter is then optimal, so the
    # spread of its errors over many independent agents is its covariance, and with k frames the
    # position variance falls like 4 sigma^2 / k (least squares on a line, at its last point).
    n, dt, sigma, steps = 3000, 0.03, 0.1, 200
    gen = torch.Generator().manual_seed(0)
    vel = torch.tensor([1.5, -0.5, 0.2], dtype=F64)
    truth0 = torch.tensor([3.0, 1.0, 1.0], dtype=F64)
    state = KalmanState(
        torch.cat((truth0, vel)) + torch.tensor([1.0] * 3 + [2.0] * 3, dtype=F64)
        * torch.randn(n, 6, generator=gen, dtype=F64),
        torch.diag_embed(torch.tensor([1.0] * 3 + [4.0] * 3, dtype=F64).expand(n, 6)),
        torch.zeros(n, dtype=torch.long),
    )  # fmt: skip
    r_cov = sigma**2 * torch.eye(3, dtype=F64).expand(n, 3, 3)
    valid = torch.ones(n, dtype=torch.bool)
    for k in range(1, steps + 1):
        truth = truth0 + k * dt * vel
        z = truth + sigma * torch.randn(n, 3, generator=gen, dtype=F64)
        state = update(predict(state, dt, 0.0), z, r_cov, valid)
        if k in (20, 200):
            err = state.x[:, :3] - truth
            empirical = err.var(dim=0)  # per axis
            filt = torch.diagonal(state.cov[0, :3, :3])
            assert torch.allclose(empirical, filt, rtol=0.1), (k, empirical, filt)
            assert filt[0].item() == pytest.approx(4 * sigma**2 / k, rel=0.15)
            verr = (state.x[:, 3:] - vel).var(dim=0)
            assert torch.allclose(verr, torch.diagonal(state.cov[0, 3:, 3:]), rtol=0.1)


def test_a_one_second_gap_is_constant_velocity_extrapolation_with_growing_covariance() -> None:
    dt, q = 0.03, 2.0
    state = _state([1.0, 2.0, 1.5, 1.2, -0.4, 0.1], [0.01, 0.01, 0.01, 0.04, 0.04, 0.04], n=2)
    steps = round(1.0 / dt)  # 33 frames missed
    missing = torch.zeros(2, dtype=torch.bool)
    pos_var, cur = [], state
    for _ in range(steps):
        cur = update(predict(cur, dt, q), torch.full((2, 3), 99.0, dtype=F64), torch.eye(3, dtype=F64).expand(2, 3, 3),
                     missing)  # fmt: skip
        pos_var.append(cur.cov[0, 0, 0].item())
    t = steps * dt
    assert torch.allclose(cur.x[:, :3], state.x[:, :3] + t * state.x[:, 3:], atol=1e-12)
    assert torch.equal(cur.x[:, 3:], state.x[:, 3:]) and cur.since_detection_steps.tolist() == [steps, steps]
    assert all(b > a for a, b in zip(pos_var, pos_var[1:], strict=False))
    # Closed form of the position variance: p0 + 2 t c0 + t^2 v0 (c0 = 0), plus the acceleration of
    # each step held over it and carried m more steps: q^2 (dt^2/2 + m dt^2)^2, m = 0 .. K-1.
    white = q * q * dt**4 * sum((m + 0.5) ** 2 for m in range(steps))
    assert pos_var[-1] == pytest.approx(0.01 + t * t * 0.04 + white, rel=1e-9)
    # extrapolate() is the same prediction (the latency step of perception).
    ahead = extrapolate(state, steps, dt, q)
    assert torch.allclose(ahead.x, cur.x, atol=1e-12) and torch.allclose(ahead.cov, cur.cov, atol=1e-12)


def test_a_noiseless_detection_maps_back_to_the_target_from_any_pose() -> None:
    cam = CameraConfig(mount_pitch_deg=10.0)
    sensor = SensorConfig(kind="realistic", pixel_noise_px=0.0, range_noise_frac=0.0, dropout_prob=0.0,
                          burst_start_prob=0.0)  # fmt: skip
    pos = torch.tensor([[1.0, -2.0, 1.5], [0.0, 0.0, 3.0]], dtype=F64)
    quat = quat_from_euler(torch.tensor([0.2, -0.1], dtype=F64), torch.tensor([-0.15, 0.05], dtype=F64),
                           torch.tensor([0.7, -2.0], dtype=F64))  # fmt: skip
    fwd = torch.stack((torch.cos(torch.tensor([0.7, -2.0])), torch.sin(torch.tensor([0.7, -2.0])), torch.zeros(2)), -1)
    tgt = pos + 3.0 * fwd.double() + torch.tensor([0.3, -0.2, 0.1], dtype=F64)
    det, _ = measure(sensor, cam, pos, quat, tgt, torch.arange(2), torch.ones(2, dtype=torch.long),
                     torch.zeros(2, dtype=torch.long))  # fmt: skip
    assert det.valid.all()
    z_w, r_cov = detection_to_world(sensor, cam, det._replace(pose_pos_w=pos, pose_quat_wxyz=quat))
    assert torch.allclose(z_w, tgt, atol=1e-9)
    assert torch.allclose(r_cov, r_cov.transpose(-1, -2)) and (torch.linalg.eigvalsh(r_cov) > 0).all()
    # The measurement covariance: lateral from the pixels, radial from the range error.
    noisy = SensorConfig(kind="realistic", pixel_noise_px=2.0, range_noise_frac=0.05)
    _, r2 = detection_to_world(noisy, cam, det._replace(pose_pos_w=pos, pose_quat_wxyz=quat))
    ray = (tgt - pos) / (tgt - pos).norm(dim=-1, keepdim=True)
    rng = (tgt - pos).norm(dim=-1)
    radial = torch.einsum("ni,nij,nj->n", ray, r2, ray)
    assert torch.allclose(radial, (0.05 * rng) ** 2)
    assert torch.allclose(torch.linalg.eigvalsh(r2)[:, 0], (rng * 2.0 / cam.fx_px) ** 2)


def test_own_state_noise_has_the_configured_spread_and_none_is_the_truth() -> None:
    n = 4000
    quad = Quadrotor(Airframe.builtin("visfly"), SimConfig(), "cpu", F64).initial_state(
        n, pos_w=torch.zeros(n, 3, dtype=F64), quat_wxyz=torch.tensor([[1.0, 0, 0, 0]], dtype=F64).expand(n, 4),
        vel_w=torch.zeros(n, 3, dtype=F64), drag_scale=torch.ones(n, 1, dtype=F64),
    )  # fmt: skip
    key, step = torch.arange(n), torch.full((n,), 5)
    zero = EstimatorConfig(own_pos_noise_m=0, own_vel_noise_mps=0, own_att_noise_deg=0, own_gyro_noise_radps=0)
    same = own_state_estimate(zero, quad, key, step)
    assert all(torch.equal(a, b) for a, b in zip(same, quad, strict=True))
    cfg = EstimatorConfig(own_pos_noise_m=0.1, own_vel_noise_mps=0.2, own_att_noise_deg=2.0, own_gyro_noise_radps=0.05)
    est = own_state_estimate(cfg, quad, key, step)
    tol = 4 / math.sqrt(n)  # relative std error of a std estimate ~ 1 / sqrt(2 n); generous
    assert est.pos_w.std(0).tolist() == pytest.approx([0.1] * 3, rel=tol)
    assert est.vel_w.std(0).tolist() == pytest.approx([0.2] * 3, rel=tol)
    assert est.omega_b.std(0).tolist() == pytest.approx([0.05] * 3, rel=tol)
    angle = 2 * torch.atan2(est.quat_wxyz[:, 1:].norm(dim=-1), est.quat_wxyz[:, 0])
    assert (angle**2).mean().sqrt().item() == pytest.approx(math.radians(2.0) * math.sqrt(3), rel=tol)
    assert torch.allclose(est.quat_wxyz.norm(dim=-1), torch.ones(n, dtype=F64))


def test_past_the_coast_limit_the_estimate_holds_its_position_with_zero_velocity() -> None:
    dt, limit = 0.03, 10
    state = _state([1.0, 2.0, 1.5, 1.2, -0.4, 0.1], [0.01] * 3 + [0.04] * 3)
    for _ in range(limit):  # within the limit: constant velocity
        state = predict(state, dt, 2.0, limit)
    coasted = torch.tensor([1.0, 2.0, 1.5], dtype=F64) + limit * dt * torch.tensor([1.2, -0.4, 0.1], dtype=F64)
    assert torch.allclose(state.x[0, :3], coasted, atol=1e-12)
    held = predict(predict(state, dt, 2.0, limit), dt, 2.0, limit)
    assert torch.equal(held.x[0, :3], state.x[0, :3]) and (held.x[0, 3:] == 0).all()
    assert held.cov[0, 0, 0] > state.cov[0, 0, 0] and held.since_detection_steps.item() == limit + 2
    # A detection ends the hold: the update moves the estimate and restarts the count.
    found = update(held, torch.tensor([[1.5, 1.8, 1.5]], dtype=F64), 0.01 * torch.eye(3, dtype=F64)[None],
                   torch.tensor([True]))  # fmt: skip
    assert found.since_detection_steps.item() == 0 and found.x[0, 0] > held.x[0, 0]
    assert EstimatorConfig(coast_limit_s=0.3).coast_limit_steps(dt) == limit
    assert EstimatorConfig(coast_limit_s=math.inf).coast_limit_steps(dt) is None
