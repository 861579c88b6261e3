"""The policy's memory: its last k commands and what it saw of its own motion, in the observation.

A memoryless policy cannot tell a late or weak vehicle from a nominal one: the same observation
follows from different pasts. With ``TaskConfig.obs_history_steps = k`` the observation carries,
after the current numbers, k rows of the recent past, newest first; row j (0-based) holds

    [v_H (3, m/s), Omega_B (3, rad/s)] as observed at step t - j,  a_{t-1-j} (4, normalised CTBR)

i.e. the own-state part of the observation j steps ago and the command the policy sent just
before it. From how its rates and velocity answered its commands, the policy can infer the delay,
the motor lag and the thrust per command it actually flies with (row 0's own state repeats the
current one, so that every row is one (state, command) pair).

The history lives in :class:`~stabletracker.task.state.TaskState` (``history`` (N, k, 10)),
is rebuilt from the observation by the pure :func:`push`, and restarts with :func:`fresh` at
every reset (the own state then, the hover command). ``stabletracker fly`` keeps the same record
with the same two functions (deploy/policy.py), so the flown input is the trained one.
"""

from __future__ import annotations

import torch
from torch import Tensor

OWN_SLICES = ((0, 3), (7, 10))  # v_H and Omega_B in the observation (tracking.py's layout)
ROW_DIM = 10  # 6 own-state numbers + 4 action numbers
MAX_HISTORY_STEPS = 16


def own_state(obs: Tensor) -> Tensor:
    """(N, 6) the own-state part of observations ``obs`` (N, obs_dim): v_H, Omega_B."""
    return torch.cat([obs[:, a:b] for a, b in OWN_SLICES], dim=-1)


def fresh(obs: Tensor, hover_action: Tensor, steps: int) -> Tensor:
    """(N, steps, 10) history of agents that start now: every row the current own state and the
    hover command (what a drone at rest has been doing). A start depends on no command, so a
    fresh history carries no gradient to one, detached or not."""
    row = torch.cat((own_state(obs), hover_action.to(obs.dtype).expand(obs.shape[0], -1)), dim=-1)
    return row.unsqueeze(1).expand(-1, steps, -1).clone()


def push(history: Tensor, obs: Tensor, action: Tensor, detached: bool = False) -> Tensor:
    """(N, k, 10) history after a step: the new row (own state of the new ``obs``, the ``action``
    just sent) in front, the oldest row dropped (out of place: differentiable, unless ``detached``:
    then the row holds values only and BPTT does not run back through the history)."""
    if detached:
        obs, action = obs.detach(), action.detach()
    row = torch.cat((own_state(obs), action.to(obs.dtype)), dim=-1).unsqueeze(1)
    return torch.cat((row, history[:, :-1]), dim=1)


def with_history(obs: Tensor, history: Tensor | None) -> Tensor:
    """(N, obs_dim + 10 k) the observation with the history appended (None: unchanged)."""
    if history is None:
        return obs
    return torch.cat((obs, history.reshape(history.shape[0], -1)), dim=-1)
