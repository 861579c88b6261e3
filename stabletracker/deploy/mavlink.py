"""The fly node's link over MAVLink (pymavlink), and the PX4 mode numbers both ends use.

Vehicle state: ODOMETRY (PX4 sends velocity in the body frame, child_frame_id BODY_FRD), or
with ``state_messages="split"`` LOCAL_POSITION_NED + ATTITUDE_QUATERNION (its body rates).
Target (``target``): ``mavlink:SYSID`` (ODOMETRY, LOCAL_POSITION_NED, or GLOBAL_POSITION_INT
about the vehicle's GPS_GLOBAL_ORIGIN, from that system), ``follow_target`` (FOLLOW_TARGET from
any system, also about the origin) or ``udp:HOST:PORT`` (JSON lines from a detector:
``{"t": s, "pos": [x, y, z], "vel": [vx, vy, vz] (optional), "frame": "ned" (default) | "enu"}``,
in the vehicle's local frame).
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import time

import numpy as np

from stabletracker.deploy.frames import geodetic_to_ned, ned_enu, rotate_wxyz
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.errors import ConfigError

# PX4's custom mode (main, sub) for MAV_CMD_DO_SET_MODE and HEARTBEAT.custom_mode (px4_custom_mode.h).
PX4_MODES = {"offboard": (6, 0), "hold": (4, 3), "land": (4, 6), "position": (3, 0)}
ATTITUDE_IGNORE = 128  # ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE: body rates + thrust only
MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM = 176, 400
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_FRAME_BODY_FRD = 12
MAV_CMD_SET_MESSAGE_INTERVAL = 511
ODOMETRY_ID, LOCAL_POSITION_NED_ID, ATTITUDE_QUATERNION_ID = 331, 32, 31
MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID = 18, 8
STATE_RATE_HZ = 100.0  # the node acts at the control rate (33 Hz) on the first state after each tick
_URL = re.compile(r"^(udpin|udpout|udp|udpbcast|tcp|tcpin):[^:\s]+:\d{1,5}$|^(/dev/|COM)\S+$")


def px4_custom_mode(name: str) -> int:
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    key = ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
    return next((n for n, v in PX4_MODES.items() if v == key), f"custom {key}")


def connect(url: str, source_system: int, source_component: int):
    """A pymavlink connection; a malformed or unusable URL is a one-line ConfigError."""
    if not _URL.match(url):
        raise ConfigError(f"bad MAVLink URL '{url}' (e.g. udpin:127.0.0.1:14540, udpout:HOST:PORT, tcp:HOST:PORT)")
    port = url.rpartition(":")[2]
    if port.isdigit() and not 1 <= int(port) <= 65535:  # a serial device has no port
        raise ConfigError(f"MAVLink URL '{url}': port {port} is outside 1..65535")
    # MAVLink 2 (ODOMETRY and FOLLOW_TARGET's fields need it); pymavlink picks its wire protocol
    # from this variable when the dialect is set.
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    try:
        return mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                          dialect="common", autoreconnect=True)  # fmt: skip
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot open MAVLink connection '{url}': {exc}") from None


def parse_target(spec: str) -> tuple[str, object]:
    """``mavlink:SYSID`` -> ("mavlink", sysid); ``follow_target``; ``udp:HOST:PORT`` -> ("udp", (host, port))."""
    if spec == "follow_target":
        return "follow_target", None
    m = re.fullmatch(r"mavlink:(\d{1,3})", spec)
    if m and 1 <= int(m.group(1)) <= 255:
        return "mavlink", int(m.group(1))
    m = re.fullmatch(r"udp:([^:\s]+):(\d{1,5})", spec)
    if m and 1 <= int(m.group(2)) <= 65535:  # port 0 would bind a random port no sender knows
        return "udp", (m.group(1), int(m.group(2)))
    raise ConfigError(f"bad target source '{spec}' (mavlink:SYSID, follow_target or udp:HOST:PORT)")


class MavlinkLink:
    """:class:`stabletracker.deploy.node.Link` over pymavlink. ``origin`` (lat deg, lon deg, alt m)
    for geodetic targets; None: the vehicle's GPS_GLOBAL_ORIGIN."""

    def __init__(self, url: str, target: str = "mavlink:2", vehicle_sysid: int = 1, state_messages: str = "odometry",
                 origin: tuple[float, float, float] | None = None) -> None:  # fmt: skip
        if state_messages not in ("odometry", "split"):
            raise ConfigError(f"state messages must be 'odometry' or 'split', got '{state_messages}'")
        self.kind, self.target_arg = parse_target(target)
        self.vehicle_sysid, self.state_messages, self.origin = vehicle_sysid, state_messages, origin
        self._udp = None
        if self.kind == "udp":
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self._udp.bind(self.target_arg)
            except OSError as exc:
                raise ConfigError(f"cannot listen for targets on {target}: {exc.strerror}") from None
            self._udp.setblocking(False)
        self.conn = connect(url, 255, 191)  # a ground station id, MAV_COMP_ID_ONBOARD_COMPUTER
        self._lpn = None  # latest LOCAL_POSITION_NED of the vehicle (split state messages)
        self._heard_vehicle = False
        self._last_heartbeat_s = -math.inf

    # ----------------------------------------------------------------- Link
    def poll(self, timeout_s: float) -> list[VehicleSample | TargetSample]:
        out: list[VehicleSample | TargetSample] = []
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            sample = self._parse(msg, time.perf_counter())
            if sample is not None:
                out.append(sample)
            msg = self.conn.recv_match(blocking=False)
        out.extend(self._udp_targets())
        now = time.monotonic()
        if self._heard_vehicle and now - self._last_heartbeat_s >= 1.0:  # PX4 tracks its peers by these
            self.conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 4)
            self._last_heartbeat_s = now
        return out

    def _request_state_stream(self) -> None:
        """Ask the vehicle for its state messages at STATE_RATE_HZ (MAV_CMD_SET_MESSAGE_INTERVAL):
        PX4 streams them slower on some links. Sent once the vehicle is heard (a udpin link
        knows where to send only then)."""
        ids = (ODOMETRY_ID,) if self.state_messages == "odometry" else (LOCAL_POSITION_NED_ID, ATTITUDE_QUATERNION_ID)
        for msg_id in ids:
            self.conn.mav.command_long_send(self.vehicle_sysid, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                            1e6 / STATE_RATE_HZ, 0, 0, 0, 0, 0)  # fmt: skip

    def send_rates(self, answer_usec: int, thrust: float, rates_frd_radps: np.ndarray) -> None:
        # time_boot_ms carries the stamp of the state answered (ms): PX4 ignores it, our
        # lock-stepped stand-in vehicle steps only on the answer to its current state.
        r = rates_frd_radps
        self.conn.mav.set_attitude_target_send(
            (answer_usec // 1000) & 0xFFFFFFFF, self.vehicle_sysid, 1, ATTITUDE_IGNORE, [1.0, 0.0, 0.0, 0.0],
            float(r[0]), float(r[1]), float(r[2]), float(thrust),
        )  # fmt: skip

    def command(self, name: str) -> None:
        if name == "arm":
            self.conn.mav.command_long_send(self.vehicle_sysid, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            return
        main, sub = PX4_MODES[name]
        self.conn.mav.command_long_send(self.vehicle_sysid, 1, MAV_CMD_DO_SET_MODE, 0,
                                        MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub, 0, 0, 0, 0)  # fmt: skip

    def close(self) -> None:
        self.conn.close()
        if self._udp is not None:
            self._udp.close()

    # ----------------------------------------------------------------- parsing
    def _parse(self, msg, now_s: float) -> VehicleSample | TargetSample | None:
        kind, sysid = msg.get_type(), msg.get_srcSystem()
        if sysid == self.vehicle_sysid:
            return self._vehicle(msg, kind, now_s)
        if self.kind == "follow_target" and kind == "FOLLOW_TARGET":
            if self.origin is None:
                return None
            pos = geodetic_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt, self.origin)
            return TargetSample(now_s, msg.timestamp * 1e-3, pos, np.array(msg.vel, dtype=np.float64))
        if self.kind == "mavlink" and sysid == self.target_arg:
            return self._mavlink_target(msg, kind, now_s)
        return None

    def _vehicle(self, msg, kind: str, now_s: float) -> VehicleSample | None:
        if not self._heard_vehicle:
            self._heard_vehicle = True
            self._request_state_stream()
        if kind == "GPS_GLOBAL_ORIGIN" and self.origin is None:
            self.origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        if kind == "ODOMETRY" and self.state_messages == "odometry":
            return VehicleSample(
                now_s, int(msg.time_usec), np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz]),
                np.array(msg.q, dtype=np.float64), np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]),
                vel_in_body=msg.child_frame_id == MAV_FRAME_BODY_FRD,
            )  # fmt: skip
        if self.state_messages == "split":
            if kind == "LOCAL_POSITION_NED":
                self._lpn = msg
            elif kind == "ATTITUDE_QUATERNION" and self._lpn is not None:
                p = self._lpn
                return VehicleSample(
                    now_s, int(msg.time_boot_ms) * 1000, np.array([p.x, p.y, p.z]), np.array([p.vx, p.vy, p.vz]),
                    np.array([msg.q1, msg.q2, msg.q3, msg.q4]), np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]),
                )  # fmt: skip
        return None

    def _mavlink_target(self, msg, kind: str, now_s: float) -> TargetSample | None:
        if kind == "ODOMETRY":  # a second vehicle's local NED (the same origin assumed)
            vel = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
            if msg.child_frame_id == MAV_FRAME_BODY_FRD:  # a PX4 target: body velocity
                vel = rotate_wxyz(np.array(msg.q, dtype=np.float64), vel)
            return TargetSample(now_s, msg.time_usec * 1e-6, np.array([msg.x, msg.y, msg.z]), vel)
        if kind == "LOCAL_POSITION_NED":
            return TargetSample(now_s, msg.time_boot_ms * 1e-3, np.array([msg.x, msg.y, msg.z]),
                                np.array([msg.vx, msg.vy, msg.vz]))  # fmt: skip
        if kind == "GLOBAL_POSITION_INT" and self.origin is not None:
            pos = geodetic_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, self.origin)
            return TargetSample(now_s, msg.time_boot_ms * 1e-3, pos, np.array([msg.vx, msg.vy, msg.vz]) * 1e-2)
        return None

    def _udp_targets(self) -> list[TargetSample]:
        out = []
        while self._udp is not None:
            try:
                data = self._udp.recv(65536)
            except BlockingIOError:
                break
            for line in data.decode(errors="replace").splitlines():
                sample = parse_target_line(line, time.perf_counter())
                if sample is not None:
                    out.append(sample)
        return out


def parse_target_line(line: str, now_s: float) -> TargetSample | None:
    """One detector JSON line (module docstring) -> TargetSample in NED; None if malformed
    (a detector's bad line must not stop the flight; a stale target will)."""
    try:
        rec = json.loads(line)
        pos = np.array(rec["pos"], dtype=np.float64).reshape(3)
        vel = None if rec.get("vel") is None else np.array(rec["vel"], dtype=np.float64).reshape(3)
        t_s, frame = float(rec["t"]), rec.get("frame", "ned")
    except (ValueError, KeyError, TypeError):
        return None
    if frame not in ("ned", "enu") or not (math.isfinite(t_s) and np.all(np.isfinite(pos))):
        return None
    if frame == "enu":
        pos, vel = ned_enu(pos), None if vel is None else ned_enu(vel)
    return TargetSample(now_s, t_s, pos, vel)
