"""The estimators (task/estimator.py), what their own tests left open: the one-line refusals of
``EstimatorConfig`` by their text and a zero coast limit accepted; the locked-track start (its
default noise step, its covariance, the spread of its draw, float64 kept); extrapolation holding
a coasted track like the prediction does; and a detection's covariance with the own-pose error
added, by hand. Mutation gaps of the sensing group."""

from __future__ import annotations

import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.task.camera import CameraConfig
from stabletracker.task.estimator import (
    EstimatorConfig,
    KalmanState,
    detection_to_world,
    extrapolate,
    initial_kalman,
    predict,
)
from stabletracker.task.sensing import Detection, SensorConfig

F64 = torch.float64
CAM = CameraConfig()  # 640 x 480, hfov 90 deg, level mount


# --- EstimatorConfig ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"accel_noise_mps2": math.inf}, "estimator.accel_noise_mps2 must be >= 0 and finite, got inf"),
        ({"own_gyro_noise_radps": math.inf}, "estimator.own_gyro_noise_radps must be >= 0 and finite, got inf"),
        ({"init_pos_std_m": -0.1}, "estimator.init_pos_std_m must be >= 0 and finite, got -0.1"),
        ({"coast_limit_s": -1.0}, "estimator.coast_limit_s must be >= 0 (inf: never hold), got -1.0"),
        ({"coast_limit_s": math.nan}, "estimator.coast_limit_s must be >= 0 (inf: never hold), got nan"),
    ],
)
def test_estimator_config_refusals_name_the_field_and_the_limit(kw: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        EstimatorConfig(**kw)
    assert str(info.value) == message


def test_a_zero_coast_limit_is_accepted_and_holds_from_the_first_missed_frame() -> None:
    cfg = EstimatorConfig(coast_limit_s=0.0)
    assert cfg.coast_limit_steps(0.03) == 0
    state = KalmanState(torch.tensor([[1.0, 2.0, 3.0, 0.5, -0.5, 0.2]], dtype=F64),
                        0.01 * torch.eye(6, dtype=F64)[None], torch.zeros(1, dtype=torch.long))  # fmt: skip
    held = predict(state, 0.03, 2.0, cfg.coast_limit_steps(0.03))
    assert held.x[0].tolist() == [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]


# --- the locked-track start --------------------------------------------------------------------


def _truth(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    pos = torch.tensor([3.0, -1.0, 1.5], dtype=F64).expand(n, 3)
    vel = torch.tensor([1.0, 0.5, 0.0], dtype=F64).expand(n, 3)
    return pos, vel


def test_the_start_defaults_to_noise_step_0() -> None:
    cfg = EstimatorConfig()
    pos, vel = _truth(4)
    key = torch.tensor([3, 1, 4, 1_000_000_007])
    default = initial_kalman(cfg, pos, vel, key)
    explicit = initial_kalman(cfg, pos, vel, key, torch.zeros(4, dtype=torch.long))
    assert all(torch.equal(a, b) for a, b in zip(default, explicit, strict=True))
    assert not torch.equal(initial_kalman(cfg, pos, vel, key, torch.ones(4, dtype=torch.long)).x, default.x)


def test_the_start_covariance_is_the_diagonal_of_the_start_variances_in_float64() -> None:
    cfg = EstimatorConfig(init_pos_std_m=0.3, init_vel_std_mps=0.7)
    pos, vel = _truth(2)
    k = initial_kalman(cfg, pos, vel, torch.arange(2))
    assert k.x.dtype == F64 and k.cov.dtype == F64 and k.since_detection_steps.tolist() == [0, 0]
    want = torch.diag(torch.tensor([0.3**2] * 3 + [0.7**2] * 3, dtype=F64)).expand(2, 6, 6)
    assert torch.equal(k.cov, want)


def test_the_start_error_is_a_normal_draw_of_the_start_std() -> None:
    """(x - truth) / std over 4000 agents: zero mean, unit spread, no value beyond 5 sigma
    (a normal exceeds 5 sigma once in 1.7 million draws; 24000 are made here)."""
    n = 4000
    cfg = EstimatorConfig(init_pos_std_m=0.1, init_vel_std_mps=0.2)
    pos, vel = _truth(n)
    k = initial_kalman(cfg, pos, vel, torch.arange(n), torch.full((n,), 3, dtype=torch.long))
    std = torch.tensor([0.1] * 3 + [0.2] * 3, dtype=F64)
    e = (k.x - torch.cat((pos, vel), -1)) / std
    assert e.abs().max().item() < 5.0
    assert e.mean(0).abs().max().item() < 0.07  # standard error 0.016: 4.4 sigma
    assert (e.std(0) - 1).abs().max().item() < 0.06  # standard error 0.011: 5.3 sigma


# --- extrapolation of a coasted track ----------------------------------------------------------


def test_extrapolation_holds_a_track_past_the_coast_limit() -> None:
    """``extrapolate`` is ``predict`` repeated, coast limit included: a track one step short of
    the limit moves one step at its velocity, then holds there with zero velocity; with
    ``agent_steps`` an agent with one step of latency only takes the constant-velocity step."""
    dt, limit = 0.03, 10
    x0 = torch.tensor([1.0, 2.0, 1.5, 1.2, -0.4, 0.1], dtype=F64)
    state = KalmanState(x0.expand(2, 6).clone(), 0.01 * torch.eye(6, dtype=F64).expand(2, 6, 6),
                        torch.full((2,), limit - 1, dtype=torch.long))  # fmt: skip
    moved = x0[:3] + dt * x0[3:]
    ahead = extrapolate(state, 3, dt, 2.0, limit)
    for row in range(2):
        assert torch.allclose(ahead.x[row, :3], moved, atol=1e-12) and (ahead.x[row, 3:] == 0).all()
    assert ahead.since_detection_steps.tolist() == [limit + 2, limit + 2]
    own = extrapolate(state, 3, dt, 2.0, limit, agent_steps=torch.tensor([3, 1]))
    assert torch.allclose(own.x[0, :3], moved, atol=1e-12) and (own.x[0, 3:] == 0).all()
    assert torch.allclose(own.x[1], torch.cat((moved, x0[3:])), atol=1e-12)  # one step: not yet held
    assert own.since_detection_steps.tolist() == [limit + 2, limit]


# --- a detection's covariance with the own-pose error --------------------------------------------


def test_the_own_pose_error_adds_in_variance_across_and_along_the_ray() -> None:
    """Two detections from a level drone at the origin: the image centre at 5 m (ray = body x)
    and an off-centre one at 3 m. Lateral variance (range px / f)^2 + (range att)^2 + pos^2,
    radial variance (frac range)^2 + pos^2 (module docstring), by hand."""
    sensor = SensorConfig(kind="realistic", pixel_noise_px=2.0, range_noise_frac=0.05)
    own = EstimatorConfig(own_att_noise_deg=1.0, own_pos_noise_m=0.05)
    det = Detection(
        valid=torch.tensor([True, True]),
        uv_px=torch.tensor([[320.0, 240.0], [400.0, 200.0]], dtype=F64),
        range_m=torch.tensor([5.0, 3.0], dtype=F64),
        pose_pos_w=torch.zeros(2, 3, dtype=F64),
        pose_quat_wxyz=torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=F64).expand(2, 4),
    )
    z_w, r_cov = detection_to_world(sensor, CAM, det, own)
    assert torch.allclose(z_w[0], torch.tensor([5.0, 0.0, 0.0], dtype=F64), atol=1e-12)
    # Centre detection, by hand: lateral 0.03125^2 + (5 pi / 180)^2 + 0.05^2, radial 0.25^2 + 0.05^2.
    lat = (5 * 2.0 / 320) ** 2 + (5 * math.pi / 180) ** 2 + 0.05**2
    rad = (0.05 * 5) ** 2 + 0.05**2
    assert torch.allclose(r_cov[0], torch.diag(torch.tensor([rad, lat, lat], dtype=F64)), rtol=1e-12, atol=1e-15)
    # Off-centre: the same along and across its own ray.
    ray = z_w[1] / z_w[1].norm()
    rng = 3.0
    lat1 = (rng * 2.0 / CAM.fx_px) ** 2 + (rng * math.radians(1.0)) ** 2 + 0.05**2
    rad1 = (0.05 * rng) ** 2 + 0.05**2
    want = lat1 * (torch.eye(3, dtype=F64) - torch.outer(ray, ray)) + rad1 * torch.outer(ray, ray)
    assert torch.allclose(r_cov[1], want, rtol=1e-12, atol=1e-15)
    # Without the own-pose error, the sensor's alone (smaller in every direction).
    _, bare = detection_to_world(sensor, CAM, det)
    assert torch.allclose(bare[0], torch.diag(torch.tensor([0.25**2, 0.03125**2, 0.03125**2], dtype=F64)))
