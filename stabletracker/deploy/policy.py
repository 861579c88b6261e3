"""A shipped policy as a single-observation controller: the observation exactly as in training,
built from MAVLink-frame samples, and the action from torch or onnxruntime.

One control cycle is one pre-built graph (:class:`CycleGraph`, docs/deploy.md "Per-cycle cost"):
from a 13-number vehicle state and a 6-number target, the training task's own
:func:`~stabletracker.task.observation.observation` and history functions, then the actor.
``torch`` runs it traced (TorchScript: no Python per tensor op), ``onnx`` in onnxruntime. Run
eagerly op by op, the ~130 small tensor ops of the observation cost more than the actor itself.
"""

from __future__ import annotations

import dataclasses
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from stabletracker.deploy.frames import frd_flu, ned_enu, quat_ned_enu, rotate_wxyz
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.deploy.thrust import ThrustMap
from stabletracker.dynamics import Airframe, Quadrotor, QuadState
from stabletracker.errors import ConfigError
from stabletracker.evaluation.policies import load_policy, task_config_for
from stabletracker.task import TaskConfig
from stabletracker.task import history as hist
from stabletracker.task.observation import observation

RUNTIMES = ("torch", "onnx")
STATE_DIM = 13  # [p_W (3, m), q_W (4, wxyz), v_W (3, m/s), Omega_B (3, rad/s)] in our frames (ENU / FLU)
TARGET_DIM = 6  # [p^t_W (3, m), v^t_W (3, m/s)], ENU


def state_row(vehicle: VehicleSample) -> np.ndarray:
    """(1, 13) float32 vehicle state in our frames of a MAVLink-frame vehicle sample."""
    vel_ned = vehicle.vel_ned_mps
    if vehicle.vel_in_body:  # ODOMETRY from PX4: velocity in the body (child) frame, FRD
        vel_ned = rotate_wxyz(vehicle.quat_ned_frd, vel_ned)
    parts = (ned_enu(vehicle.pos_ned_m), quat_ned_enu(vehicle.quat_ned_frd), ned_enu(vel_ned),
             frd_flu(vehicle.omega_frd_radps))  # fmt: skip
    return np.concatenate(parts).astype(np.float32).reshape(1, STATE_DIM)


def target_row(target: TargetSample, target_vel_ned_mps: np.ndarray) -> np.ndarray:
    """(1, 6) float32 target position and velocity in ENU."""
    row = np.concatenate((ned_enu(target.pos_ned_m), ned_enu(target_vel_ned_mps)))
    return row.astype(np.float32).reshape(1, TARGET_DIM)


class CycleGraph(torch.nn.Module):
    """One vehicle's observation and the actor's action, as one module (traceable, ONNX-exportable).

    Inputs: ``state`` (1, 13), ``target`` (1, 6), ``distance`` (1,) m; for a policy with a
    history also ``history`` (1, k, 10), ``last_action`` (1, 4) and ``fresh`` (1,) (> 0: begin the
    history from this state, as a reset in training does); for a recurrent actor ``memory``
    (1, memory_dim), its hidden state (zeros: begun afresh). Outputs the observation (1, obs_dim),
    the deterministic action (1, 4) and then the next cycle's inputs: the history the observation
    carries, the actor's next memory (each where the policy has it)."""

    def __init__(self, obs_keys: dict, hover_action: Tensor, actor: torch.nn.Module) -> None:
        super().__init__()
        self.use_distance = bool(obs_keys.get("obs_distance"))
        self.attitude = obs_keys.get("obs_attitude", "world")
        self.history_steps = int(obs_keys.get("obs_history_steps", 0))
        self.memory_dim = int(getattr(actor, "memory_dim", 0))
        self.register_buffer("hover_action", hover_action.reshape(1, -1).float())
        self.actor = actor

    def forward(self, state: Tensor, target: Tensor, distance: Tensor, *carried_in: Tensor):
        # ``carried_in``: history, last_action, fresh (with a history), then memory (with one);
        # positional, so that a trace and an ONNX graph take exactly the inputs the policy has.
        history, last_action, fresh = carried_in[:3] if self.history_steps else (None, None, None)
        memory = carried_in[-1] if self.memory_dim else None
        zeros3 = torch.zeros(1, 3)  # rotor thrusts, command queue and drag: the observation never reads them
        quad = QuadState(state[:, 0:3], state[:, 3:7], state[:, 7:10], state[:, 10:13], torch.zeros(1, 4),
                         torch.zeros(1, 0, 4), zeros3, zeros3)  # fmt: skip
        obs = observation(quad, target[:, :3], target[:, 3:], None, distance if self.use_distance else None,
                          self.attitude)  # fmt: skip
        carried: tuple[Tensor, ...] = ()
        if self.history_steps:
            assert history is not None and last_action is not None and fresh is not None
            begun = hist.fresh(obs, self.hover_action, self.history_steps)
            history = torch.where(fresh.reshape(1, 1, 1) > 0, begun, hist.push(history, obs, last_action))
            obs = hist.with_history(obs, history)
            carried = (history,)
        if not self.memory_dim:
            return (obs, self.actor(obs), *carried)
        assert memory is not None
        action, memory = self.actor(obs, memory)
        return (obs, action, *carried, memory)


def _trace(module: torch.nn.Module, example: tuple[Tensor, ...]) -> torch.nn.Module:
    """``module`` traced on ``example`` (and frozen: its weights become constants) and checked
    against itself there; the eager module where tracing fails (a torch without TorchScript)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # TorchScript's deprecation and constant-branch notices
            traced = torch.jit.freeze(torch.jit.trace(module, example, check_trace=False).eval())
    except Exception:  # noqa: BLE001 - any failure to trace keeps the (slower, same) eager path
        return module
    for _ in range(2):  # TorchScript optimises a graph on its first calls (~15 ms here): not in flight
        traced(*example)
    pairs = zip(module(*example), traced(*example), strict=True)
    return traced if all(torch.allclose(a, b, atol=1e-6) for a, b in pairs) else module


class PolicyController:
    """A trained policy file, run one observation at a time. ``task`` is the evaluation task of
    the policy (its airframe, simulator timing, camera and observation keys)."""

    def __init__(self, name: str, runtime: str = "torch", distance_m: float = 3.0,
                 hover_throttle: float | None = None) -> None:  # fmt: skip
        if runtime not in RUNTIMES:
            raise ConfigError(f"runtime must be one of {', '.join(RUNTIMES)}, got '{runtime}'")
        if not 0 < distance_m < float("inf"):
            raise ConfigError(f"distance must be > 0 m and finite, got {distance_m}")
        policy = load_policy(name)
        if not hasattr(policy, "actor"):
            raise ConfigError(f"'{name}' is not a trained policy file (fly runs a learned actor)")
        self.obs_keys = dict(policy.obs_keys)
        self.task: TaskConfig = dataclasses.replace(task_config_for([name], [policy]), **self.obs_keys)
        self.ctrl_dt_s = self.task.sim.ctrl_dt_s
        airframe = Airframe.builtin(self.task.airframe)
        self.thrust_map = ThrustMap.for_airframe(airframe, self.task.sim.gravity_mps2, hover_throttle)
        self.actor = policy.actor.eval()
        self._hover_action = Quadrotor(airframe, self.task.sim).hover_action
        self.graph = CycleGraph(self.obs_keys, self._hover_action, self.actor).eval()  # the eager module
        # The policy's memory (task/history.py), kept exactly as the training task keeps it.
        self.history_steps = self.graph.history_steps
        self._history: Tensor | None = None
        self._last_action: Tensor | None = None
        self.memory_dim = self.graph.memory_dim  # a recurrent actor's hidden state, kept between cycles
        self._memory: Tensor | None = None
        self._distance = np.array([distance_m], dtype=np.float32)
        self.runtime = runtime
        example = self._graph_inputs(np.zeros((1, STATE_DIM), np.float32), np.zeros((1, TARGET_DIM), np.float32))
        example["state"][0, 3] = 1.0  # a unit quaternion
        if runtime == "onnx":
            self._session = self._onnx_session(self.graph, example)
        else:
            with torch.inference_mode():
                self._graph = _trace(self.graph, tuple(torch.from_numpy(v) for v in example.values()))

    def _graph_inputs(self, state: np.ndarray, target: np.ndarray) -> dict[str, np.ndarray]:
        feed = {"state": state, "target": target, "distance": self._distance}
        if self.history_steps:
            fresh = self._history is None or self._last_action is None
            k = self.history_steps
            feed["history"] = np.zeros((1, k, hist.ROW_DIM), np.float32) if fresh else self._history.numpy()
            feed["last_action"] = np.zeros((1, 4), np.float32) if fresh else self._last_action.numpy()
            feed["fresh"] = np.array([1.0 if fresh else 0.0], np.float32)
        if self.memory_dim:  # the actor's hidden state: zeros to begin (as every reset in training)
            start = self._memory is None
            feed["memory"] = np.zeros((1, self.memory_dim), np.float32) if start else self._memory.numpy()
        return feed

    def _onnx_session(self, graph: CycleGraph, example: dict[str, np.ndarray]):
        """The cycle graph exported to ONNX (checked against torch by the export), one thread.
        The file is written to a temporary folder that is removed as soon as the session has
        read it (the session holds the model in memory): nothing is left behind, even by a
        process that is killed."""
        import onnxruntime as ort

        from stabletracker.export import export_module

        outputs = ["obs", "action", *(["next_history"] if self.history_steps else []),
                   *(["next_memory"] if self.memory_dim else [])]  # fmt: skip
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        with tempfile.TemporaryDirectory(prefix="stabletracker_fly_") as folder:
            path = Path(folder) / "cycle.onnx"
            self._onnx_inputs = export_module(graph, example, outputs, path)  # what each cycle may feed
            return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def step(self, vehicle: VehicleSample, target: TargetSample, target_vel_ned_mps: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """(obs (obs_dim,), action (4,)) float32 of one cycle: the observation is
        :func:`stabletracker.task.observation.observation` without noise and, for a policy with
        memory, its history (task/history.py: begun afresh on the first call after
        :meth:`reset_memory`, then the last action and this own state pushed in); the action is
        the deterministic one, remembered as the history's next row. Call it once per cycle."""
        feed = self._graph_inputs(state_row(vehicle), target_row(target, target_vel_ned_mps))
        if self.runtime == "onnx":
            feed = {k: v for k, v in feed.items() if k in self._onnx_inputs}
            out = [torch.from_numpy(x) for x in self._session.run(None, feed)]
        else:
            with torch.inference_mode():
                out = list(self._graph(*(torch.from_numpy(v) for v in feed.values())))
        if self.history_steps:
            self._history, self._last_action = out[2], out[1]
        if self.memory_dim:
            self._memory = out[-1]
        return out[0][0].numpy(), out[1][0].numpy()

    def reset_memory(self) -> None:
        """Forget the history and the actor's hidden state: the next observation begins them as a
        reset in training does (on engage: what happened before the policy flew is not its own past)."""
        self._history, self._last_action, self._memory = None, None, None
