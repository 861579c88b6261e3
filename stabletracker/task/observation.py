"""The policy's observation: the pure function of a state, its noise, and what a sensing drone believes.

Layout (task/config.py): ``[v_H (3), q_W (4), Omega_B (3), p^t_H (3), v^t_H (3)]`` in the heading
frame H (the world rotated by the drone's yaw), with Gaussian noise on the relative target
position and velocity; with ``obs_distance`` the desired distance d (m) and the range error
|p^t_H| - d (m, from the noisy relative position) follow. We append d rather than re-centre
p^t_H on the desired stand-off point because the stand-off encoding is zero whenever the range
is right and so hides the bearing to the target, which the camera must point along; the range
error is given explicitly because it is what the distance reward penalises and an MLP
approximates a norm only roughly.

With realistic perception (task/perception.py) the target part and the own state come from the
detector and the estimators instead (same layout): :func:`believed_observation`.
"""

from __future__ import annotations

import torch
from torch import Tensor

from stabletracker.dynamics import QuadState
from stabletracker.dynamics.rotations import heading_rotation, quat_conj, quat_from_yaw, quat_mul, rotate, yaw_of
from stabletracker.task import noise as noise_streams
from stabletracker.task import perception as perc
from stabletracker.task.config import TaskConfig
from stabletracker.task.perception import PerceptionConfig, PerceptionState
from stabletracker.task.reward import safe_norm


def observation(
    quad: QuadState, tgt_pos_w: Tensor, tgt_vel_w: Tensor, noise: tuple[Tensor, Tensor] | None = None,
    distance_m: Tensor | None = None, attitude: str = "world",
) -> Tensor:  # fmt: skip
    """(N, 16) observation of ``quad`` for targets at (N, 3) m, (N, 3) m/s, with ``noise`` added
    to the relative position and velocity; (N, 18) with the desired distance ``distance_m`` (N,)
    and the range error appended; ``attitude`` "heading" observes q_yaw^-1 q_W instead of q_W
    (pure; differentiable w.r.t. the state)."""
    yaw = yaw_of(quad.quat_wxyz)
    r_wh = heading_rotation(yaw)
    rel_p, rel_v = tgt_pos_w - quad.pos_w, tgt_vel_w - quad.vel_w
    if noise is not None:
        rel_p, rel_v = rel_p + noise[0], rel_v + noise[1]
    quat = quad.quat_wxyz
    if attitude == "heading":
        quat = quat_mul(quat_conj(quat_from_yaw(yaw)), quat)
        # q and -q are one rotation; the integrator may carry either. Observe the one with w >= 0.
        quat = quat * torch.where(quat[..., :1] < 0, -1.0, 1.0)
    parts = [rotate(r_wh, quad.vel_w), quat, quad.omega_b, rotate(r_wh, rel_p), rotate(r_wh, rel_v)]
    if distance_m is not None:
        d = distance_m.unsqueeze(-1)
        parts += [d, safe_norm(rel_p).unsqueeze(-1) - d]
    return torch.cat(parts, dim=-1)



def observation_noise(
    cfg: TaskConfig, key: Tensor, step: Tensor, dtype: torch.dtype, stream: int = 0
) -> tuple[Tensor, Tensor] | None:
    """Observation noise of agents with ``key`` at ``step`` (N,) each: relative position
    (N, 3) m and relative velocity (N, 3) m/s; None when the task has no noise. Stream 0 is
    a step's observation, 1 the observation after a reset in the same step."""
    if not (cfg.obs_noise_pos_m > 0 or cfg.obs_noise_vel_mps > 0):
        return None
    z = noise_streams.normal(key, step, stream, 6).to(dtype)
    return cfg.obs_noise_pos_m * z[:, :3], cfg.obs_noise_vel_mps * z[:, 3:]


def task_observation(
    cfg: TaskConfig, quad: QuadState, tgt_pos_w: Tensor, tgt_vel_w: Tensor, noise: tuple[Tensor, Tensor] | None,
    distance_m: Tensor,
) -> Tensor:  # fmt: skip
    """The observation in ``cfg``'s configured form (see :func:`observation`)."""
    return observation(quad, tgt_pos_w, tgt_vel_w, noise, distance_m if cfg.obs_distance else None, cfg.obs_attitude)


def believed_observation(
    cfg: TaskConfig, perception: PerceptionConfig, dt_s: float, pstate: PerceptionState, quad: QuadState,
    distance_m: Tensor, key: Tensor, step: Tensor,
) -> Tensor:  # fmt: skip
    """(N, base obs) observation of what the drone believes (its own-state estimate, the
    filter's target extrapolated to now) for the true state ``quad``."""
    est, tgt_pos_w, tgt_vel_w = perc.perceived_now(perception, dt_s, pstate, quad, key, step)
    return task_observation(cfg, est, tgt_pos_w, tgt_vel_w, None, distance_m)
