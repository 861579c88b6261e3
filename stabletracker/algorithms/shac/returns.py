"""TD(lambda) targets for the critic over one BPTT window."""

from __future__ import annotations

import torch
from torch import Tensor


def td_lambda_targets(rewards: Tensor, next_values: Tensor, cut: Tensor, gamma: float, lam: float) -> Tensor:
    """Lambda-returns G_t for a window of H steps and N agents; all inputs (H, N).

    ``next_values[t]`` is V'(s_{t+1}) of the state reached by step t (before any reset), already
    0 where the step terminated; ``cut[t]`` is true where step t ends an episode (terminated or
    truncated) and at the last step of the window, i.e. where G_{t+1} does not continue it:

        G_t = r_t + gamma * next_values[t]                                      if cut[t]
        G_t = r_t + gamma * ((1 - lam) next_values[t] + lam G_{t+1})            otherwise
    """
    horizon = rewards.shape[0]
    out = []
    g_next = torch.zeros_like(rewards[0])
    for t in range(horizon - 1, -1, -1):
        blended = (1.0 - lam) * next_values[t] + lam * g_next
        g = rewards[t] + gamma * torch.where(cut[t], next_values[t], blended)
        out.append(g)
        g_next = g
    return torch.stack(out[::-1])
