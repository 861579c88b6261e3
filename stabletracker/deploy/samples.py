"""What a link reports to the fly node, in MAVLink's frames (world NED, body FRD)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VehicleSample:
    """The vehicle's state from ODOMETRY (or LOCAL_POSITION_NED + ATTITUDE_QUATERNION)."""

    recv_s: float  # node clock (perf_counter) when the message was read, s
    time_usec: int  # the vehicle's own stamp, us
    pos_ned_m: np.ndarray  # (3,) m, local NED
    vel_ned_mps: np.ndarray  # (3,) m/s; NED, or body FRD if vel_in_body
    quat_ned_frd: np.ndarray  # (4,) wxyz, body FRD -> world NED
    omega_frd_radps: np.ndarray  # (3,) rad/s, body FRD
    vel_in_body: bool = False  # ODOMETRY with child_frame_id BODY_FRD (what PX4 sends)


@dataclass(frozen=True)
class TargetSample:
    """One target measurement: MAVLink from a second system, or a detector's UDP JSON line."""

    recv_s: float  # node clock when read, s
    time_s: float  # the source's stamp, s (velocity by finite differences when not given)
    pos_ned_m: np.ndarray  # (3,) m, the vehicle's local NED
    vel_ned_mps: np.ndarray | None = None  # (3,) m/s, NED; None: not measured
