"""A geometric "follower": the classical tracker every learned policy should beat or match.

Position setpoint at distance d from the target along the current horizontal line of sight,
level with the target; target velocity and acceleration as feed-forward; yaw facing the target;
the SO(3) controller of :mod:`stabletracker.baselines.so3` produces CTBR actions for the same
actuation path as the learned policies. It reads the true target state (privileged), as the
paper's baselines do (the target position is assumed known).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import torch
from torch import Tensor

from stabletracker.baselines.so3 import SO3Gains, so3_ctbr
from stabletracker.task import TaskState, TrackingTask


@dataclass(frozen=True)
class FollowerConfig:
    gains: SO3Gains = field(default_factory=SO3Gains)


class FollowerPolicy:
    """``act(task, state, obs) -> (N, 4)`` CTBR action; stateless."""

    name = "follower"
    obs_keys: Mapping[str, Any] = MappingProxyType({})  # reads the true state, not the observation
    batch_block = 1  # not padded: the runs agree alone and batched to round-off (evaluation/rollout.py)

    def __init__(self, cfg: FollowerConfig | None = None) -> None:
        self.cfg = cfg or FollowerConfig()

    def reset(self, task: TrackingTask, state: TaskState) -> None:  # noqa: ARG002 - protocol
        return None

    @torch.no_grad()
    def act(self, task: TrackingTask, state: TaskState, obs: Tensor) -> Tensor:  # noqa: ARG002
        q = state.quad
        tgt = task.target_state(state.time_s)
        rel = tgt.pos_w - q.pos_w
        rel_h = torch.cat((rel[:, :2], torch.zeros_like(rel[:, 2:])), -1)
        los = rel_h / rel_h.norm(dim=-1, keepdim=True).clamp(min=1e-6)
        pos_des = tgt.pos_w - state.distance_m.unsqueeze(-1) * los
        yaw_des = torch.atan2(rel[:, 1], rel[:, 0])
        return so3_ctbr(task.quad, q, pos_des, tgt.vel_w, tgt.acc_w, yaw_des, self.cfg.gains)
