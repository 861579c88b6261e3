"""Target prediction for the planner: constant velocity over a short horizon.

Elastic Tracker searches target motion primitives; in open space (no obstacles, as in our
evaluation) that search reduces to constant-velocity extrapolation, which is what we use.
"""

from __future__ import annotations

import torch
from torch import Tensor


def num_samples(horizon_s: float, dt_s: float) -> int:
    """Samples at t = 0, dt, ..., horizon (both ends included): 3.0 s / 0.2 s -> 16."""
    return int(round(horizon_s / dt_s)) + 1


def predict_constant_velocity(pos_w: Tensor, vel_w: Tensor, horizon_s: float = 3.0,
                              dt_s: float = 0.2) -> Tensor:
    """Predicted target positions (N, K, 3), m, world, at t = k dt_s for k = 0..K-1.

    Args:
        pos_w: (N, 3) current target position, m.
        vel_w: (N, 3) current target velocity, m/s (held constant, vertical included).
    """
    k = num_samples(horizon_s, dt_s)
    t = torch.arange(k, dtype=pos_w.dtype, device=pos_w.device) * dt_s
    return pos_w.unsqueeze(1) + t.view(1, k, 1) * vel_w.unsqueeze(1)
