"""Pinhole model of the quadrotor's rigidly mounted forward camera, batched and differentiable.

Frames
------
World ENU (x east, y north, z up); body FLU (x forward, y left, z up); quaternions (w, x, y, z)
rotate body vectors into the world frame. The camera frame follows the usual computer-vision
order ``(right, down, depth)``: ``right = -body y``, ``down = -body z`` and ``depth = body x`` for
a zero mount pitch. A positive ``mount_pitch_deg`` tilts the optical axis UP about body y (the
axis becomes ``(cos p, 0, sin p)`` in body coordinates), so it can compensate the nose-down pitch
a quadrotor needs to fly forward.

Pixels
------
``u = cx + fx * right / depth`` grows to the right and ``v = cy + fy * down / depth`` grows down;
the image spans ``[0, w] x [0, h]`` with the principal point at its centre ``(w/2, h/2)``. Pixels
are square: ``fx = fy = (w/2) / tan(hfov/2)`` and the vertical field of view is derived.

Image errors and lost frames
----------------------------
The paper's metric is ``e_H = 2 (u - w/2) / w`` and ``e_V = 2 (v - h/2) / h``, i.e. -1/+1 at the
left/right (top/bottom) image edge. Raw pinhole values explode near zero depth and flip sign
behind the camera, which would make mean errors meaningless once the target is lost. So:

* in front of the camera (depth > 0) ``e_h``/``e_v`` are the raw values clipped to [-1, 1], the
  image edge; inside the image they are the exact, differentiable pinhole values;
* behind the camera (depth <= 0) both are set to magnitude 1 with the sign of the target's
  direction, ``sign(right)`` and ``sign(down)`` (a zero component counts as +1), and ``u``/``v``
  are NaN because no pixel exists.

A lost frame (behind the camera, or in front but outside the image: raw ``|e| > 1``) therefore
counts as the worst in-image error in every aggregate, and the fraction of lost frames is reported
separately (see :mod:`stabletracker.evaluation.metrics`). A target exactly on the edge
(``|e| == 1``) is still visible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.dynamics.rotations import quat_to_rotmat, rotate_inv
from stabletracker.errors import ConfigError


@dataclass(frozen=True)
class CameraConfig:
    """Intrinsics and mounting of the forward camera.

    Attributes:
        width_px: image width w in pixels.
        height_px: image height h in pixels.
        hfov_deg: horizontal field of view in degrees, in (0, 180).
        mount_pitch_deg: tilt of the optical axis relative to body x in degrees; positive is UP.
    """

    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 90.0
    mount_pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        # Written as `not (valid)` so that NaN values are rejected too.
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ConfigError(f"camera.{name} must be a positive integer, got {value!r}")
        if not (0.0 < self.hfov_deg < 180.0):
            raise ConfigError(f"camera.hfov_deg must be in (0, 180), got {self.hfov_deg!r}")
        if not (abs(self.mount_pitch_deg) < 90.0):
            raise ConfigError(f"camera.mount_pitch_deg must be in (-90, 90), got {self.mount_pitch_deg!r}")

    @property
    def fx_px(self) -> float:
        """Horizontal focal length in pixels, (w/2) / tan(hfov/2)."""
        return 0.5 * self.width_px / math.tan(math.radians(0.5 * self.hfov_deg))

    @property
    def fy_px(self) -> float:
        """Vertical focal length in pixels; equal to fx (square pixels)."""
        return self.fx_px

    @property
    def cx_px(self) -> float:
        """Principal point u coordinate, w/2."""
        return 0.5 * self.width_px

    @property
    def cy_px(self) -> float:
        """Principal point v coordinate, h/2."""
        return 0.5 * self.height_px

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view in degrees, 2 atan((h/2) / fy)."""
        return math.degrees(2.0 * math.atan(0.5 * self.height_px / self.fy_px))


class Projection(NamedTuple):
    """Target as seen by the camera; every field has the batch shape (B,) of the inputs.

    Attributes:
        u_px: horizontal pixel coordinate (right positive); NaN when the target is behind.
        v_px: vertical pixel coordinate (down positive); NaN when the target is behind.
        e_h: normalised horizontal error 2 (u - w/2) / w, bounded to [-1, 1] (module docstring).
        e_v: normalised vertical error 2 (v - h/2) / h, bounded to [-1, 1].
        in_front: bool, target has positive depth along the optical axis.
        lost: bool, behind the camera or outside the image (raw |e_h| > 1 or |e_v| > 1).
    """

    u_px: Tensor
    v_px: Tensor
    e_h: Tensor
    e_v: Tensor
    in_front: Tensor
    lost: Tensor


def body_to_camera(
    cfg: CameraConfig, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None
) -> Tensor:
    """Rotation (3, 3) taking body FLU vectors to camera (right, down, depth) coordinates.

    Rows are the camera axes written in body coordinates; the frame is right-handed
    (right x down = depth).
    """
    p = math.radians(cfg.mount_pitch_deg)
    c, s = math.cos(p), math.sin(p)
    rows = [
        [0.0, -1.0, 0.0],  # right = -body y
        [s, 0.0, -c],  # down: -body z tilted with the axis (perpendicular to it)
        [c, 0.0, s],  # optical axis, tilted up by the mount pitch
    ]
    return torch.tensor(rows, dtype=dtype, device=device)


def _sign_nonzero(x: Tensor) -> Tensor:
    """+1 where x >= 0 (zero counts as +1), -1 elsewhere, in x's dtype."""
    return torch.where(x >= 0, torch.ones_like(x), -torch.ones_like(x))


def target_in_camera(cfg: CameraConfig, pos_w: Tensor, quat_wxyz: Tensor, target_pos_w: Tensor) -> Tensor:
    """(B, 3) m: the target in camera coordinates (right, down, depth); shapes as :func:`project`."""
    rel_b = rotate_inv(quat_to_rotmat(quat_wxyz), target_pos_w - pos_w)
    return rel_b @ body_to_camera(cfg, dtype=rel_b.dtype, device=rel_b.device).T


def project(cfg: CameraConfig, pos_w: Tensor, quat_wxyz: Tensor, target_pos_w: Tensor) -> Projection:
    """Project the target into the drone's camera.

    Args:
        cfg: camera intrinsics and mounting.
        pos_w: (B, 3) m, drone position, world frame.
        quat_wxyz: (B, 4) drone attitude, body->world, (w, x, y, z), unit norm (not
            renormalised here).
        target_pos_w: (B, 3) m, target position, world frame.

    Returns:
        :class:`Projection` with (B,) fields. Differentiable w.r.t. all inputs where the
        target is in front of the camera (zero gradient where the errors are clipped).
    """
    if pos_w.shape[-1] != 3 or target_pos_w.shape[-1] != 3 or quat_wxyz.shape[-1] != 4:
        raise ValueError(
            f"project expects (B,3), (B,4), (B,3); got {tuple(pos_w.shape)}, "
            f"{tuple(quat_wxyz.shape)}, {tuple(target_pos_w.shape)}"
        )
    right, down, depth = target_in_camera(cfg, pos_w, quat_wxyz, target_pos_w).unbind(-1)

    in_front = depth > 0
    # Divide by a harmless depth behind the camera so no inf/NaN reaches the backward pass.
    safe_depth = torch.where(in_front, depth, torch.ones_like(depth))
    u_raw = cfg.cx_px + cfg.fx_px * right / safe_depth
    v_raw = cfg.cy_px + cfg.fy_px * down / safe_depth
    e_h_raw = 2.0 * (u_raw - 0.5 * cfg.width_px) / cfg.width_px
    e_v_raw = 2.0 * (v_raw - 0.5 * cfg.height_px) / cfg.height_px

    nan = torch.full_like(depth, math.nan)
    e_h = torch.where(in_front, e_h_raw.clamp(-1.0, 1.0), _sign_nonzero(right))
    e_v = torch.where(in_front, e_v_raw.clamp(-1.0, 1.0), _sign_nonzero(down))
    outside = (e_h_raw.abs() > 1.0) | (e_v_raw.abs() > 1.0)
    return Projection(
        u_px=torch.where(in_front, u_raw, nan),
        v_px=torch.where(in_front, v_raw, nan),
        e_h=e_h,
        e_v=e_v,
        in_front=in_front,
        lost=~in_front | outside,
    )
