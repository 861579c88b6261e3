"""The tracking task: camera, reward, batched environment."""

from stabletracker.task.camera import CameraConfig, Projection, project, target_in_camera
from stabletracker.task.reward import RewardTerms, RewardWeights, reward_terms
from stabletracker.task.tracking import (
    ACT_DIM,
    OBS_DESIRED_DISTANCE,
    OBS_DIM,
    OBS_TARGET_REL_VEL,
    OBS_TARGET_REL_Z,
    OBS_VEL,
    StepResult,
    TaskConfig,
    TaskState,
    TrackingTask,
)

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
    "project",
    "target_in_camera",
    "reward_terms",
]
