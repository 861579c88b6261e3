"""The tracking task behind the two public vector-env boundaries: SB3's ``VecEnv`` and Gymnasium's
``VectorEnv``. One :class:`~stabletracker.task.TrackingTask` simulates every agent in one batch;
each agent is one sub-environment, so ``num_envs == task.num_agents``. Both adapters run the
task's own auto-reset (``task.step(auto_reset=True)``) under ``torch.no_grad`` and convert at the
boundary only: numpy float32 observations (N, 16), actions (N, 4) in [-1, 1].

Actions are clipped to [-1, 1] here as well: SB3's PPO samples an unbounded Gaussian and clips it
before ``step_async`` (SAC's tanh already lies in the box), so this clip is a no-op for SB3 and the
contract for anyone else. NaN actions are passed on: the task terminates such agents.

Seeding: ``seed(s)`` (SB3) and ``reset(seed=s)`` (Gymnasium) re-seed the task's generator and,
when the task draws random target paths, re-draw them, so one seed fixes the targets, the
starts and the observation noise. An unseeded ``reset()`` continues the generator's stream.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv
from torch import Tensor

from stabletracker.task import ACT_DIM, RewardTerms, StepResult, TaskState, TrackingTask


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


class _TaskStepper:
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

    def step(self, actions: np.ndarray) -> StepResult:
        if self.state is None:
            raise RuntimeError("reset() must be called before step()")
        act = torch.as_tensor(np.asarray(actions, dtype=np.float32).reshape(-1, ACT_DIM),
                              device=self.task.device).to(self.task.dtype).clamp(-1.0, 1.0)
        with torch.no_grad():
            res = self.task.step(self.state, act, auto_reset=True)
        self.state = res.state
        self.stats.add(res)
        return res

    @staticmethod
    def _np(x: torch.Tensor) -> np.ndarray:
        return x.detach().cpu().numpy().astype(np.float32, copy=False)


class _TaskBacked:
    """What both adapters expose of the stepper behind them."""

    _core: _TaskStepper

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


class TrackingVecEnv(_TaskBacked, VecEnv):
    """SB3 ``VecEnv`` over one :class:`TrackingTask`: N = ``task.num_agents`` sub-environments.

    ``step_wait`` returns obs (N, 16) float32 (already reset where done), rewards (N,) float32,
    dones (N,) bool = terminated | truncated, and N info dicts; a done agent's dict holds
    ``terminal_observation`` (its (16,) observation before the reset) and
    ``TimeLimit.truncated`` (True for a time limit or a target re-draw, False for a crash), so
    SB3 bootstraps truncations and not terminations. ``stats`` sums rewards and reward terms
    for logging (see :class:`StepStats`). Every agent shares the task, hence one set of
    attributes: ``get_attr``/``set_attr``/``env_method`` act on the adapter / the task once.
    """

    render_mode = None  # read by VecEnv.__init__ through get_attr

    def __init__(self, task: TrackingTask) -> None:
        self._core = _TaskStepper(task)
        self._actions: np.ndarray | None = None
        self._pending_seed: int | None = None
        super().__init__(task.num_agents, obs_space(task), ACT_SPACE)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Applied at the next ``reset()`` (SB3's contract since gym 0.26)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._pending_seed = int(seed)
        return [self._pending_seed] * self.num_envs

    def reset(self) -> np.ndarray:
        seed, self._pending_seed = self._pending_seed, None
        return self._core.reset(seed)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        res = self._core.step(self._actions)
        self._actions = None
        done = (res.terminated | res.truncated).cpu().numpy()
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        idx = np.flatnonzero(done)
        if idx.size:  # only the few done agents pay for the per-agent dicts
            final = _TaskStepper._np(res.final_obs[torch.as_tensor(idx, device=self.task.device)])
            timeout = (res.truncated & ~res.terminated).cpu().numpy()[idx]
            for k, i in enumerate(idx.tolist()):
                infos[i]["terminal_observation"] = final[k]
                infos[i]["TimeLimit.truncated"] = bool(timeout[k])
        rewards = res.reward.detach().cpu().numpy().astype(np.float32)
        return _TaskStepper._np(res.obs), rewards, done, infos

    def close(self) -> None:
        return None

    def _indices(self, indices: None | int | Iterable[int]) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices: None | int | Iterable[int] = None) -> list[Any]:
        value = getattr(self, attr_name)  # AttributeError if absent, as has_attr expects
        return [value] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: None | int | Iterable[int] = None) -> None:
        if len(self._indices(indices)) != self.num_envs:
            raise ValueError("agents share one task: set_attr applies to all of them or none")
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: None | int | Iterable[int] = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call ``task.<method_name>`` once; the result is repeated for each requested index."""
        result = getattr(self.task, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper],
                       indices: None | int | Iterable[int] = None) -> list[bool]:
        return [False] * len(self._indices(indices))


class TrackingVectorEnv(_TaskBacked, gymnasium.vector.VectorEnv):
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
        self._core = _TaskStepper(task)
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
            final_np = _TaskStepper._np(res.final_obs)
            for i in np.flatnonzero(done).tolist():
                final[i] = final_np[i]
            infos = {"final_obs": final, "_final_obs": done.copy(), "final_info": {},
                     "_final_info": done.copy()}
        rewards = res.reward.detach().cpu().numpy().astype(np.float32)
        return _TaskStepper._np(res.obs), rewards, terminated, truncated, infos
