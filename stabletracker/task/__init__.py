"""The tracking task: config, state, observation, starts, reward, camera, perception, and the batched environment."""

from stabletracker.task.camera import CameraConfig, Projection, project, target_in_camera
from stabletracker.task.config import (
    ACT_DIM,
    OBS_DESIRED_DISTANCE,
    OBS_DIM,
    OBS_TARGET_REL_VEL,
    OBS_TARGET_REL_Z,
    OBS_VEL,
    TaskConfig,
)
from stabletracker.task.observation import observation
from stabletracker.task.reward import RewardTerms, RewardWeights, reward_terms
from stabletracker.task.state import StepResult, TaskState
from stabletracker.task.tracking import TrackingTask

__all__ = [
    "ACT_DIM",
    "OBS_DESIRED_DISTANCE",
    "OBS_DIM",
    "OBS_TARGET_REL_VEL",
    "OBS_TARGET_REL_Z",
    "OBS_VEL",
    "CameraConfig",
    "Projection",
    "RewardTerms",
    "RewardWeights",
    "StepResult",
    "TaskConfig",
    "TaskState",
    "TrackingTask",
    "observation",
    "project",
    "target_in_camera",
    "reward_terms",
]
