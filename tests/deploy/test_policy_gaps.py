"""The fly controller's remaining promises (deploy/policy.py), each by hand values: its one-line
refusals of a runtime or distance, a distance under 1 m flown, the traced torch graph and the
trace check's 1e-6 tolerance, the ONNX session (one thread, the CPU, no start-up noise, its
model written to a ``stabletracker_fly_`` folder removed as soon as the session has read it), the hover command and
airframe check of a policy trained on another vehicle and gravity, and the cycle graph built
from incomplete observation keys or called without its memory inputs."""

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import save_policy
from stabletracker.deploy.policy import CycleGraph, PolicyController, _trace
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.dynamics import QuadState, SimConfig
from stabletracker.errors import ConfigError
from stabletracker.task import ACT_DIM, TaskConfig
from stabletracker.task.observation import observation

AIRFRAMES = Path(__file__).resolve().parents[2] / "stabletracker" / "configs" / "airframes"
# Hovering at (0, 0, -1) NED (1 m up), level; the target 3 m north, 4 m east at the same height.
VEHICLE = VehicleSample(100.0, 0, np.array([0.0, 0.0, -1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
TARGET = TargetSample(100.0, 0.0, np.array([3.0, 4.0, -1.0]), np.zeros(3))


def _save(path: Path, cfg: TaskConfig) -> str:
    torch.manual_seed(1)
    actor = GaussianActor(cfg.obs_dim, ACT_DIM, (16,), action_bias=torch.tensor([-1 / 3, 0, 0, 0]))
    save_policy(path, actor, "shac", (16,), True, cfg)
    return str(path)


@pytest.fixture(scope="module")
def distance_policy(tmp_path_factory) -> str:
    """A memoryless policy that observes the distance (18 numbers), on the default vehicle."""
    return _save(tmp_path_factory.mktemp("policy") / "d.pt", TaskConfig(obs_distance=True))


# --- the refusals: one line, naming the problem and the limit (checked before any file is read)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"runtime": "tensorflow"}, "runtime must be one of torch, onnx, got 'tensorflow'"),
        ({"distance_m": 0.0}, "distance must be > 0 m and finite, got 0.0"),
        ({"distance_m": -2.0}, "distance must be > 0 m and finite, got -2.0"),
        ({"distance_m": float("inf")}, "distance must be > 0 m and finite, got inf"),
    ],
    ids=["runtime", "zero", "negative", "infinite"],
)
def test_a_bad_runtime_or_distance_is_refused_in_one_line(kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        PolicyController("no-such-policy", **kwargs)
    assert str(exc.value) == message


def test_a_distance_under_one_metre_is_flown_and_observed(distance_policy: str) -> None:
    """Any positive finite distance is valid: 0.5 m is the observed d, the range error 5 - 0.5."""
    obs, _ = PolicyController(distance_policy, distance_m=0.5).step(VEHICLE, TARGET, np.zeros(3))
    assert obs.shape == (18,)
    np.testing.assert_allclose(obs[16:], [0.5, 4.5], atol=1e-6)


# --- the torch runtime: a traced graph, kept where it matches the module to 1e-6


def test_the_torch_runtime_runs_the_traced_graph(distance_policy: str) -> None:
    """docs/deploy.md: ``--runtime torch`` runs the cycle traced (TorchScript), not op by op."""
    ctl = PolicyController(distance_policy)
    assert isinstance(ctl._graph, torch.jit.ScriptModule) and ctl._graph is not ctl.graph


class _Drifting(torch.nn.Module):
    """Adds ``drift`` times its call count: a trace bakes in the count of the tracing call, so on
    the check's call the eager module is off the trace by exactly ``drift``."""

    def __init__(self, drift: float) -> None:
        super().__init__()
        self.drift, self.calls = drift, 0

    def forward(self, x: torch.Tensor):
        self.calls += 1
        return (x + self.calls * self.drift,)


@pytest.mark.parametrize(("drift", "traced"), [(5e-7, True), (2e-6, False), (0.5, False)])
def test_a_trace_is_kept_only_within_1e6_of_the_module(drift: float, traced: bool) -> None:
    module = _Drifting(drift)
    got = _trace(module, (torch.zeros(1, 3),))
    if traced:  # 5e-7 off: within the check's atol of 1e-6, the (faster) trace is kept
        assert isinstance(got, torch.jit.ScriptModule)
    else:  # further off: the eager module itself is kept
        assert got is module


# --- the ONNX runtime's session and its temporary model


def test_the_onnx_session_runs_on_one_cpu_thread_and_starts_quietly(distance_policy: str, capsys) -> None:
    """docs/deploy.md: onnxruntime with one thread; the CPU provider by its exact name (a wrong
    one makes onnxruntime warn and print an "EP Error" block before falling back)."""
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctl = PolicyController(distance_policy, runtime="onnx")
    assert [str(w.message) for w in caught if not issubclass(w.category, ResourceWarning)] == []
    out = capsys.readouterr()
    assert "EP Error" not in out.out + out.err
    options = ctl._session.get_session_options()
    assert (options.intra_op_num_threads, options.inter_op_num_threads) == (1, 1)
    assert ctl._session.get_providers() == ["CPUExecutionProvider"]


def test_the_onnx_model_is_written_to_a_named_temporary_folder_removed_once_loaded(distance_policy: str,
                                                                                   monkeypatch) -> None:
    folders = []
    real = tempfile.TemporaryDirectory

    def spy(*args, **kwargs):
        tmp = real(*args, **kwargs)
        folders.append((Path(tmp.name), kwargs.get("prefix")))
        return tmp

    monkeypatch.setattr(tempfile, "TemporaryDirectory", spy)
    ctl = PolicyController(distance_policy, runtime="onnx")
    monkeypatch.undo()
    onnx_folders = [f for f, prefix in folders if prefix == "stabletracker_fly_"]
    assert len(onnx_folders) == 1
    folder = onnx_folders[0]
    assert folder.parent == Path(tempfile.gettempdir())
    assert not folder.exists()  # gone while the controller lives: the session holds the model
    ctl.reset_memory()
    _, action = ctl.step(VEHICLE, TARGET, np.zeros(3))
    assert np.isfinite(action).all()


# --- a policy trained on another vehicle, under another gravity


def test_a_policy_keeps_its_own_airframe_and_gravity(tmp_path: Path) -> None:
    """A 2.5 kg vehicle (20 N of rotor thrust: it cannot hover on Earth) trained under 3.7 m/s^2,
    its CTBR range 4 g: it is flown (its own gravity is the one checked), and its history begins
    with its own hover command u0 = 2 g / (4 g) - 1 = -0.5 (the default vehicle's is -1/3)."""
    text = (AIRFRAMES / "visfly.yaml").read_text()
    for old, new in (("name: visfly", "name: heavy"), ("mass_kg: 0.46", "mass_kg: 2.5"),
                     ("ctbr_max_acc_g: 3.0", "ctbr_max_acc_g: 4.0")):  # fmt: skip
        assert old in text
        text = text.replace(old, new)
    (tmp_path / "heavy.yaml").write_text(text)
    cfg = TaskConfig(airframe=str(tmp_path / "heavy.yaml"), sim=SimConfig(gravity_mps2=3.7), obs_distance=True,
                     obs_history_steps=2)  # fmt: skip
    ctl = PolicyController(_save(tmp_path / "heavy.pt", cfg))
    assert ctl.thrust_map.gravity_mps2 == 3.7
    obs, _ = ctl.step(VEHICLE, TARGET, np.zeros(3))
    assert obs.shape == (38,)
    rows = obs[18:].reshape(2, 10)
    np.testing.assert_array_equal(rows[:, 6:], [[-0.5, 0.0, 0.0, 0.0]] * 2)


# --- the cycle graph on its own


def _rows() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    state = torch.tensor([[0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.2]])
    target = torch.tensor([[4.0, 3.0, 1.0, 0.0, 1.0, 0.0]])
    return state, target, torch.tensor([3.0])


def _linear(n_in: int) -> torch.nn.Module:
    actor = torch.nn.Linear(n_in, ACT_DIM)
    with torch.no_grad():
        actor.weight.fill_(0.01)
        actor.bias.zero_()
    return actor


def test_a_cycle_graph_without_a_memory_key_has_no_memory() -> None:
    """Observation keys without ``obs_history_steps`` (or ``obs_attitude``): the memoryless
    16-number world-frame input and the action, two outputs, no memory inputs needed."""
    actor = _linear(16)
    graph = CycleGraph({"obs_distance": False}, torch.tensor([-1 / 3, 0, 0, 0]), actor)
    assert graph.history_steps == 0
    state, target, d = _rows()
    out = graph(state, target, d)
    assert len(out) == 2
    quad = QuadState(state[:, 0:3], state[:, 3:7], state[:, 7:10], state[:, 10:13], torch.zeros(1, 4),
                     torch.zeros(1, 0, 4), torch.zeros(1, 3), torch.zeros(1, 3))  # fmt: skip
    want = observation(quad, target[:, :3], target[:, 3:], None, None, "world")
    torch.testing.assert_close(out[0], want)
    # hand values: v_H (yaw 0: v_W), q_W, Omega_B, target relative to the drone, its velocity
    torch.testing.assert_close(out[0][0, 10:16], torch.tensor([4.0, 3.0, 0.0, -0.5, 1.0, 0.0]))
    torch.testing.assert_close(out[1], actor(want))


@pytest.mark.parametrize("missing", ["history", "last_action", "fresh"])
def test_a_memory_graph_refuses_a_cycle_without_one_of_its_memory_inputs(missing: str) -> None:
    graph = CycleGraph({"obs_distance": True, "obs_attitude": "world", "obs_history_steps": 2},
                       torch.tensor([-1 / 3, 0, 0, 0]), _linear(38))  # fmt: skip
    memory = {"history": torch.zeros(1, 2, 10), "last_action": torch.zeros(1, 4), "fresh": torch.ones(1)}
    memory[missing] = None
    with pytest.raises(AssertionError):
        graph(*_rows(), memory["history"], memory["last_action"], memory["fresh"])
