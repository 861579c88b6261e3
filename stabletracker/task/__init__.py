"""The tracking task: camera, reward, batched environment."""

from stabletracker.task.camera import CameraConfig, Projection, project, target_in_camera
from stabletracker.task.reward import RewardTerms, RewardWeights, reward_terms
from stabletracker.task.tracking import (
    ACT_DIM,
    OBS_DIM,
    StepResult,
    TaskConfig,
    TaskState,
    TrackingTask,
)

__all__ = [
    "ACT_DIM",
    "OBS_DIM",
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
