"""The paper's reward (Eq. reward_func), term by term, differentiable.

R = c0 R_per + c1 R_dis + R_sta + c with
R_per = x_B . (p_t - p) / |p_t - p|,  R_dis = -| |p_t - p| - d |,
R_sta = -c2 |v_W| - c3 |Omega| - c4 |a_k - a_{k-1}|.
Default weights are the VisFly tracking set-up's (docs/sources.md, VisFly). Two terms are ours and off by
default: a tilt penalty -c_tilt max(0, cos(tilt_free) - cos(tilt)) on the angle between body z
and world z, zero up to ``tilt_free_deg``; and an image-centring penalty
-c_img (s(theta_H) + s(theta_V)) on the target's angular offsets from the optical axis, with
s(x) = sqrt(x^2 + delta^2) - delta (``image_smooth_rad`` = delta), which is L1-like beyond delta.
Why the second: R_per = cos(angle) is quadratic near its optimum, so a steady offset of a few
degrees costs almost nothing and its gradient vanishes; the L1-like term keeps a constant pull
towards the image centre in each axis separately (docs/training.md, the vertical offset).
Two more of ours, off by default: a penalty on the velocity relative to the target, and a ground
barrier -c_g max(0, margin - (z - z_crash + T min(v_z, 0))) on the height looked ahead by the
sink rate (a crash is a discrete end that no gradient sees; docs/robustness.md, "Crashes").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.dynamics.rotations import quat_to_rotmat
from stabletracker.errors import ConfigError

# Norms of exactly-zero vectors (a drone at rest, an unchanged action) have an undefined
# gradient (0/0 -> NaN in autograd); adding this inside the square root changes the value by
# at most 1e-6 and keeps every gradient finite.
_NORM_EPS_SQ = 1e-12


def safe_norm(x: Tensor) -> Tensor:
    """Euclidean norm over the last dim with a finite gradient at 0; (..., k) -> (...,)."""
    return torch.sqrt((x * x).sum(-1) + _NORM_EPS_SQ)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the paper's reward; defaults from VisFly's tracking code (docs/sources.md)."""

    alive: float = 0.1  # c
    perception: float = 0.05  # c0
    distance: float = 0.02  # c1, per metre of distance error
    velocity: float = 0.002  # c2, per m/s
    body_rate: float = 0.004  # c3, per rad/s
    action_change: float = 0.001  # c4, per unit change of the normalised action
    # Not in the paper (0 = off): per unit of cos(tilt) below cos(tilt_free_deg). A hinge on the
    # cosine rather than on the angle, because d acos / dx is infinite at an upright drone.
    tilt: float = 0.0
    tilt_free_deg: float = 60.0
    # Not in the paper (0 = off): per rad of smoothed angular image offset, each axis.
    image: float = 0.0
    image_smooth_rad: float = 0.02
    # Not in the paper (0 = off): an extra pull per rad of smoothed vertical offset while the
    # target is slow: full up to ``image_slow_speed_mps``, fading linearly to 0 at
    # ``image_fast_speed_mps``. Pressure on the vertical offset at every speed (a larger vertical
    # weight, capped or low-passed) centred better but lost the target in fast sustained turns,
    # where the banked rigid camera needs a vertical offset (docs/training.md, third iteration).
    image_slow_vertical: float = 0.0
    image_slow_speed_mps: float = 1.5
    image_fast_speed_mps: float = 2.5
    # Not in the paper (0 = off): per m/s of the drone's velocity relative to the target. The
    # image term alone taught policies to orbit the target at ~1 rad/s (docs/training.md).
    relative_velocity: float = 0.0
    # Not in the paper (0 = off): an extra per m/s of relative velocity while the target is slow,
    # fading over the same speeds as ``image_slow_vertical``. A larger relative-velocity weight at
    # every speed stopped the robust recipe's slow orbits but lost more in 3 m/s turns, which need
    # relative motion (docs/robustness.md, "The range at 4.5 m").
    relative_velocity_slow: float = 0.0
    # Not in the paper (0 = off): per m that the drone's height, looked ahead by its sinking
    # speed, lies below ``ground_margin_m`` above the crash height (TaskConfig.min_height_m):
    # -c_g max(0, margin - (z - z_crash + T min(v_z, 0))). A crash ends an agent's episode by a
    # discrete test that no gradient passes through, so BPTT alone never learns to stay off the
    # ground; this barrier is what the gradient sees of it (docs/robustness.md, "Crashes").
    ground: float = 0.0
    ground_margin_m: float = 0.5
    ground_lookahead_s: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):  # an inf weight gives an inf reward and NaN gradients
            if not math.isfinite(getattr(self, f.name)):
                raise ConfigError(f"reward {f.name} must be finite, got {getattr(self, f.name)}")
        if self.tilt < 0 or not 0 <= self.tilt_free_deg <= 180:
            raise ConfigError("reward tilt must be >= 0 and tilt_free_deg in [0, 180]")
        for name in ("relative_velocity", "relative_velocity_slow"):
            if getattr(self, name) < 0:
                raise ConfigError(f"reward {name} must be >= 0")
        if self.ground < 0 or self.ground_margin_m < 0 or self.ground_lookahead_s < 0:
            raise ConfigError("reward ground, ground_margin_m and ground_lookahead_s must be >= 0")
        if self.image < 0 or not self.image_smooth_rad > 0:
            raise ConfigError("reward image must be >= 0 and image_smooth_rad > 0")
        if self.image_slow_vertical < 0 or not 0 <= self.image_slow_speed_mps < self.image_fast_speed_mps:
            raise ConfigError(
                "reward image_slow_vertical must be >= 0 and 0 <= image_slow_speed_mps < image_fast_speed_mps"
            )


class RewardTerms(NamedTuple):
    """Each (N,): the weighted terms summed into the reward (for logging)."""

    perception: Tensor
    distance: Tensor
    velocity: Tensor
    body_rate: Tensor
    action_change: Tensor
    alive: Tensor
    tilt: Tensor
    image: Tensor
    relative_velocity: Tensor
    ground: Tensor

    def total(self) -> Tensor:
        return (
            self.perception + self.distance + self.velocity + self.body_rate + self.action_change + self.alive
            + self.tilt + self.image + self.relative_velocity + self.ground
        )


def smooth_abs(x: Tensor, delta: float) -> Tensor:
    """sqrt(x^2 + delta^2) - delta: 0 at 0, |x| - delta far out, finite gradient everywhere."""
    return torch.sqrt(x * x + delta * delta) - delta


def reward_terms(
    w: RewardWeights,
    distance_m: Tensor | float,
    pos_w: Tensor,
    quat_wxyz: Tensor,
    vel_w: Tensor,
    omega_b: Tensor,
    target_pos_w: Tensor,
    action: Tensor,
    prev_action: Tensor,
    target_cam: Tensor | None = None,
    target_vel_w: Tensor | None = None,
    crash_height_m: float = 0.0,
) -> RewardTerms:
    """Weighted reward terms for N agents. Shapes: (N, 3)/(N, 4), ``distance_m`` scalar or (N,);
    ``target_cam`` (N, 3) m, the target in the camera frame (right, down, depth), needed only
    when ``w.image`` > 0; ``target_vel_w`` (N, 3) m/s, needed only when ``w.relative_velocity``,
    ``w.relative_velocity_slow`` or ``w.image_slow_vertical`` > 0; ``crash_height_m`` the height
    below which the task ends the agent (the ground term's reference); returns (N,) each.

    ``|Omega|`` is the same in body and world frame, so the body rates are used directly.
    """
    rel_w = target_pos_w - pos_w
    dist_m = safe_norm(rel_w)
    rot = quat_to_rotmat(quat_wxyz)
    x_body_w = rot[..., :, 0]
    cos_tilt = rot[..., 2, 2]  # world z component of body z
    r_per = (x_body_w * rel_w).sum(-1) / dist_m
    if w.image_slow_vertical > 0 or w.relative_velocity_slow > 0:
        if target_vel_w is None:
            term = "image_slow_vertical" if w.image_slow_vertical > 0 else "relative_velocity_slow"
            raise ValueError(f"reward {term} > 0 needs target_vel_w")
        # 1 up to image_slow_speed_mps of target speed, linear to 0 at image_fast_speed_mps.
        span = w.image_fast_speed_mps - w.image_slow_speed_mps
        slow = ((w.image_fast_speed_mps - safe_norm(target_vel_w)) / span).clamp(0.0, 1.0)
    if w.image > 0:
        if target_cam is None:
            raise ValueError("reward image > 0 needs target_cam")
        right, down, depth = target_cam.unbind(-1)
        # atan2 is the angular offset in each image axis, defined behind the camera too; its
        # gradient is 0/0 only at (0, 0); a depth of exactly 0 (target in the lens plane) is moved
        # to 1 um so that neither axis meets it.
        depth = torch.where(depth.abs() < 1e-6, torch.full_like(depth, 1e-6), depth)
        off_v = smooth_abs(torch.atan2(down, depth), w.image_smooth_rad)
        image = -w.image * (smooth_abs(torch.atan2(right, depth), w.image_smooth_rad) + off_v)
        if w.image_slow_vertical > 0:
            image = image - w.image_slow_vertical * slow * off_v
    else:
        image = torch.zeros_like(dist_m)
    if w.relative_velocity > 0 or w.relative_velocity_slow > 0:
        if target_vel_w is None:
            raise ValueError("reward relative_velocity > 0 needs target_vel_w")
        weight = w.relative_velocity + (w.relative_velocity_slow * slow if w.relative_velocity_slow > 0 else 0.0)
        rel_vel = -weight * safe_norm(vel_w - target_vel_w)
    else:
        rel_vel = torch.zeros_like(dist_m)
    if w.ground > 0:
        sink_mps = vel_w[..., 2].clamp(max=0.0)
        ahead_m = pos_w[..., 2] - crash_height_m + w.ground_lookahead_s * sink_mps
        ground = -w.ground * (w.ground_margin_m - ahead_m).clamp(min=0.0)
    else:
        ground = torch.zeros_like(dist_m)
    return RewardTerms(
        perception=w.perception * r_per,
        distance=-w.distance * (dist_m - distance_m).abs(),
        velocity=-w.velocity * safe_norm(vel_w),
        body_rate=-w.body_rate * safe_norm(omega_b),
        action_change=-w.action_change * safe_norm(action - prev_action),
        alive=torch.full_like(dist_m, w.alive),
        tilt=-w.tilt * (math.cos(math.radians(w.tilt_free_deg)) - cos_tilt).clamp(min=0.0),
        image=image,
        relative_velocity=rel_vel,
        ground=ground,
    )
