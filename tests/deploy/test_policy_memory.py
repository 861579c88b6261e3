"""A policy with memory on the fly path: the controller keeps the history as the training task
does, the node restarts it on engage, and ONNX runs the same input (the history is part of it)."""

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
from stabletracker.deploy.node import FlyConfig, FlyNode
from stabletracker.deploy.policy import PolicyController
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.export import _random_obs, export_onnx
from stabletracker.task import ACT_DIM, TaskConfig
from stabletracker.task import history as hist

CFG = TaskConfig(obs_distance=True, obs_attitude="heading", obs_history_steps=3)


@pytest.fixture()
def memory_policy(tmp_path: Path) -> Path:
    torch.manual_seed(2)
    actor = GaussianActor(CFG.obs_dim, ACT_DIM, (32, 32), action_bias=torch.tensor([-1 / 3, 0, 0, 0]))
    with torch.no_grad():
        actor.norm.update(torch.randn(500, CFG.obs_dim) * 2)
        actor.net[-1].weight.normal_(0, 0.3)
    save_policy(tmp_path / "memory.pt", actor, "shac", (32, 32), True, CFG)
    return tmp_path / "memory.pt"


def _vehicle(k: int) -> VehicleSample:
    return VehicleSample(100.0 + 0.03 * k, 30_000 * k, np.array([0.1 * k, 0.0, -1.0]), np.array([0.3 * k, 0.0, 0.0]),
                         np.array([1.0, 0, 0, 0]), np.array([0.0, 0.02 * k, 0.0]))  # fmt: skip


TARGET = TargetSample(100.0, 0.0, np.array([3.0, 0.0, -1.0]), np.zeros(3))


def test_the_controller_builds_the_history_the_task_builds(memory_policy: Path) -> None:
    ctl = PolicyController(str(memory_policy))
    obs, actions = [], []
    for k in range(4):
        o, a = ctl.step(_vehicle(k), TARGET, np.zeros(3))
        obs.append(torch.from_numpy(o).reshape(1, -1))
        actions.append(torch.from_numpy(a).reshape(1, -1))
    assert obs[0].shape == (1, 48)
    # By the task's own functions: begun with hover rows, then (own state now, action before) pushed in.
    history = hist.fresh(obs[0][:, :18], ctl._hover_action, 3)
    for k in range(1, 4):
        history = hist.push(history, obs[k][:, :18], actions[k - 1])
    assert torch.equal(obs[3], hist.with_history(obs[3][:, :18], history))
    with torch.no_grad():  # each action is the actor's on its observation
        assert torch.allclose(torch.cat(actions), ctl.actor(torch.cat(obs)), atol=1e-6)
    ctl.reset_memory()
    again = torch.from_numpy(ctl.step(_vehicle(5), TARGET, np.zeros(3))[0]).reshape(1, -1)
    assert torch.equal(again[:, 18:], hist.fresh(again[:, :18], ctl._hover_action, 3).reshape(1, -1))


def test_the_node_restarts_the_memory_on_engage(memory_policy: Path) -> None:
    ctl = PolicyController(str(memory_policy))
    resets = []
    reset = ctl.reset_memory
    ctl.reset_memory = lambda: (resets.append(True), reset())[1]  # type: ignore[method-assign]

    class Link:
        def poll(self, timeout_s):
            return []

        def send_rates(self, *a):
            pass

        def command(self, name):
            pass

    clock = [100.0]
    node = FlyNode(ctl, Link(), FlyConfig(prestream_s=0.05, offboard=True), clock=lambda: clock[0], say=lambda s: None)
    node.handle(TargetSample(clock[0], 0.0, np.array([3.0, 0.0, -1.0]), np.zeros(3)))
    for k in range(4):
        node.handle(VehicleSample(clock[0], 30_000 * k, np.array([0.0, 0.0, -1.0]), np.zeros(3),
                                  np.array([1.0, 0, 0, 0]), np.zeros(3)))  # fmt: skip
        clock[0] += 0.03
    assert node.phase == "flying" and resets == [True]
    # One cycle after the engage: the history was begun afresh (hover rows), not carried on.
    assert ctl._history is not None and torch.equal(ctl._history[:, 1:, 6:], ctl._hover_action.expand(1, 2, 4))


def test_onnx_matches_torch_for_a_policy_with_memory(memory_policy: Path, tmp_path: Path) -> None:
    assert export_onnx(memory_policy, tmp_path / "m.onnx") <= 1e-5
    obs = _random_obs(37, CFG.obs_dim, seed=4)
    out = ort.InferenceSession(str(tmp_path / "m.onnx")).run(None, {"obs": obs.numpy()})[0]
    with torch.no_grad():
        ref = LearnedPolicy.load(memory_policy).actor(obs).numpy()
    assert np.abs(out - ref).max() <= 1e-5
    onnx_ctl = PolicyController(str(memory_policy), runtime="onnx")
    torch_ctl = PolicyController(str(memory_policy))
    for k in range(3):
        (o1, a1), (o2, a2) = (c.step(_vehicle(k), TARGET, np.zeros(3)) for c in (onnx_ctl, torch_ctl))
        assert np.abs(o1 - o2).max() <= 1e-5 and np.abs(a1 - a2).max() <= 1e-5


def test_a_trimmed_policy_with_memory_leaves_its_history_untouched(memory_policy: Path) -> None:
    actor = LearnedPolicy.load(memory_policy).actor
    obs = _random_obs(10, CFG.obs_dim, seed=7) * 0.3
    obs[:, 16] = 3.0
    actor.set_trim([3.0], [0.2])
    trimmed = actor._trimmed(obs)
    assert torch.equal(trimmed[:, 18:], obs[:, 18:]) and not torch.equal(trimmed[:, 17], obs[:, 17])
    assert torch.allclose(trimmed[:, 12], obs[:, 12] - 0.2)
