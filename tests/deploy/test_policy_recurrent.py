"""A recurrent (GRU) policy on the export and fly paths: ONNX takes and returns the hidden state
(parity over a sequence), the controller carries it from cycle to cycle as evaluation does, and
restarts it on engage (reset_memory)."""

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from stabletracker.algorithms.common.networks import RecurrentActor
from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
from stabletracker.deploy.policy import PolicyController
from stabletracker.export import _random_obs, export_onnx
from stabletracker.task import ACT_DIM, TaskConfig
from tests.deploy.test_policy_memory import TARGET, _vehicle

CFG = TaskConfig(obs_distance=True, obs_attitude="heading")


def _saved(path: Path, cfg: TaskConfig, hidden: int, memory_dim: int, seed: int) -> RecurrentActor:
    """A recurrent actor whose output depends on its input (the head's weights not near zero), saved."""
    torch.manual_seed(seed)
    actor = RecurrentActor(cfg.obs_dim, ACT_DIM, (hidden,), memory_dim, action_bias=torch.tensor([-1 / 3, 0, 0, 0]))
    with torch.no_grad():
        actor.norm.update(torch.randn(500, cfg.obs_dim) * 2)
        actor.net[-1].weight.normal_(0, 0.3)
    save_policy(path, actor, "shac", (hidden,), True, cfg)
    return actor


@pytest.fixture()
def gru_policy(tmp_path: Path) -> Path:
    _saved(tmp_path / "gru.pt", CFG, 32, 8, seed=3)
    return tmp_path / "gru.pt"


def test_onnx_takes_and_returns_the_hidden_state(gru_policy: Path, tmp_path: Path) -> None:
    assert export_onnx(gru_policy, tmp_path / "g.onnx") <= 1e-5
    session = ort.InferenceSession(str(tmp_path / "g.onnx"))
    assert [i.name for i in session.get_inputs()] == ["obs", "memory"]
    assert [o.name for o in session.get_outputs()] == ["action", "next_memory"]
    actor = LearnedPolicy.load(gru_policy).actor
    memory = actor.initial_memory(5)
    onnx_memory = memory.numpy()
    for k in range(6):  # each fed its own returned state: the sequences must stay together
        obs = _random_obs(5, CFG.obs_dim, seed=10 + k)
        with torch.no_grad():
            ref, memory = actor(obs, memory)
        out, onnx_memory = session.run(None, {"obs": obs.numpy(), "memory": onnx_memory})
        assert np.abs(out - ref.numpy()).max() <= 1e-5 and np.abs(onnx_memory - memory.numpy()).max() <= 1e-5
    assert np.abs(onnx_memory).max() > 0.05  # the state the comparison carried is not zeros


@pytest.mark.parametrize("runtime", ["torch", "onnx"])
def test_the_controller_carries_the_hidden_state_and_restarts_it_on_reset(gru_policy: Path, runtime: str) -> None:
    ctl = PolicyController(str(gru_policy), runtime=runtime)
    assert ctl.memory_dim == 8
    actor = LearnedPolicy.load(gru_policy).actor
    memory = actor.initial_memory(1)
    for k in range(4):  # each cycle's action is the actor's on its observation and the carried state
        obs, action = ctl.step(_vehicle(k), TARGET, np.zeros(3))
        with torch.no_grad():
            ref, memory = actor(torch.from_numpy(obs).reshape(1, -1), memory)
        assert np.abs(action - ref[0].numpy()).max() <= 1e-5
    assert ctl._memory is not None and np.abs(ctl._memory.numpy() - memory.numpy()).max() <= 1e-5
    ctl.reset_memory()  # what the node does on engage
    obs, action = ctl.step(_vehicle(5), TARGET, np.zeros(3))
    with torch.no_grad():
        fresh, _ = actor(torch.from_numpy(obs).reshape(1, -1), actor.initial_memory(1))
        carried, _ = actor(torch.from_numpy(obs).reshape(1, -1), memory)
    assert np.abs(action - fresh[0].numpy()).max() <= 1e-5
    assert np.abs(action - carried[0].numpy()).max() > 1e-4  # the restart is visible in the action


@pytest.mark.parametrize("runtime", ["torch", "onnx"])
def test_history_rows_and_a_hidden_state_together(tmp_path: Path, runtime: str) -> None:
    # Both memories at once: the graph's inputs in order (history, last action, fresh, memory).
    cfg = TaskConfig(obs_distance=True, obs_attitude="heading", obs_history_steps=2)
    actor = _saved(tmp_path / "both.pt", cfg, 16, 5, seed=4)
    ctl = PolicyController(str(tmp_path / "both.pt"), runtime=runtime)
    memory = actor.initial_memory(1)
    for k in range(4):
        obs, action = ctl.step(_vehicle(k), TARGET, np.zeros(3))
        assert obs.shape == (cfg.obs_dim,)
        with torch.no_grad():
            ref, memory = actor(torch.from_numpy(obs).reshape(1, -1), memory)
        assert np.abs(action - ref[0].numpy()).max() <= 1e-5
    assert ctl._history is not None and ctl._history.shape == (1, 2, 10)
