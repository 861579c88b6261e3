"""PPO and SAC baselines via Stable-Baselines3 on the same task, plus the SB3 / Gymnasium adapters.

``train_sb3(algo_name, preset, run_dir, seed, command, overrides, resume)`` is the entry point
(see :mod:`stabletracker.algorithms.sb3.train` for the run folder and resume semantics).
"""

from stabletracker.algorithms.sb3.config import PRESETS, PPOConfig, SACConfig, preset, replace_nested
from stabletracker.algorithms.sb3.train import actor_from_sb3, build_model, make_env, train_sb3
from stabletracker.algorithms.sb3.vec_env import TrackingVecEnv, TrackingVectorEnv

__all__ = ["PRESETS", "PPOConfig", "SACConfig", "TrackingVecEnv", "TrackingVectorEnv", "actor_from_sb3",
           "build_model", "make_env", "preset", "replace_nested", "train_sb3"]
