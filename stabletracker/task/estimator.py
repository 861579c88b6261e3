"""State estimation: the drone's own state as an onboard estimator reports it, and a batched
constant-velocity Kalman filter that turns target detections (:mod:`stabletracker.task.sensing`)
into the target position and velocity the policy observes.

Target filter
-------------
State ``x = [p (3) m, v (3) m/s]`` of the target in the world frame, covariance ``P`` (6, 6),
per agent. Motion model: constant velocity driven by white acceleration of std
``accel_noise_mps2`` held over each step (the discrete white-noise-acceleration model):
``F = [[I, dt I], [0, I]]``, ``Q = q^2 G G^T`` with ``G = [dt^2/2 I, dt I]``. Measurement: the
detection's pixel centre and range turned into a world point through the camera model and the
pose the drone believed at exposure, ``z = p + noise``, ``H = [I, 0]``; its covariance is
``sigma_lat^2 (I - r r^T) + sigma_r^2 r r^T`` around the unit ray ``r`` (world frame), with
``sigma_lat = range * pixel_noise_px / f_px`` (bearing error across the ray) and
``sigma_r = range_noise_frac * range`` (range error along it).

Latency: a detection delivered now describes the image of L steps ago. The filter therefore
lives at the exposure time (it is predicted one step, then updated with the frame delivered this
step) and the observation extrapolates it L steps to now (:func:`extrapolate`). With a constant L
this is exact, not an approximation of out-of-sequence updates. Missed frames: prediction only,
so the covariance grows and ``since_detection_steps`` counts up. A track is coasted at constant
velocity for at most ``coast_limit_s``; after that the estimate holds its last position and
forgets the velocity (the covariance keeps growing as the model's). A person a detector lost
turned or stopped more often than not, and a CV extrapolation running away at 3 m/s points the
camera ever further from where the target was last seen, so it is never found again (the first
evaluation of the shipped policy at 3 m/s, docs/perception.md). 0.3 s is when the model's own
prediction spread from the white acceleration alone, q t^2 / 2, reaches 0.1 m, the size of a
detection's error at a few metres.

Start: a run begins with a locked track (as after the take-off and acquisition phase), the filter
at the true target state plus a draw of its start covariance ``init_pos_std_m``/``init_vel_std_mps``.

The policy does not observe ``P`` or ``since_detection_steps``: the shipped policies take the
training observation (18 numbers) and were trained with the ideal sensor, and a policy trained
with the sensor would first have to learn what they mean. Both are in the state for that
training and are recorded by the evaluation (``perception`` series).

Own state
---------
:func:`own_state_estimate` adds white Gaussian noise to position, velocity, attitude (a small
world-frame rotation) and body rates, the errors of a VIO / IMU estimator after filtering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker import records
from stabletracker.dynamics import QuadState
from stabletracker.dynamics.rotations import quat_mul, quat_normalize, quat_to_rotmat, rotate
from stabletracker.errors import ConfigError
from stabletracker.task import noise
from stabletracker.task.camera import CameraConfig, body_to_camera
from stabletracker.task.sensing import Detection, SensorConfig, SensorDraw

OWN_STATE_STREAM = 3  # task/noise.py: position and velocity on the key, attitude and gyro on fork(key, 1)
START_FORK = 2  # fork(key, 2), stream 0: the filter's start draw


@dataclass(frozen=True)
class EstimatorConfig:
    """Target filter and own-state estimator.

    Attributes:
        accel_noise_mps2: std of the target's white acceleration in the constant-velocity model,
            m/s^2 (2: a walking or running person's turns and speed changes).
        init_pos_std_m: start std of the locked track's position, m.
        init_vel_std_mps: start std of its velocity, m/s.
        own_pos_noise_m: std of the own position estimate, m, each axis (VIO).
        own_vel_noise_mps: std of the own velocity estimate, m/s, each axis.
        own_att_noise_deg: std of the own attitude estimate, deg, about each world axis.
        own_gyro_noise_radps: std of the body rates the controller sees, rad/s, each axis.
        coast_limit_s: longest constant-velocity prediction without a detection, s (then the
            estimate holds its position with zero velocity; module docstring); inf: never hold.
    """

    accel_noise_mps2: float = 2.0
    init_pos_std_m: float = 0.1
    init_vel_std_mps: float = 0.2
    own_pos_noise_m: float = 0.02
    own_vel_noise_mps: float = 0.05
    own_att_noise_deg: float = 0.5
    own_gyro_noise_radps: float = 0.02
    coast_limit_s: float = 0.5  # chosen on held-out loops (docs/perception.md), not on 8/B/D

    def __post_init__(self) -> None:
        for name in (
            "accel_noise_mps2", "init_pos_std_m", "init_vel_std_mps", "own_pos_noise_m", "own_vel_noise_mps",
            "own_att_noise_deg", "own_gyro_noise_radps",
        ):  # fmt: skip
            value = getattr(self, name)
            if not 0 <= value < math.inf:  # `not (valid)`: NaN fails too
                raise ConfigError(f"estimator.{name} must be >= 0 and finite, got {value!r}")
        if not self.coast_limit_s >= 0:
            raise ConfigError(f"estimator.coast_limit_s must be >= 0 (inf: never hold), got {self.coast_limit_s!r}")

    def coast_limit_steps(self, dt_s: float) -> int | None:
        """``coast_limit_s`` in control steps of ``dt_s`` (None: never hold)."""
        return None if math.isinf(self.coast_limit_s) else round(self.coast_limit_s / dt_s)


class KalmanState(NamedTuple):
    """The target filter of N agents, at the exposure time of the latest delivered frame.

    Attributes:
        x: (N, 6) [position m, velocity m/s], world frame.
        cov: (N, 6, 6) covariance of ``x`` (m^2, m^2/s, m^2/s^2 blocks).
        since_detection_steps: (N,) long, steps since the last delivered detection.
    """

    x: Tensor
    cov: Tensor
    since_detection_steps: Tensor


def _eye(n: int, like: Tensor) -> Tensor:
    return torch.eye(n, dtype=like.dtype, device=like.device)


def transition(dt_s: float, like: Tensor) -> tuple[Tensor, Tensor]:
    """``F`` (6, 6) and ``G`` (6, 3) of one step of ``dt_s`` s (module docstring)."""
    i3 = _eye(3, like)
    f = torch.cat((torch.cat((i3, dt_s * i3), 1), torch.cat((0 * i3, i3), 1)), 0)
    g = torch.cat((0.5 * dt_s**2 * i3, dt_s * i3), 0)
    return f, g


def initial_kalman(
    cfg: EstimatorConfig, tgt_pos_w: Tensor, tgt_vel_w: Tensor, key: Tensor, step: Tensor | None = None
) -> KalmanState:
    """A locked track: the true target state (N, 3), (N, 3) plus a draw of the start covariance,
    from the agents' ``key`` at noise step ``step`` (N,) (default 0)."""
    std = torch.tensor([cfg.init_pos_std_m] * 3 + [cfg.init_vel_std_mps] * 3, dtype=tgt_pos_w.dtype)
    std = std.to(tgt_pos_w.device)
    step = torch.zeros_like(key) if step is None else step
    z = noise.normal(noise.fork(key, START_FORK), step, 0, 6).to(tgt_pos_w.dtype)
    x = torch.cat((tgt_pos_w, tgt_vel_w), -1) + std * z
    cov = torch.diag_embed((std**2).expand_as(x))
    return KalmanState(x, cov, torch.zeros_like(key))


def predict(
    state: KalmanState, dt_s: float, accel_noise_mps2: float, coast_limit_steps: int | None = None
) -> KalmanState:
    """One step of the constant-velocity model: ``x <- F x``, ``P <- F P F^T + q^2 G G^T``; an
    agent more than ``coast_limit_steps`` steps without a detection holds its position with zero
    velocity instead (None: pure constant velocity)."""
    f, g = transition(dt_s, state.x)
    x = state.x @ f.T
    cov = f @ state.cov @ f.T + accel_noise_mps2**2 * (g @ g.T)
    since = state.since_detection_steps + 1
    if coast_limit_steps is not None:
        hold = torch.cat((state.x[:, :3], torch.zeros_like(state.x[:, 3:])), -1)
        x = torch.where((since > coast_limit_steps).unsqueeze(-1), hold, x)
    return KalmanState(x, cov, since)


def update(state: KalmanState, z_w: Tensor, r_cov: Tensor, valid: Tensor) -> KalmanState:
    """Position measurement ``z_w`` (N, 3) m with covariance ``r_cov`` (N, 3, 3), applied where
    ``valid`` (N,) bool (others unchanged, by selection). Joseph form, so ``P`` stays symmetric
    positive definite in float32."""
    h = torch.cat((_eye(3, state.x), torch.zeros(3, 3, dtype=state.x.dtype, device=state.x.device)), 1)  # (3, 6)
    innov = z_w - state.x[:, :3]
    s = state.cov[:, :3, :3] + r_cov  # H P H^T + R
    # K = P H^T S^-1, solved as S K^T = H P (S and P symmetric).
    gain = torch.linalg.solve(s, state.cov[:, :3, :]).transpose(-1, -2)  # (N, 6, 3)
    x = state.x + (gain @ innov.unsqueeze(-1)).squeeze(-1)
    a = _eye(6, state.x) - gain @ h
    cov = a @ state.cov @ a.transpose(-1, -2) + gain @ r_cov @ gain.transpose(-1, -2)
    m = valid.unsqueeze(-1)
    return KalmanState(
        torch.where(m, x, state.x),
        torch.where(m.unsqueeze(-1), cov, state.cov),
        torch.where(valid, torch.zeros_like(state.since_detection_steps), state.since_detection_steps),
    )


def extrapolate(
    state: KalmanState, steps: int, dt_s: float, accel_noise_mps2: float, coast_limit_steps: int | None = None,
    agent_steps: Tensor | None = None,
) -> KalmanState:  # fmt: skip
    """The filter predicted ``steps`` steps ahead (no measurements): exposure time -> now; with
    ``agent_steps`` (N,) long (each <= ``steps``), each agent only its own number of steps."""
    for i in range(steps):  # L is a handful of steps; the loop is over time, not agents
        ahead = predict(state, dt_s, accel_noise_mps2, coast_limit_steps)
        if agent_steps is None:
            state = ahead
        else:  # agents whose latency is reached keep their state (by selection)
            state = records.select_rows(i < agent_steps, ahead, state)
    return state


def detection_to_world(
    sensor: SensorConfig, cam: CameraConfig, det: Detection, own: EstimatorConfig | None = None,
    draw: SensorDraw | None = None,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """The detected target as a world point (N, 3) m and its covariance (N, 3, 3) m^2 (module
    docstring), from the pixel centre, the range and the believed exposure pose; with ``own``, the
    error of that pose is added (position: isotropic; attitude: across the ray, range x angle);
    with ``draw``, each agent's own sensor noise sets its covariance. Rows without a detection
    give finite placeholders (the update ignores them)."""
    u, v = det.uv_px.unbind(-1)
    ray_c = torch.stack(((u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px, torch.ones_like(u)), -1)
    ray_c = ray_c / ray_c.norm(dim=-1, keepdim=True)
    ray_b = ray_c @ body_to_camera(cam, dtype=ray_c.dtype, device=ray_c.device)  # camera -> body (R^T)
    ray_w = rotate(quat_to_rotmat(det.pose_quat_wxyz), ray_b)
    rng = det.range_m
    z_w = det.pose_pos_w + rng.unsqueeze(-1) * ray_w
    if draw is None:
        pixel_px, range_frac = sensor.pixel_noise_px, sensor.range_noise_frac
    else:
        pixel_px, range_frac = draw.pixel_noise_px, draw.range_noise_frac
    sig_lat = rng * pixel_px / cam.fx_px
    sig_r = range_frac * rng
    if own is not None:  # independent errors add in variance
        sig_att = rng * math.radians(own.own_att_noise_deg)
        sig_lat = (sig_lat**2 + sig_att**2 + own.own_pos_noise_m**2).sqrt()
        sig_r = (sig_r**2 + own.own_pos_noise_m**2).sqrt()
    # A floor of 1 mm keeps S invertible for a noiseless sensor or a placeholder row (range 0).
    sig_lat, sig_r = sig_lat.clamp(min=1e-3), sig_r.clamp(min=1e-3)
    rrt = ray_w.unsqueeze(-1) * ray_w.unsqueeze(-2)
    eye = _eye(3, ray_w)
    r_cov = sig_lat[:, None, None] ** 2 * (eye - rrt) + sig_r[:, None, None] ** 2 * rrt
    return z_w, r_cov


def own_state_estimate(cfg: EstimatorConfig, quad: QuadState, key: Tensor, step: Tensor) -> QuadState:
    """The drone's state as its estimator reports it: ``quad`` with noise on position, velocity,
    attitude and body rates (the rest, which the policy does not observe, unchanged)."""
    dt = quad.pos_w.dtype
    a = noise.normal(key, step, OWN_STATE_STREAM, 6).to(dt)
    b = noise.normal(noise.fork(key, 1), step, OWN_STATE_STREAM, 6).to(dt)
    rotvec = math.radians(cfg.own_att_noise_deg) * b[:, :3]
    # A small rotation to first order, normalised: exact enough for a fraction of a degree.
    dq = quat_normalize(torch.cat((torch.ones_like(rotvec[:, :1]), 0.5 * rotvec), -1))
    return quad._replace(
        pos_w=quad.pos_w + cfg.own_pos_noise_m * a[:, :3],
        vel_w=quad.vel_w + cfg.own_vel_noise_mps * a[:, 3:],
        quat_wxyz=quat_mul(dq, quad.quat_wxyz),
        omega_b=quad.omega_b + cfg.own_gyro_noise_radps * b[:, 3:],
    )
