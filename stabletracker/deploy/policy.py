"""A shipped policy as a single-observation controller: the observation exactly as in training,
built from MAVLink-frame samples, and the action from torch or onnxruntime."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import torch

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


def quad_state_enu(vehicle: VehicleSample) -> QuadState:
    """(1-agent) float32 QuadState in our frames of a MAVLink-frame vehicle sample. Only the
    fields the observation reads carry values (rotor thrusts, command queue and drag are zero)."""
    vel_ned = vehicle.vel_ned_mps
    if vehicle.vel_in_body:  # ODOMETRY from PX4: velocity in the body (child) frame, FRD
        vel_ned = rotate_wxyz(vehicle.quat_ned_frd, vel_ned)

    def row(v: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(v, dtype=np.float32)).reshape(1, -1)

    zeros3 = torch.zeros(1, 3)
    return QuadState(
        row(ned_enu(vehicle.pos_ned_m)), row(quat_ned_enu(vehicle.quat_ned_frd)), row(ned_enu(vel_ned)),
        row(frd_flu(vehicle.omega_frd_radps)), torch.zeros(1, 4), torch.zeros(1, 0, 4), zeros3, zeros3,
    )  # fmt: skip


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
        self.distance_m = torch.tensor([distance_m], dtype=torch.float32)
        airframe = Airframe.builtin(self.task.airframe)
        self.thrust_map = ThrustMap.for_airframe(airframe, self.task.sim.gravity_mps2, hover_throttle)
        self.actor = policy.actor.eval()
        # The policy's memory (task/history.py), kept exactly as the training task keeps it.
        self.history_steps = int(self.obs_keys.get("obs_history_steps", 0))
        self._hover_action = Quadrotor(airframe, self.task.sim).hover_action
        self._history: torch.Tensor | None = None
        self._last_action: torch.Tensor | None = None
        self.runtime = runtime
        self._session = self._onnx_session(name) if runtime == "onnx" else None

    def _onnx_session(self, name: str):
        """The policy exported to ONNX (checked against torch by export_onnx), one thread. The
        file lives in a temporary folder removed with the controller."""
        import onnxruntime as ort

        from stabletracker.algorithms.common.policy import policy_file
        from stabletracker.export import export_onnx

        checkpoint = policy_file(name)  # as load_policy reads it
        self._onnx_dir = tempfile.TemporaryDirectory(prefix="stabletracker_fly_")
        path = Path(self._onnx_dir.name) / "policy.onnx"
        export_onnx(checkpoint, path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def observation(self, vehicle: VehicleSample, target: TargetSample, target_vel_ned_mps: np.ndarray) -> np.ndarray:
        """(obs_dim,) float32: :func:`stabletracker.task.observation.observation` without noise, and
        for a policy with memory its history (task/history.py): begun afresh on the first call
        after :meth:`reset_memory`, then the last action sent and this own state pushed in."""
        quad = quad_state_enu(vehicle)
        tgt_p = torch.as_tensor(ned_enu(target.pos_ned_m), dtype=torch.float32).reshape(1, 3)
        tgt_v = torch.as_tensor(ned_enu(target_vel_ned_mps), dtype=torch.float32).reshape(1, 3)
        distance = self.distance_m if self.obs_keys.get("obs_distance") else None
        obs = observation(quad, tgt_p, tgt_v, None, distance, self.obs_keys.get("obs_attitude", "world"))
        if self.history_steps:
            if self._history is None or self._last_action is None:
                self._history = hist.fresh(obs, self._hover_action, self.history_steps)
            else:
                self._history = hist.push(self._history, obs, self._last_action)
            obs = hist.with_history(obs, self._history)
        return obs[0].numpy()

    def reset_memory(self) -> None:
        """Forget the history: the next observation begins it as a reset in training does (on
        engage: what happened before the policy flew is not its own past)."""
        self._history, self._last_action = None, None

    @torch.inference_mode()
    def action(self, obs: np.ndarray) -> np.ndarray:
        """(4,) CTBR action of one observation; remembered as the last action sent (the history's
        next row), so call it once per cycle with the observation just built."""
        if self._session is not None:
            act = self._session.run(None, {"obs": obs.reshape(1, -1)})[0][0]
        else:
            act = self.actor(torch.from_numpy(obs).reshape(1, -1))[0].numpy()
        if self.history_steps:
            self._last_action = torch.as_tensor(np.asarray(act, dtype=np.float32)).reshape(1, -1)
        return act
