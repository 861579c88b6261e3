"""The tracking task as Gymnasium environments, so that any RL library can drive it.

* ``stabletracker/Tracking-v0`` (:class:`TrackingEnv`): one agent, ``gymnasium.make``; the episode
  ends on a crash (terminated) or the time limit / a target re-draw (truncated), then ``reset()``.
* ``gymnasium.make_vec("stabletracker/Tracking-v0", num_envs=N)`` (:class:`TrackingVectorEnv`): N
  agents simulated as one batch, same-step autoreset.

Both take ``task=`` a :class:`~stabletracker.task.TaskConfig`, or a dict of overrides of the default
task, which is the quick SHAC recipe's (the desired distance drawn from 1-6 m and observed: 18
numbers). The ids are registered when :mod:`stabletracker` is imported with Gymnasium installed;
``gymnasium.make("stabletracker:stabletracker/Tracking-v0")`` imports it for you.
Observations are float32 (obs_dim,), actions float32 (4,) normalised CTBR in [-1, 1] (clipped).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from torch import Tensor

from stabletracker import ENV_ID
from stabletracker.config import replace_nested
from stabletracker.task import ACT_DIM, RewardTerms, StepResult, TaskConfig, TaskState, TrackingTask
from stabletracker.task.presets import quick_task

__all__ = ["ACT_SPACE", "ENV_ID", "StepStats", "TrackingEnv", "TrackingVectorEnv", "default_task", "make_vector_env",
           "obs_space"]


def obs_space(task: TrackingTask) -> spaces.Box:
    """One agent's observation space (16 numbers, or 18 with the desired distance)."""
    return spaces.Box(-np.inf, np.inf, (task.cfg.obs_dim,), np.float32)


ACT_SPACE = spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)


class StepStats:
    """Sums of per-agent-step rewards, reward terms and episode ends since the last :meth:`pop`,
    kept as tensors on the task's device so that logging costs no host sync per step."""

    def __init__(self) -> None:
        self._sums: Tensor | None = None  # (2 + terms,) float64: reward, episode ends, terms
        self._agent_steps = 0

    def add(self, res: StepResult) -> None:
        parts = [res.reward.detach().double().sum(), (res.terminated | res.truncated).double().sum()]
        parts += [t.detach().double().sum() for t in res.terms]
        sums = torch.stack(parts)
        self._sums = sums if self._sums is None else self._sums + sums
        self._agent_steps += res.reward.shape[0]

    def pop(self) -> dict[str, float]:
        """Mean reward and terms per agent-step, episode ends; ``{}`` if nothing was stepped."""
        if self._sums is None:
            return {}
        n, (reward, ends, *terms) = self._agent_steps, self._sums.tolist()
        self._sums, self._agent_steps = None, 0
        out = {"reward/mean_per_step": reward / n, "charts/episode_ends": ends}
        out.update({f"reward/{k}": v / n for k, v in zip(RewardTerms._fields, terms, strict=True)})
        return out


class TaskStepper:
    """The shared core: current task state, numpy <-> torch conversion, clipping, statistics."""

    def __init__(self, task: TrackingTask) -> None:
        self.task = task
        self.state: TaskState | None = None
        self.stats = StepStats()

    def reset(self, seed: int | None) -> np.ndarray:
        if seed is not None:
            self.task.reseed(seed)
        with torch.no_grad():
            self.state, obs = self.task.reset()
        return self._np(obs)

    def step(self, actions: np.ndarray, auto_reset: bool = True) -> StepResult:
        if self.state is None:
            raise RuntimeError("reset() must be called before step()")
        act = torch.as_tensor(np.asarray(actions, dtype=np.float32).reshape(-1, ACT_DIM),
                              device=self.task.device).to(self.task.dtype).clamp(-1.0, 1.0)
        with torch.no_grad():
            res = self.task.step(self.state, act, auto_reset=auto_reset)
        self.state = res.state
        self.stats.add(res)
        return res

    @staticmethod
    def _np(x: torch.Tensor) -> np.ndarray:
        return x.detach().cpu().numpy().astype(np.float32, copy=False)


class TaskBacked:
    """What both adapters expose of the stepper behind them."""

    _core: TaskStepper

    @property
    def task(self) -> TrackingTask:
        return self._core.task

    @property
    def state(self) -> TaskState | None:
        """The task state behind the last observation; assignable (e.g. chosen starts, tests)."""
        return self._core.state

    @state.setter
    def state(self, value: TaskState) -> None:
        self._core.state = value

    @property
    def stats(self) -> StepStats:
        return self._core.stats


def default_task(num_agents: int = 1, task: TaskConfig | dict[str, Any] | None = None) -> TaskConfig:
    """The environments' task: ``task`` if a TaskConfig, else the quick SHAC recipe's task with
    the overrides in ``task`` (nested dict), laid out as ``num_agents`` scenes of one agent."""
    if isinstance(task, TaskConfig):
        return task
    cfg = dataclasses.replace(quick_task(), num_scenes=num_agents, agents_per_scene=1)
    return replace_nested(cfg, task) if task else cfg


class TrackingEnv(TaskBacked, gymnasium.Env):
    """One agent of the tracking task as a ``gymnasium.Env`` (``gymnasium.make(ENV_ID)``).

    ``reset(seed=s)`` re-seeds the task (a new random target path, start and noise stream);
    ``step`` returns (obs (obs_dim,) float32, reward float, terminated, truncated, info) with
    ``info["terms"]`` the weighted reward terms. After an episode ends, call ``reset()``.
    """

    metadata = {"render_modes": []}

    def __init__(self, task: TaskConfig | dict[str, Any] | None = None, device: str = "cpu") -> None:
        cfg = default_task(1, task)
        if cfg.num_agents != 1:
            raise ValueError(f"TrackingEnv is one agent; the task has {cfg.num_agents} (use make_vec)")
        self._core = TaskStepper(TrackingTask(cfg, device=device))
        self.observation_space = obs_space(self._core.task)
        self.action_space = ACT_SPACE

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ValueError(f"reset options are not supported, got {sorted(options)}")
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
        return self._core.reset(seed)[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        res = self._core.step(action, auto_reset=False)
        terms = {k: float(v[0]) for k, v in zip(RewardTerms._fields, res.terms, strict=True)}
        return (TaskStepper._np(res.obs)[0], float(res.reward[0]), bool(res.terminated[0]),
                bool(res.truncated[0]), {"terms": terms})


def make_vector_env(num_envs: int = 8, task: TaskConfig | dict[str, Any] | None = None, device: str = "cpu",
                    **_: Any) -> TrackingVectorEnv:
    """``gymnasium.make_vec``'s entry point: ``num_envs`` agents in one batched task."""
    return TrackingVectorEnv(TrackingTask(default_task(num_envs, task), device=device))


class TrackingVectorEnv(TaskBacked, gymnasium.vector.VectorEnv):
    """Gymnasium 1.x ``VectorEnv`` over one :class:`TrackingTask`, **same-step** autoreset.

    Gymnasium's default is next-step autoreset (an extra no-op step after each episode end);
    the task resets inside its step, so this adapter declares ``AutoresetMode.SAME_STEP`` in
    ``metadata["autoreset_mode"]``: the returned obs of a done agent is already its new episode's
    first observation, and ``infos["final_obs"]`` (object array (N,), None where not done) with
    mask ``infos["_final_obs"]`` holds the observation that ended the episode; ``final_info`` /
    ``_final_info`` follow Gymnasium's layout (empty per-agent dicts). Rewards are float32.
    """

    def __init__(self, task: TrackingTask) -> None:
        self.metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}
        self._core = TaskStepper(task)
        self.num_envs = task.num_agents
        self.single_observation_space = obs_space(task)
        self.single_action_space = ACT_SPACE
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(ACT_SPACE, self.num_envs)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ValueError(f"reset options are not supported, got {sorted(options)}")
        if seed is not None:  # also seeds np_random / action_space sampling, as Gymnasium's envs do
            super().reset(seed=seed)
            self.action_space.seed(seed)
        return self._core.reset(seed), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                 dict[str, Any]]:
        res = self._core.step(actions)
        terminated = res.terminated.cpu().numpy()
        truncated = res.truncated.cpu().numpy()
        done = terminated | truncated
        infos: dict[str, Any] = {}
        if done.any():
            final = np.full(self.num_envs, None, dtype=object)
            final_np = TaskStepper._np(res.final_obs)
            for i in np.flatnonzero(done).tolist():
                final[i] = final_np[i]
            infos = {"final_obs": final, "_final_obs": done.copy(), "final_info": {},
                     "_final_info": done.copy()}
        rewards = res.reward.detach().cpu().numpy().astype(np.float32)
        return TaskStepper._np(res.obs), rewards, terminated, truncated, infos

