"""Our simulator as a MAVLink vehicle: a stand-in for tests and demos, NOT PX4.

It speaks the subset of PX4's MAVLink the fly node uses: HEARTBEAT (PX4 custom modes), ODOMETRY
(local NED, velocity in body FRD as PX4 sends it), COMMAND_LONG (DO_SET_MODE, ARM) with
COMMAND_ACK, and SET_ATTITUDE_TARGET with body rates + normalised thrust, flown through the
inverse thrust map (deploy/thrust.py) on the training dynamics. A scripted target (an
evaluation run's trajectory) is published as ODOMETRY of system 2.

Clock: the scenario starts when OFFBOARD is engaged (before that the drone and the target wait
at the run's start, as the evaluation's do at t = 0). ``lockstep``: one control step per
setpoint that answers the current state (its time_boot_ms is the state's stamp), then the new
state at once, faster than real time and deterministic; otherwise real time, the latest
setpoint held each step, and no setpoint for ``offboard_loss_s`` switches to hold (PX4's
COM_OF_LOSS_T). Hold and land are the stand-in's own: hold freezes the drone where it is,
level; land lowers it at ``land_speed_mps`` to the ground and disarms.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from stabletracker.atomic import write_atomic
from stabletracker.deploy.frames import frd_flu, ned_enu, quat_ned_enu, rotate_wxyz
from stabletracker.deploy.mavlink import (
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_FRAME_BODY_FRD,
    PX4_MODES,
    connect,
    px4_custom_mode,
)
from stabletracker.deploy.thrust import ThrustMap
from stabletracker.dynamics import Airframe
from stabletracker.dynamics.rotations import quat_from_yaw, yaw_of
from stabletracker.errors import ConfigError
from stabletracker.evaluation.spec import RunSpec, build_target
from stabletracker.task import TaskConfig, TrackingTask

TARGET_SYSID = 2


@dataclass(frozen=True)
class VehicleConfig:
    lockstep: bool = True
    hover_throttle: float | None = None  # the vehicle's own hover throttle (None: 1 / thrust-to-weight)
    offboard_loss_s: float = 0.5  # real time: no setpoint this long in OFFBOARD -> hold
    resend_s: float = 0.05  # the current state again after this long without an answer (or before OFFBOARD)
    linger_s: float = 0.5  # stay up this long after a hold/land/the end, answering commands, then exit
    max_wall_s: float = 600.0  # give up (CI must never hang)
    land_speed_mps: float = 0.5

    def __post_init__(self) -> None:
        for key in ("offboard_loss_s", "resend_s", "linger_s", "max_wall_s", "land_speed_mps"):
            if not 0 < getattr(self, key) < float("inf"):
                raise ConfigError(f"{key} must be > 0 and finite, got {getattr(self, key)}")


@dataclass
class VehicleResult:
    """Per control step after the start (like EvalResult's series): image errors and the stop."""

    e_h: list[float] = field(default_factory=list)
    e_v: list[float] = field(default_factory=list)
    e_d: list[float] = field(default_factory=list)
    lost: list[bool] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)  # every mode it was commanded into, in order
    steps: int = 0

    def mae(self) -> dict[str, float]:
        return {k: float(np.mean(np.abs(getattr(self, k)))) for k in ("e_h", "e_v", "e_d")} if self.steps else {}

    def save(self, path: str | Path) -> Path:
        """JSON: the series, their mean absolute values and the modes."""
        doc = {**dataclasses.asdict(self), "mae": self.mae()}
        return write_atomic(path, lambda tmp: tmp.write_text(json.dumps(doc)))


class SimVehicle:
    """One drone of :class:`TrackingTask` on the run ``spec``, behind a MAVLink connection ``url``
    (e.g. ``udpout:127.0.0.1:14540``, where PX4 SITL's offboard port is)."""

    def __init__(self, url: str, spec: RunSpec, task_cfg: TaskConfig | None = None,
                 cfg: VehicleConfig | None = None) -> None:  # fmt: skip
        self.cfg = cfg or VehicleConfig()
        base = task_cfg or TaskConfig()
        # The node measures; the vehicle has no observation noise of its own to add.
        tcfg = dataclasses.replace(
            base, num_scenes=1, agents_per_scene=1, episode_steps=10**9, obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0,
            distance_range_m=None, distance_changes_per_s=0.0,
        )  # fmt: skip
        self.task = TrackingTask(tcfg, target=build_target(spec))
        self.state, _ = self.task.reset_at(torch.tensor([spec.perspective_deg]), torch.tensor([spec.distance_m]))
        self.steps_total = round(spec.duration_s / tcfg.sim.ctrl_dt_s)
        airframe = Airframe.builtin(tcfg.airframe)
        self.thrust_map = ThrustMap.for_airframe(airframe, tcfg.sim.gravity_mps2, self.cfg.hover_throttle)
        self.conn = connect(url, 1, 1)
        self.mode, self.armed, self.step = "position", True, 0  # airborne, in the pilot's hands
        self.result = VehicleResult()
        self._setpoint: np.ndarray | None = None
        self._last_setpoint_s = 0.0

    @property
    def time_usec(self) -> int:
        return round(self.step * self.task.dt_s * 1e6)

    # ----------------------------------------------------------------- the loop
    def run(self) -> VehicleResult:
        t0 = last_heartbeat = last_sent = time.monotonic()
        ended_at = None
        self._send_state()
        while time.monotonic() - t0 < self.cfg.max_wall_s:
            now = time.monotonic()
            if now - last_heartbeat >= 0.5:
                self._heartbeat()
                last_heartbeat = now
            msg = self.conn.recv_match(blocking=True, timeout=0.002)
            stepped = False
            while msg is not None:
                stepped |= self._handle(msg)
                msg = self.conn.recv_match(blocking=False)
            if not self.cfg.lockstep and self.mode == "offboard" and now - last_sent >= self.task.dt_s:
                if now - self._last_setpoint_s > self.cfg.offboard_loss_s:
                    self._set_mode("hold")
                else:
                    stepped = self._fly(self._setpoint)
            if self.mode in ("hold", "land") and now - last_sent >= self.task.dt_s:
                self._stand_in_mode()
                stepped = True
            if stepped or now - last_sent >= self.cfg.resend_s:
                self._send_state()
                last_sent = now
            # The run ends with the scenario, or in hold/land after OFFBOARD (the node has let go).
            done = self.step >= self.steps_total or (self.mode in ("hold", "land") and "offboard" in self.result.modes)
            ended_at = ended_at or (now if done else None)
            if ended_at is not None and now - ended_at >= self.cfg.linger_s:
                break
        self.conn.close()
        return self.result

    def _handle(self, msg) -> bool:
        """One received message; True if it advanced the simulation."""
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            self._command(msg)
        elif kind == "SET_ATTITUDE_TARGET" and self.mode == "offboard" and self.step < self.steps_total:
            action = self.thrust_map.action(msg.thrust, np.array([msg.body_roll_rate, msg.body_pitch_rate,
                                                                 msg.body_yaw_rate]))  # fmt: skip
            self._setpoint, self._last_setpoint_s = action, time.monotonic()
            if self.cfg.lockstep and msg.time_boot_ms == self.time_usec // 1000:
                return self._fly(action)
        return False

    def _command(self, msg) -> None:
        accepted = True
        if msg.command == MAV_CMD_DO_SET_MODE:
            name = next((n for n, v in PX4_MODES.items() if v == (int(msg.param2), int(msg.param3))), None)
            accepted = name is not None
            if name:
                self._set_mode(name)
                self._last_setpoint_s = time.monotonic()
        elif msg.command == MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
        else:
            accepted = False
        self.conn.mav.command_ack_send(msg.command, 0 if accepted else 3)  # MAV_RESULT_ACCEPTED / UNSUPPORTED

    def _set_mode(self, name: str) -> None:
        self.mode = name
        self.result.modes.append(name)

    # ----------------------------------------------------------------- physics
    def _fly(self, action: np.ndarray | None) -> bool:
        if action is None or self.step >= self.steps_total:
            return False
        if not np.all(np.isfinite(action)):  # PX4 rejects a NaN setpoint; so do we
            return False
        res = self.task.step(self.state, torch.as_tensor(action, dtype=torch.float32).reshape(1, 4), auto_reset=False)
        self.state = res.state
        self.step += 1
        e_h, e_v, e_d, lost = self.task.metrics(self.state)
        r = self.result
        r.e_h.append(float(e_h[0]))
        r.e_v.append(float(e_v[0]))
        r.e_d.append(float(e_d[0]))
        r.lost.append(bool(lost[0]))
        r.steps = self.step
        return True

    def _stand_in_mode(self) -> None:
        """Hold: freeze where it is, level, same yaw. Land: that, lowered to the ground, disarmed."""
        q = self.state.quad
        yaw_quat = quat_from_yaw(yaw_of(q.quat_wxyz))
        pos = q.pos_w
        if self.mode == "land":
            z = (pos[:, 2:] - self.cfg.land_speed_mps * self.task.dt_s).clamp(min=0.0)
            pos = torch.cat((pos[:, :2], z), dim=-1)
            self.armed = bool(z[0, 0] > 0)
        zero = torch.zeros_like(q.vel_w)
        self.state = self.state._replace(quad=q._replace(pos_w=pos, quat_wxyz=yaw_quat, vel_w=zero, omega_b=zero))

    # ----------------------------------------------------------------- messages
    def _heartbeat(self) -> None:
        base_mode = 1 | (128 if self.armed else 0)  # CUSTOM_MODE_ENABLED | SAFETY_ARMED
        self.conn.mav.heartbeat_send(2, 12, base_mode, px4_custom_mode(self.mode), 4)  # QUADROTOR, PX4, ACTIVE

    def _send_state(self) -> None:
        """Target first (system 2), then the vehicle: the node has the target when the state arrives."""
        t_us = self.time_usec
        tgt = self.task.target_state(self.state.time_s)
        p, v = ned_enu(tgt.pos_w[0].double().numpy()), ned_enu(tgt.vel_w[0].double().numpy())
        mav = self.conn.mav
        mav.srcSystem = TARGET_SYSID
        mav.odometry_send(t_us, 1, 1, *p, [1.0, 0, 0, 0], *v, 0, 0, 0, [float("nan")] * 21, [float("nan")] * 21)
        mav.srcSystem = 1
        q = self.state.quad
        quat = quat_ned_enu(q.quat_wxyz[0].double().numpy())
        pos, vel_ned = ned_enu(q.pos_w[0].double().numpy()), ned_enu(q.vel_w[0].double().numpy())
        vel_frd = rotate_wxyz(quat * np.array([1, -1, -1, -1]), vel_ned)  # world -> body, as PX4 reports it
        omega = frd_flu(q.omega_b[0].double().numpy())
        mav.odometry_send(t_us, 1, MAV_FRAME_BODY_FRD, *pos, list(quat), *vel_frd, *omega,
                          [float("nan")] * 21, [float("nan")] * 21)  # fmt: skip

