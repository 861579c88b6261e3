"""The stand-in vehicle on its own (stabletracker/deploy/vehicle.py): PX4-like mode replies and
its offboard-loss hold, driven by a bare pymavlink peer on 127.0.0.1."""

import math
import threading
import time

import pytest
import torch

from stabletracker.deploy.mavlink import MAV_CMD_DO_SET_MODE, connect, px4_mode_name
from stabletracker.deploy.vehicle import SimVehicle, VehicleConfig
from stabletracker.dynamics.rotations import quat_from_axis_angle, quat_mul, yaw_of
from stabletracker.evaluation.spec import RunSpec


def _wait_for(peer, kind: str, timeout_s: float = 10.0, where=lambda m: True):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = peer.recv_match(type=kind, blocking=True, timeout=0.1)
        if m is not None and where(m):
            return m
    raise AssertionError(f"no {kind} within {timeout_s} s")


@pytest.mark.timeout(60)
def test_real_time_offboard_without_setpoints_falls_back_to_hold(port) -> None:
    peer = connect(f"udpin:127.0.0.1:{port}", 255, 191)  # where a fly node would listen
    cfg = VehicleConfig(lockstep=False, offboard_loss_s=0.3, linger_s=0.3, max_wall_s=30)
    vehicle = SimVehicle(f"udpout:127.0.0.1:{port}", RunSpec("circle", 1.5, duration_s=5.0), cfg=cfg)
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    try:
        odom = _wait_for(peer, "ODOMETRY", where=lambda m: m.get_srcSystem() == 1)
        assert odom.time_usec == 0 and odom.child_frame_id == 12  # waiting at the start; body FRD velocity
        _wait_for(peer, "ODOMETRY", where=lambda m: m.get_srcSystem() == 2)  # the scripted target
        peer.mav.command_long_send(1, 1, MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)  # OFFBOARD, then silence
        ack = _wait_for(peer, "COMMAND_ACK")
        assert (ack.command, ack.result) == (MAV_CMD_DO_SET_MODE, 0)
        beat = _wait_for(peer, "HEARTBEAT", where=lambda m: px4_mode_name(m.custom_mode) == "hold")
        assert beat.base_mode & 128  # still armed, holding
    finally:
        thread.join(timeout=20)
        peer.close()
    assert not thread.is_alive()
    assert vehicle.result.modes == ["offboard", "hold"] and vehicle.result.steps == 0


@pytest.mark.timeout(60)
def test_vehicle_gone_mid_flight_ends_the_node_in_its_failsafe(port, shipped) -> None:
    """Over the sockets: the stand-in stops after 1 s of flight (as a dead link would); the node,
    given no duration, finds the state stale and sends the failsafe, and nothing after it."""
    from stabletracker.deploy.mavlink import MavlinkLink
    from stabletracker.deploy.node import FlyConfig, FlyNode
    from stabletracker.deploy.policy import PolicyController

    link = MavlinkLink(f"udpin:127.0.0.1:{port}")
    sent = []
    send_rates, command = link.send_rates, link.command
    link.send_rates = lambda *a: (sent.append("rates"), send_rates(*a))
    link.command = lambda name: (sent.append(name), command(name))
    cfg = VehicleConfig(linger_s=0.1, max_wall_s=30)
    vehicle = SimVehicle(f"udpout:127.0.0.1:{port}", RunSpec("circle", 1.5, duration_s=1.0), cfg=cfg)
    thread = threading.Thread(target=vehicle.run, daemon=True)
    thread.start()
    # Generous stale limits: both ends share one process (and, under mutmut, a line tracer), so a
    # slow machine's wall clock must not read as a dead link before the vehicle is gone.
    node = FlyNode(PolicyController(shipped), link, FlyConfig(prestream_s=0.1, offboard=True, lockstep=True,
                                                              failsafe="land", wait_s=20, stale_odometry_ms=1000,
                                                              stale_target_ms=3000),
                   say=lambda line: None)  # fmt: skip
    report = node.run()
    link.close()
    thread.join(timeout=20)
    assert vehicle.result.steps == 33  # round(1 s / 30 ms): the scenario flown, then gone
    assert "vehicle state stale" in report.stop_reason and report.safe_command == "land"
    assert sent[-1] == "land" and "rates" not in sent[sent.index("land"):]


def test_stand_in_hold_freezes_level_and_land_lowers_and_disarms(port) -> None:
    v = SimVehicle(f"udpout:127.0.0.1:{port}", RunSpec("circle", 1.5, duration_s=2.0))
    try:
        q = v.state.quad
        tilt = quat_from_axis_angle(torch.tensor([[1.0, 0.0, 0.0]]), torch.tensor([0.3]))
        moving = q._replace(quat_wxyz=quat_mul(q.quat_wxyz, tilt), vel_w=torch.tensor([[1.0, 0.0, 0.5]]))
        v.state = v.state._replace(quad=moving)
        yaw = float(yaw_of(moving.quat_wxyz)[0])
        v.mode = "hold"
        v._stand_in_mode()
        held = v.state.quad
        assert torch.equal(held.pos_w, q.pos_w) and float(held.vel_w.abs().max()) == 0.0
        assert math.isclose(float(yaw_of(held.quat_wxyz)[0]), yaw, abs_tol=1e-6)  # level, same heading
        assert float(held.quat_wxyz[0, 1].abs() + held.quat_wxyz[0, 2].abs()) < 1e-6
        v.mode = "land"
        z0 = float(held.pos_w[0, 2])  # 1.5 m: 0.5 m/s for 30 ms steps reaches the ground in 100 steps
        for _ in range(99):
            v._stand_in_mode()
        assert v.armed and math.isclose(float(v.state.quad.pos_w[0, 2]), z0 - 99 * 0.015, abs_tol=1e-4)
        v._stand_in_mode()
        v._stand_in_mode()
        assert float(v.state.quad.pos_w[0, 2]) == 0.0 and not v.armed
    finally:
        v.conn.close()
