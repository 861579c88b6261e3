"""Perception: the target sensor (:mod:`~stabletracker.task.sensing`) and the estimators
(:mod:`~stabletracker.task.estimator`) as one pure, batched step, for whoever drives the task.

``perception_step(cfg, cam, dt_s, state, quad, tgt_pos_w, key, step)`` takes the true drone and
target, returns a new :class:`PerceptionState` and what the drone believes (:class:`Perceived`),
from which :func:`stabletracker.task.observation.observation` builds the policy's usual observation
(same layout as in training). Evaluation drives it next to the task (evaluation/rollout.py); the
task step can carry a :class:`PerceptionState` in ``TaskState`` the same way (docs/perception.md).

Order within a step: the own-state estimate (noise at this step), the camera frame at the true
pose tagged with the believed pose, the frame of L steps ago delivered, the filter predicted to
that frame's exposure time and updated, then extrapolated L steps to now.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.config import apply_overrides, from_dict, parse_spec
from stabletracker.dynamics import QuadState
from stabletracker.errors import ConfigError
from stabletracker.task.camera import CameraConfig
from stabletracker.task.estimator import (
    EstimatorConfig,
    KalmanState,
    detection_to_world,
    extrapolate,
    initial_kalman,
    own_state_estimate,
    predict,
    update,
)
from stabletracker.task.sensing import (
    SENSOR_KINDS,
    Detection,
    SensorConfig,
    SensorDraw,
    SensorState,
    detect,
    initial_sensor_state,
    no_detection,
)


@dataclass(frozen=True)
class PerceptionConfig:
    """The sensor and the estimators; ``sensor.kind`` "ideal" means none of this is used."""

    sensor: SensorConfig = field(default_factory=SensorConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)

    @property
    def realistic(self) -> bool:
        return self.sensor.realistic

    @classmethod
    def from_spec(cls, text: str) -> PerceptionConfig:
        """``KIND[,key=value...]``: "ideal", "realistic", or "realistic,latency_steps=3,..." with
        any field of :class:`SensorConfig` or :class:`EstimatorConfig`; one-line errors."""
        kind, items = parse_spec(text, "--sensor", SENSOR_KINDS, optionless=("ideal",))
        part_of = {f.name: "estimator" for f in dataclasses.fields(EstimatorConfig)}
        part_of.update({f.name: "sensor" for f in dataclasses.fields(SensorConfig) if f.name != "kind"})
        routed = []
        for item in items:  # each option goes to the config that has it
            key = item.partition("=")[0].strip()
            if key not in part_of:
                raise ConfigError(f"--sensor: unknown option '{key}' (valid: {', '.join(sorted(part_of))})")
            routed.append(f"{part_of[key]}.{item}")
        return from_dict(cls, apply_overrides({"sensor": {"kind": kind}}, routed))


class PerceptionState(NamedTuple):
    sensor: SensorState
    kalman: KalmanState
    # (N,) bool: the agent observes through this perception (True) or the true state (False).
    # All True but when training mixes the two (``TaskConfig.perception_fraction``).
    active: Tensor
    # Each agent's own sensor (training's per-agent sensor variation), else None: the config's.
    draw: SensorDraw | None = None


class Perceived(NamedTuple):
    """What the drone believes after a step; fields (N, ...).

    Attributes:
        quad: the own-state estimate (noisy position, velocity, attitude, body rates).
        tgt_pos_w: (N, 3) m, estimated target position now, world.
        tgt_vel_w: (N, 3) m/s, estimated target velocity now, world.
        tgt_cov: (N, 6, 6) the filter's covariance of them, now.
        detection: the frame delivered this step (``valid`` False when none).
        detection_pos_w: (N, 3) m, that frame's target as a world point (zeros when none).
    """

    quad: QuadState
    tgt_pos_w: Tensor
    tgt_vel_w: Tensor
    tgt_cov: Tensor
    detection: Detection
    detection_pos_w: Tensor


def _now(cfg: PerceptionConfig, dt_s: float, kalman: KalmanState, draw: SensorDraw | None) -> KalmanState:
    e = cfg.estimator
    latency = None if draw is None else draw.latency_steps
    return extrapolate(kalman, cfg.sensor.latency_steps, dt_s, e.accel_noise_mps2, e.coast_limit_steps(dt_s), latency)


def perception_reset(
    cfg: PerceptionConfig, dt_s: float, quad: QuadState, tgt_pos_w: Tensor, tgt_vel_w: Tensor, key: Tensor,
    step: Tensor | None = None, draw: SensorDraw | None = None,
) -> tuple[PerceptionState, Perceived]:  # fmt: skip
    """A locked track at the start (estimator.py): the filter at the exposure time L steps back
    (the target's state carried back at its velocity; L each agent's own with a ``draw``), no
    frames in flight. ``step`` (N,) int64: the agents' noise counters (default 0, a run's start);
    a reset within a run passes its own, so that every restart of an agent draws a new filter start."""
    step = torch.zeros_like(key) if step is None else step
    lag_s = (
        cfg.sensor.latency_steps * dt_s if draw is None else (draw.latency_steps.to(tgt_pos_w.dtype) * dt_s)[:, None]
    )
    kalman = initial_kalman(cfg.estimator, tgt_pos_w - lag_s * tgt_vel_w, tgt_vel_w, key, step)
    sensor = initial_sensor_state(cfg.sensor, quad.pos_w.shape[0], quad.pos_w)
    now = _now(cfg, dt_s, kalman, draw)
    est = own_state_estimate(cfg.estimator, quad, key, step)
    none = no_detection(quad.pos_w.shape[0], quad.pos_w)
    active = torch.ones_like(key, dtype=torch.bool)
    return PerceptionState(sensor, kalman, active, draw), Perceived(
        est, now.x[:, :3], now.x[:, 3:], now.cov, none, torch.zeros_like(tgt_pos_w)
    )


def perceived_now(
    cfg: PerceptionConfig, dt_s: float, state: PerceptionState, quad: QuadState, key: Tensor, step: Tensor
) -> tuple[QuadState, Tensor, Tensor]:
    """What the drone believes now, from the state alone: its own-state estimate at noise step
    ``step`` and the filter extrapolated to now, (N, 3) m and (N, 3) m/s. Equals the ``quad``,
    ``tgt_pos_w`` and ``tgt_vel_w`` of the :class:`Perceived` that produced ``state``, so the task
    can observe any state it holds (pure)."""
    now = _now(cfg, dt_s, state.kalman, state.draw)
    return own_state_estimate(cfg.estimator, quad, key, step), now.x[:, :3], now.x[:, 3:]


def perception_step(
    cfg: PerceptionConfig, cam: CameraConfig, dt_s: float, state: PerceptionState, quad: QuadState,
    tgt_pos_w: Tensor, key: Tensor, step: Tensor, believed_cam: CameraConfig | None = None,
) -> tuple[PerceptionState, Perceived]:  # fmt: skip
    """One control step of perception for the true drone ``quad`` and target ``tgt_pos_w`` (N, 3);
    ``key``/``step`` (N,) int64 are the agent's noise counters (``TaskState.noise_key`` /
    ``noise_step``). The image is taken by the true camera ``cam``; the estimator turns it into a
    world point with ``believed_cam`` (default ``cam``; a mount error of ``eval --perturb``
    makes them differ). Pure."""
    est = own_state_estimate(cfg.estimator, quad, key, step)
    sensor, det = detect(
        cfg.sensor, cam, state.sensor, quad.pos_w, quad.quat_wxyz, tgt_pos_w, est.pos_w, est.quat_wxyz, key, step,
        state.draw,
    )  # fmt: skip
    kalman = predict(state.kalman, dt_s, cfg.estimator.accel_noise_mps2, cfg.estimator.coast_limit_steps(dt_s))
    z_w, r_cov = detection_to_world(cfg.sensor, believed_cam or cam, det, cfg.estimator, state.draw)
    kalman = update(kalman, z_w, r_cov, det.valid)
    now = _now(cfg, dt_s, kalman, state.draw)
    z_w = torch.where(det.valid.unsqueeze(-1), z_w, torch.zeros_like(z_w))
    return PerceptionState(sensor, kalman, state.active, state.draw), Perceived(
        est, now.x[:, :3], now.x[:, 3:], now.cov, det, z_w
    )
