"""The Gymnasium environments: registered ids, and the peers' own checkers pass as they are."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import stabletracker  # noqa: F401 - registers the id
from stabletracker import ENV_ID
from stabletracker.envs import TrackingEnv

SHORT = {"episode_steps": 20}  # a short time limit, so that episodes end inside the test


def test_gymnasium_and_sb3_checkers_pass() -> None:
    env = gymnasium.make(ENV_ID, task=SHORT)
    with warnings.catch_warnings():
        # Unbounded observations (positions, velocities) are what the Box says; both checkers
        # only advise normalising them, which the algorithms here do.
        warnings.filterwarnings("ignore", message=".*(unbounded|infinit|lower and upper|normaliz).*")
        gymnasium_check_env(env.unwrapped)
        sb3_check_env(TrackingEnv(task=SHORT), warn=True)


def test_make_steps_random_actions_until_the_time_limit() -> None:
    env = gymnasium.make(ENV_ID, task=SHORT)
    obs, info = env.reset(seed=3)
    assert obs.shape == (18,) and obs.dtype == np.float32 and info == {}
    assert obs[16] >= 1.0 and obs[16] <= 6.0  # the desired distance, drawn from the recipe's 1-6 m
    steps, truncated, terminated = 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and isinstance(reward, float)
        assert reward == pytest.approx(sum(info["terms"].values()), abs=1e-5)
        steps += 1
    assert truncated and not terminated and steps == 20
    # The same seed gives the same start; another seed another one.
    again, _ = env.reset(seed=3)
    first, _ = gymnasium.make(ENV_ID, task=SHORT).reset(seed=3)
    other, _ = env.reset(seed=4)
    assert np.array_equal(again, first) and not np.array_equal(again, other)


def test_make_vec_batches_agents_with_same_step_autoreset() -> None:
    envs = gymnasium.make_vec(ENV_ID, num_envs=4, task=SHORT)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 18) and envs.num_envs == 4
    for _ in range(20):
        obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    assert rewards.shape == (4,) and truncated.all()  # every agent hit the time limit together
    assert all(o is not None for o in infos["final_obs"])


def test_a_paper_task_and_bad_layouts() -> None:
    from stabletracker.task import TaskConfig

    env = TrackingEnv(task=TaskConfig(num_scenes=1, agents_per_scene=1))  # the paper's 16 numbers
    assert env.observation_space.shape == (16,)
    with pytest.raises(ValueError, match="one agent"):
        TrackingEnv(task=TaskConfig(num_scenes=2, agents_per_scene=1))


def test_the_readme_quick_start_runs_as_written() -> None:
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("### From your own code (Gymnasium)", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README quick-start", "exec"), scope)  # noqa: S102 - our own README
    assert scope["model"].num_timesteps >= 512 and scope["envs"].num_envs == 64
