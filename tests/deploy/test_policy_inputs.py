"""What the fly controller feeds a policy is what its training task fed it: a policy trained at a
fixed distance (no d in its input, the paper's world-frame attitude) gets the task's 16 numbers,
and one trained with d observes the distance the controller was given, in torch and in ONNX."""

from pathlib import Path

import numpy as np
import pytest
import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import save_policy
from stabletracker.deploy.policy import PolicyController, state_row, target_row
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.dynamics import QuadState
from stabletracker.task import ACT_DIM, TaskConfig
from stabletracker.task.observation import observation

VEHICLE = VehicleSample(100.0, 0, np.array([0.4, -0.2, -1.1]), np.array([0.5, 0.1, -0.2]),
                        np.array([0.98, 0.05, -0.1, 0.15]) / np.linalg.norm([0.98, 0.05, -0.1, 0.15]),
                        np.array([0.1, -0.3, 0.2]))  # fmt: skip
TARGET = TargetSample(100.0, 0.0, np.array([3.0, 1.0, -1.5]), np.zeros(3))
TARGET_VEL_NED = np.array([1.0, -0.5, 0.0])


def _policy(tmp_path: Path, cfg: TaskConfig) -> Path:
    torch.manual_seed(4)
    actor = GaussianActor(cfg.obs_dim, ACT_DIM, (16,), action_bias=torch.tensor([-1 / 3, 0, 0, 0]))
    with torch.no_grad():
        actor.net[-1].weight.normal_(0, 0.3)
    path = tmp_path / "p.pt"
    save_policy(path, actor, "shac", (16,), True, cfg)
    return path


def _task_obs(cfg: TaskConfig, distance_m: float) -> torch.Tensor:
    """The training task's observation of the same vehicle and target (ENU rows of the frames)."""
    s = torch.from_numpy(state_row(VEHICLE)).double()
    t = torch.from_numpy(target_row(TARGET, TARGET_VEL_NED)).double()
    quad = QuadState(s[:, 0:3], s[:, 3:7], s[:, 7:10], s[:, 10:13], torch.zeros(1, 4, dtype=torch.float64),
                     torch.zeros(1, 0, 4, dtype=torch.float64), torch.zeros(1, 3), torch.zeros(1, 3))  # fmt: skip
    d = torch.tensor([distance_m], dtype=torch.float64) if cfg.obs_distance else None
    return observation(quad, t[:, :3], t[:, 3:], None, d, cfg.obs_attitude)


@pytest.mark.parametrize("runtime", ["torch", "onnx"])
@pytest.mark.parametrize(
    "cfg", [TaskConfig(), TaskConfig(obs_distance=True, obs_attitude="heading")], ids=["fixed-d", "distance"]
)
def test_the_controller_feeds_the_task_observation(tmp_path: Path, cfg: TaskConfig, runtime: str) -> None:
    ctl = PolicyController(str(_policy(tmp_path, cfg)), runtime=runtime, distance_m=4.5)
    obs, action = ctl.step(VEHICLE, TARGET, TARGET_VEL_NED)
    want = _task_obs(cfg, 4.5)
    assert obs.shape == (cfg.obs_dim,) == (want.shape[1],)
    np.testing.assert_allclose(obs, want[0].float().numpy(), atol=1e-5)
    with torch.no_grad():
        np.testing.assert_allclose(action, ctl.actor(torch.from_numpy(obs)[None])[0].numpy(), atol=1e-5)
