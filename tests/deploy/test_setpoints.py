"""The thrust map and the SET_ATTITUDE_TARGET / COMMAND_LONG fields on the wire for known actions."""

import socket
import time

import numpy as np
import pytest

from stabletracker.deploy.mavlink import MavlinkLink, connect
from stabletracker.deploy.thrust import ThrustMap
from stabletracker.dynamics import Airframe
from stabletracker.errors import ConfigError

# VisFly: m = 0.46 kg, 4 x 5 N, a_max = 3 g, rates 3 rad/s. Hover throttle = m g / 20 N = 0.22563.
TM = ThrustMap.for_airframe(Airframe.builtin("visfly"), 9.81)
HOVER = 0.46 * 9.81 / 20.0


@pytest.mark.parametrize(
    ("action", "thrust", "rates_frd"),
    [
        ((-1 / 3, 0, 0, 0), HOVER, (0, 0, 0)),  # the hover action: (u0 + 1) / 2 * 3 m g = m g
        ((1, 1, -0.5, 0.25), 3 * HOVER, (3, 1.5, -0.75)),  # 3 m g; FLU (3, -1.5, 0.75) rad/s -> FRD
        ((-1, 0, 0, -1), 0.0, (0, 0, 3)),  # no thrust; FLU yaw right -3 rad/s = FRD +3
        ((2, -3, 0, 0), 3 * HOVER, (-3, 0, 0)),  # out of [-1, 1]: clipped to the airframe's limits
    ],
)
def test_thrust_map(action, thrust, rates_frd) -> None:
    t, r = TM.setpoint(np.array(action, dtype=np.float64))
    assert t == pytest.approx(thrust, abs=1e-12)
    np.testing.assert_allclose(r, rates_frd, atol=1e-12)
    np.testing.assert_allclose(TM.action(t, r), np.clip(action, -1, 1), atol=1e-12)  # the vehicle's inverse


def test_hover_throttle_calibration_and_limits() -> None:
    tm = ThrustMap.for_airframe(Airframe.builtin("visfly"), 9.81, hover_throttle=0.5)
    assert tm.setpoint(np.array([-1 / 3, 0, 0, 0]))[0] == pytest.approx(0.5)  # hover -> MPC_THR_HOVER
    assert tm.setpoint(np.array([1.0, 0, 0, 0]))[0] == 1.0  # 1.5 clipped to full throttle
    with pytest.raises(ConfigError, match="hover throttle"):
        ThrustMap.for_airframe(Airframe.builtin("visfly"), 9.81, hover_throttle=1.5)


def _received(peer, kind: str, timeout_s: float = 5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = peer.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None:
            return msg
    raise AssertionError(f"no {kind} within {timeout_s} s")


def test_set_attitude_target_and_commands_on_the_wire(port) -> None:
    link = MavlinkLink(f"udpin:127.0.0.1:{port}")
    peer = connect(f"udpout:127.0.0.1:{port}", 1, 1)  # the vehicle side
    try:
        peer.mav.heartbeat_send(2, 12, 1, 0, 4)  # udpin learns where the vehicle is from its first packet
        link.poll(0.5)
        req = _received(peer, "COMMAND_LONG")  # once heard: ODOMETRY (331) every 10 000 us, please
        assert (req.command, req.param1, req.param2) == (511, 331, 10_000)
        thrust, rates = TM.setpoint(np.array([1.0, 1.0, -0.5, 0.25]))
        link.send_rates(1_234_567, thrust, rates)
        m = _received(peer, "SET_ATTITUDE_TARGET")
        assert m.type_mask == 128  # ATTITUDE_IGNORE: body rates and thrust only
        assert (m.target_system, m.target_component, m.time_boot_ms) == (1, 1, 1234)  # the answered state, ms
        assert [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate] == pytest.approx([3.0, 1.5, -0.75])
        assert m.thrust == pytest.approx(3 * HOVER, rel=1e-6)
        for name, expected in (("offboard", (176, 1, 6, 0)), ("hold", (176, 1, 4, 3)), ("land", (176, 1, 4, 6)),
                               ("arm", (400, 1, 0, 0))):  # fmt: skip
            link.command(name)
            c = _received(peer, "COMMAND_LONG")
            assert (c.command, c.param1, c.param2, c.param3) == expected, name
    finally:
        link.close()
        peer.close()


@pytest.mark.parametrize("url", ["udp:nohost", "127.0.0.1:14540", "udpin:127.0.0.1:x", "http://x:1"])
def test_malformed_url_is_a_config_error(url) -> None:
    with pytest.raises(ConfigError, match="bad MAVLink URL"):
        connect(url, 1, 1)


def _poll_until(link, n: int, timeout_s: float = 5.0) -> list:
    got, deadline = [], time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += link.poll(0.05)
    return got


def test_split_state_messages_and_a_geodetic_target(port) -> None:
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", target="mavlink:2", state_messages="split",
                       origin=(47.0, 8.0, 400.0))  # fmt: skip
    peer = connect(f"udpout:127.0.0.1:{port}", 1, 1)
    try:
        peer.mav.local_position_ned_send(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)
        peer.mav.attitude_quaternion_send(1010, 1.0, 0.0, 0.0, 0.0, 0.01, 0.02, 0.03)
        peer.mav.srcSystem = 2
        peer.mav.global_position_int_send(1020, 470000100, 80000000, 410000, 10000, 150, 0, -20, 0)
        vehicle, target = _poll_until(link, 2)
        assert vehicle.time_usec == 1_010_000 and not vehicle.vel_in_body
        np.testing.assert_allclose(vehicle.pos_ned_m, [1.0, 2.0, -3.0])
        np.testing.assert_allclose(vehicle.omega_frd_radps, [0.01, 0.02, 0.03], rtol=1e-6)
        np.testing.assert_allclose(target.pos_ned_m, [1.11319, 0.0, -10.0], atol=1e-4)  # 1e-5 deg north, 10 m up
        np.testing.assert_allclose(target.vel_ned_mps, [1.5, 0.0, -0.2])  # cm/s
    finally:
        link.close()
        peer.close()


def test_detector_json_lines(port, udp_port) -> None:
    from stabletracker.deploy.mavlink import parse_target_line

    s = parse_target_line('{"t": 2.5, "pos": [1, 2, 3], "vel": [0.5, 0, 0], "frame": "enu"}', 7.0)
    assert s.recv_s == 7.0 and s.time_s == 2.5
    np.testing.assert_array_equal(s.pos_ned_m, [2, 1, -3])
    np.testing.assert_array_equal(s.vel_ned_mps, [0, 0.5, 0])
    assert parse_target_line('{"t": 1, "pos": [1, 2, 3]}', 0.0).vel_ned_mps is None  # velocity estimated later
    for bad in ("not json", '{"t": 1}', '{"t": 1, "pos": [1, 2]}', '{"t": 1, "pos": [1, 2, 3], "frame": "xyz"}',
                '{"t": 1, "pos": [NaN, 2, 3]}'):  # fmt: skip
        assert parse_target_line(bad, 0.0) is None, bad
    udp = udp_port
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", target=f"udp:127.0.0.1:{udp}")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(b'{"t": 0.1, "pos": [3, 0, -1]}\n{"t": 0.2, "pos": [3, 1, -1]}\n', ("127.0.0.1", udp))
        got = _poll_until(link, 2)
    link.close()
    assert [g.time_s for g in got] == [0.1, 0.2]
