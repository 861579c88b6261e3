"""The target sensor: a camera-based detector (YOLO-like) as the policy would meet it on a real drone.

Two kinds. ``ideal`` is the privileged observation the task has always given (the exact relative
target state plus the task's small Gaussian noise, :func:`stabletracker.task.observation.observation`);
it needs nothing from this module. ``realistic`` is a detector on the forward camera
(:mod:`stabletracker.task.camera`) at the control rate (33 Hz, the paper's 30 Hz camera to within
a frame):

* a detection exists only if the target projects inside the image at least ``edge_margin_px``
  from every edge (a box cut by the edge is missed), in front of the camera and no farther than
  ``max_range_m`` (too few pixels for the detector beyond it);
* the measurement is the box centre in pixels with Gaussian noise ``pixel_noise_px`` and the range
  estimated from the box size, with a relative error ``range_noise_frac`` (the box's size error in
  pixels is roughly constant, so the range error grows with the range);
* frames are missed at random (``dropout_prob``) and in bursts (motion blur, occlusion): a burst of
  ``burst_steps`` missed frames starts with probability ``burst_start_prob`` per step;
* a detection of the image taken at step t is delivered at step t + ``latency_steps`` (exposure,
  transfer and inference), exactly: a ring buffer in :class:`SensorState`.

Each detection carries the pose the drone believed it had when the image was taken (from the
own-state estimator), so the estimator can place it in the world without mixing two instants.

Pure and batched: :func:`detect` returns a new :class:`SensorState`; randomness is counter-based
per agent (stream 2 of :mod:`stabletracker.task.noise`), so a run's detections are the same alone
or in any batch.

Per agent (training over real-flight variation, ``RandomisationConfig.sensor_*``): a
:class:`SensorDraw` gives each agent its own latency (at most ``latency_steps``, the buffer's
length), pixel and range noise and dropout rate; without one every agent has the config's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.errors import ConfigError
from stabletracker.task import noise
from stabletracker.task.camera import CameraConfig, project, target_in_camera

SENSOR_KINDS = ("ideal", "realistic")
SENSOR_STREAM = 2  # task/noise.py: lanes 0-3 give the three measurement normals, 4-5 the two uniforms


# Largest latency / burst in control steps: the pending images are one tensor per step of latency,
# so a typo (1e6) would take all memory; 3 s late is no camera a controller can use.
MAX_SENSOR_STEPS = 100


@dataclass(frozen=True)
class SensorConfig:
    """The target sensor. Defaults describe a YOLO-class detector on a 640 x 480, 90 deg camera at
    30 Hz on an onboard computer (chosen before any policy was evaluated with it).

    Attributes:
        kind: "ideal" (privileged relative state, the task's own noise) or "realistic" (this model).
        latency_steps: control steps (30 ms each) from exposure to delivery; 2 = 60 ms (exposure,
            transfer and about 30 ms of inference on a Jetson-class computer).
        pixel_noise_px: std of the box centre in pixels, each axis (2 px: box jitter of a
            person-sized target at a few metres).
        range_noise_frac: std of the range estimate relative to the range (0.05: about 5 px of box
            height error on a 100 px box at 3 m, i.e. a 1.7 m person seen with fy = 320 px).
        max_range_m: no detection beyond this range, m (a person is about 50 px tall at 10 m).
        edge_margin_px: the box centre must lie at least this far inside every image edge, px.
        dropout_prob: probability that a visible target is missed in one frame, independently.
        burst_start_prob: probability per step that a burst of missed frames starts.
        burst_steps: frames missed in a burst (10 = 0.3 s).
    """

    kind: str = "ideal"
    latency_steps: int = 2
    pixel_noise_px: float = 2.0
    range_noise_frac: float = 0.05
    max_range_m: float = 10.0
    edge_margin_px: float = 8.0
    dropout_prob: float = 0.05
    burst_start_prob: float = 0.005
    burst_steps: int = 10

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_KINDS:
            raise ConfigError(f"sensor kind must be one of {', '.join(SENSOR_KINDS)}, got '{self.kind}'")
        for name in ("latency_steps", "burst_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SENSOR_STEPS:
                raise ConfigError(f"sensor.{name} must be an integer in 0..{MAX_SENSOR_STEPS} (3 s), got {value!r}")
        for name in ("pixel_noise_px", "range_noise_frac", "edge_margin_px"):
            value = getattr(self, name)
            if not 0 <= value < math.inf:  # `not (valid)`: NaN fails too
                raise ConfigError(f"sensor.{name} must be >= 0 and finite, got {value!r}")
        if not 0 < self.max_range_m < math.inf:
            raise ConfigError(f"sensor.max_range_m must be > 0 and finite, got {self.max_range_m!r}")
        for name in ("dropout_prob", "burst_start_prob"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ConfigError(f"sensor.{name} must lie in [0, 1], got {value!r}")

    @property
    def realistic(self) -> bool:
        return self.kind == "realistic"


class Detection(NamedTuple):
    """One frame's detection per agent; fields (N, ...) (or (N, L, ...) inside the ring buffer).

    Attributes:
        valid: bool, a detection exists (else the other fields are placeholders, zeros).
        uv_px: (N, 2) measured box centre (u right, v down), px.
        range_m: (N,) measured range to the target, m.
        pose_pos_w: (N, 3) m, the drone position believed at exposure (own-state estimate), world.
        pose_quat_wxyz: (N, 4) the attitude believed at exposure, body -> world.
    """

    valid: Tensor
    uv_px: Tensor
    range_m: Tensor
    pose_pos_w: Tensor
    pose_quat_wxyz: Tensor


class SensorDraw(NamedTuple):
    """Each agent's own sensor, fields (N,): drawn per agent in training (task/randomisation.py),
    never observed by the policy; the estimator knows its own sensor (a real one reads the
    detector's timestamps and its specification).

    Attributes:
        latency_steps: long, control steps from exposure to delivery, 0..``SensorConfig.latency_steps``.
        pixel_noise_px: std of the box centre, px.
        range_noise_frac: std of the range estimate relative to the range.
        dropout_prob: float64, probability of a missed frame (compared with float64 uniforms).
    """

    latency_steps: Tensor
    pixel_noise_px: Tensor
    range_noise_frac: Tensor
    dropout_prob: Tensor


class SensorState(NamedTuple):
    """What the sensor carries between steps.

    Attributes:
        pending: :class:`Detection` with fields (N, L, ...), L = latency_steps: images taken in the
            last L steps, oldest first, not yet delivered.
        burst_left: (N,) long, frames still to be missed by the current burst.
    """

    pending: Detection
    burst_left: Tensor


def _empty(n: int, lead: tuple[int, ...], like: Tensor) -> Detection:
    z = lambda *s: torch.zeros(n, *lead, *s, dtype=like.dtype, device=like.device)  # noqa: E731
    return Detection(torch.zeros(n, *lead, dtype=torch.bool, device=like.device), z(2), z(), z(3), z(4))


def no_detection(n: int, like: Tensor) -> Detection:
    """A frame with no detection for ``n`` agents (fields (N, ...), dtype and device of ``like``)."""
    return _empty(n, (), like)


def initial_sensor_state(cfg: SensorConfig, n: int, like: Tensor) -> SensorState:
    """No images in flight and no burst, for ``n`` agents (dtype and device of ``like``)."""
    return SensorState(_empty(n, (cfg.latency_steps,), like), torch.zeros(n, dtype=torch.long, device=like.device))


def visible(cfg: SensorConfig, cam: CameraConfig, pos_w: Tensor, quat_wxyz: Tensor, tgt_pos_w: Tensor) -> Tensor:
    """(N,) bool: the detector can see the target (in front, centre inside the image by the margin,
    within ``max_range_m``). Poses are the true ones; shapes as :func:`stabletracker.task.camera.project`."""
    proj = project(cam, pos_w, quat_wxyz, tgt_pos_w)
    m = cfg.edge_margin_px
    u, v = proj.u_px, proj.v_px  # NaN behind the camera: every comparison below is then False
    inside = (u >= m) & (u <= cam.width_px - m) & (v >= m) & (v <= cam.height_px - m)
    rng = (tgt_pos_w - pos_w).norm(dim=-1)
    return proj.in_front & inside & (rng <= cfg.max_range_m)


def measure(
    cfg: SensorConfig, cam: CameraConfig, pos_w: Tensor, quat_wxyz: Tensor, tgt_pos_w: Tensor,
    key: Tensor, step: Tensor, burst_left: Tensor, draw: SensorDraw | None = None,
) -> tuple[Detection, Tensor]:  # fmt: skip
    """This step's detection (pose fields zero: :func:`detect` fills them) and the burst counter
    after it; noise and dropout per agent from ``draw`` if given, else the config's.
    Differentiable w.r.t. the poses where the target is detected."""
    if draw is None:
        pixel_px, range_frac, dropout = cfg.pixel_noise_px, cfg.range_noise_frac, cfg.dropout_prob
    else:
        pixel_px, range_frac, dropout = draw.pixel_noise_px.unsqueeze(-1), draw.range_noise_frac, draw.dropout_prob
    seen = visible(cfg, cam, pos_w, quat_wxyz, tgt_pos_w)
    z = noise.normal(key, step, SENSOR_STREAM, 4)[:, :3].to(pos_w.dtype)  # lanes 0-3
    u01 = noise.uniform(key, step, SENSOR_STREAM, 6)[:, 4:]  # lanes 4-5, independent of the normals
    starts = (burst_left == 0) & (u01[:, 1] < cfg.burst_start_prob)
    burst_left = torch.where(starts, torch.full_like(burst_left, cfg.burst_steps), burst_left)
    in_burst = burst_left > 0
    valid = seen & ~in_burst & ~(u01[:, 0] < dropout)
    burst_left = (burst_left - 1).clamp(min=0)
    proj = project(cam, pos_w, quat_wxyz, tgt_pos_w)
    uv = torch.stack((proj.u_px, proj.v_px), -1) + pixel_px * z[:, :2]
    rng = target_in_camera(cam, pos_w, quat_wxyz, tgt_pos_w).norm(dim=-1) * (1.0 + range_frac * z[:, 2])
    # Placeholders where there is no detection, by selection (no NaN of a target behind the camera
    # reaches the filter or the backward pass).
    uv = torch.where(valid.unsqueeze(-1), uv, torch.zeros_like(uv))
    rng = torch.where(valid, rng, torch.zeros_like(rng))
    empty = _empty(pos_w.shape[0], (), pos_w)
    return Detection(valid, uv, rng, empty.pose_pos_w, empty.pose_quat_wxyz), burst_left


def detect(
    cfg: SensorConfig, cam: CameraConfig, state: SensorState, pos_w: Tensor, quat_wxyz: Tensor,
    tgt_pos_w: Tensor, est_pos_w: Tensor, est_quat_wxyz: Tensor, key: Tensor, step: Tensor,
    draw: SensorDraw | None = None,
) -> tuple[SensorState, Detection]:  # fmt: skip
    """One camera frame: take the image at the true pose (``pos_w``, ``quat_wxyz``, (N, 3), (N, 4))
    of the target at ``tgt_pos_w`` (N, 3), tag it with the believed pose (``est_*``), and deliver
    the frame taken ``latency_steps`` steps ago (each agent's own with a ``draw``). ``key``/``step``
    (N,) int64 name the agent's noise draw. Returns the new state and the delivered
    :class:`Detection` (fields (N, ...))."""
    now, burst_left = measure(cfg, cam, pos_w, quat_wxyz, tgt_pos_w, key, step, state.burst_left, draw)
    now = now._replace(pose_pos_w=est_pos_w, pose_quat_wxyz=est_quat_wxyz)
    if cfg.latency_steps == 0:
        return SensorState(state.pending, burst_left), now
    # Ring buffer as a shift (a new tensor, no in-place write): oldest out, newest in. Slot i of
    # (pending, now) is the image of L - i steps ago, so an agent of latency l takes slot L - l
    # (slot 0 for all without a draw); each image is delivered once, since l stays fixed.
    frames = [torch.cat((f, g.unsqueeze(1)), dim=1) for f, g in zip(state.pending, now, strict=True)]
    if draw is None:
        delivered = Detection(*(f[:, 0] for f in frames))
    else:
        slot = cfg.latency_steps - draw.latency_steps  # (N,)
        rows = torch.arange(slot.shape[0], device=slot.device)
        delivered = Detection(*(f[rows, slot] for f in frames))
    pending = Detection(*(f[:, 1:] for f in frames))
    return SensorState(pending, burst_left), delivered
