"""The tracking task behind SB3's ``VecEnv`` (Gymnasium's ``VectorEnv`` and ``Env`` are in
:mod:`stabletracker.envs`, re-exported here). One :class:`~stabletracker.task.TrackingTask`
simulates every agent in one batch; each agent is one sub-environment, so ``num_envs ==
task.num_agents``. The adapter runs the task's own auto-reset (``task.step(auto_reset=True)``)
under ``torch.no_grad`` and converts at the boundary only: numpy float32 observations (N, 16 or
18), actions (N, 4) in [-1, 1].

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
from stable_baselines3.common.vec_env import VecEnv

from stabletracker.envs import ACT_SPACE, StepStats, TaskBacked, TaskStepper, TrackingVectorEnv, obs_space
from stabletracker.task import TrackingTask

__all__ = ["StepStats", "TrackingVecEnv", "TrackingVectorEnv"]


class TrackingVecEnv(TaskBacked, VecEnv):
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
        self._core = TaskStepper(task)
        self._actions: np.ndarray | None = None
        self._pending_seed: int | None = None
        super().__init__(task.num_agents, obs_space(task), ACT_SPACE)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Applied at the next ``reset()`` (SB3's contract since gym 0.26)."""
        if seed is None:  # fresh OS entropy, not the global numpy stream
            seed = int(np.random.default_rng().integers(0, np.iinfo(np.uint32).max))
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
            final = TaskStepper._np(res.final_obs[torch.as_tensor(idx, device=self.task.device)])
            timeout = (res.truncated & ~res.terminated).cpu().numpy()[idx]
            for k, i in enumerate(idx.tolist()):
                infos[i]["terminal_observation"] = final[k]
                infos[i]["TimeLimit.truncated"] = bool(timeout[k])
        rewards = res.reward.detach().cpu().numpy().astype(np.float32)
        return TaskStepper._np(res.obs), rewards, done, infos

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


