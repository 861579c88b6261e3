"""The task's state record and a step's result (NamedTuples: a step maps one state to the next)."""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor

from stabletracker.dynamics import QuadState
from stabletracker.task import perception as perc
from stabletracker.task.perception import PerceptionState
from stabletracker.task.randomisation import AgentWorld
from stabletracker.task.reward import RewardTerms


class TaskState(NamedTuple):
    quad: QuadState  # N agents
    time_s: Tensor  # (S,) scene clocks, s
    prev_action: Tensor  # (N, 4) last action (for the action-change penalty)
    episode_step: Tensor  # (N,) long, control steps since the agent's reset
    distance_m: Tensor  # (N,) desired distance d of each agent, m
    # Observation noise is a pure function of (noise_key, noise_step) per agent (task/noise.py):
    # a run draws the same noise alone or in any batch, and a step mutates no generator for it.
    noise_key: Tensor  # (N,) int64, the agent's stream
    noise_step: Tensor  # (N,) int64, control steps since the stream started (not reset with episodes)
    # Control steps since the random targets were last re-drawn (redraw_every_steps): in the state,
    # not the task, so that a resumed or copied state re-draws when the original would. A Python
    # int, not a tensor: only the step's Python branch reads it (no device sync per step).
    redraw_step: int
    # The sensor's frames in flight and the target filter (realistic perception only, else None).
    perception: PerceptionState | None = None
    # Each agent's drawn vehicle and wind (TaskConfig.randomisation active, else None).
    world: AgentWorld | None = None
    # (N, k, 10) the policy's recent commands and own-state observations (obs_history_steps > 0).
    history: Tensor | None = None


class StepResult(NamedTuple):
    state: TaskState
    obs: Tensor  # (N, obs_dim) observation of the (possibly reset) next state
    reward: Tensor  # (N,)
    terms: RewardTerms
    terminated: Tensor  # (N,) bool
    truncated: Tensor  # (N,) bool
    final_obs: Tensor  # (N, obs_dim) observation before the reset (== obs where not done)
    # Realistic perception only: what the drone believed after the step, before any reset
    # (the delivered frame, the estimate and its covariance; evaluation records them).
    perceived: perc.Perceived | None = None
    # The next state before any reset (what ``final_obs`` observes; the asymmetric critic reads it).
    final_state: TaskState | None = None

