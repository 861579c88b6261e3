"""What the fly node writes to its flight log (stabletracker/deploy/node.py -> deploy/log.py), field
by field, and the target velocity it flies on when a detector sends none: the first target, and a
repeated stamp (the shipped policy, as the node flies it)."""

from pathlib import Path

import numpy as np
import pytest
from test_node_gaps import ACTION, OBS, FakeController  # a fixed observation and action

from stabletracker.deploy.log import FlightLog, read_log
from stabletracker.deploy.node import FlyConfig, FlyNode
from stabletracker.deploy.policy import PolicyController
from stabletracker.deploy.samples import TargetSample, VehicleSample

SHIPPED = str(Path(__file__).resolve().parents[2] / "checkpoints" / "shac_quick")  # as conftest.py
class Link:
    def __init__(self) -> None:
        self.sent: list[tuple] = []

    def poll(self, timeout_s):
        return []

    def send_rates(self, answer_usec, thrust, rates_frd_radps):
        self.sent.append(("rates", answer_usec, thrust, tuple(rates_frd_radps)))

    def command(self, name):
        self.sent.append(("command", name))


class Ticking:
    """Every reading 1 ms after the last: each part of a cycle's latency has a known size."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        self.t += 0.001
        return self.t


def vehicle(usec: int, recv_s: float) -> VehicleSample:
    return VehicleSample(recv_s, usec, np.array([0.0, 0.0, -1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))


def test_each_cycle_and_event_is_logged_as_flown(tmp_path) -> None:
    """Vehicle time, phase, observation, action, the thrust and rates sent, the latency and its
    parts (2, 1, 1 ms: one clock reading by the fault check, then one at each mark), and every
    event line as said."""
    clock, lines = Ticking(), []
    link = Link()
    log = FlightLog(tmp_path / "fly.jsonl")
    n = FlyNode(FakeController(dt_s=0.03), link, FlyConfig(prestream_s=0.0, lockstep=True, offboard=True), log,
                clock=clock, say=lines.append)  # fmt: skip
    n.handle(TargetSample(clock.t, 0.0, np.array([3.0, 0.0, -1.0]), np.zeros(3)))
    n.handle(vehicle(1_500_000, clock.t))
    n.handle(vehicle(1_530_000, clock.t))
    n.stop("test over", "hold", "end")
    log.close()
    cycles, events = read_log(tmp_path / "fly.jsonl")
    assert link.sent[0] == ("rates", 1_500_000, 0.625, (-0.5, 0.25, 0.0))  # the fake thrust map's setpoint
    common = {"obs": [float(x) for x in OBS], "action": [0.5, -0.25, 0.125, 0.0], "thrust": 0.625,
              "rates_frd_radps": [-0.5, 0.25, 0.0], "latency_ms": 4.0,
              "stages_ms": {"wait": 2.0, "obs_policy": 1.0, "send": 1.0}}  # fmt: skip
    assert cycles == [{"t_s": 1.5, "phase": "prestream", **common}, {"t_s": 1.53, "phase": "flying", **common}]
    assert ACTION.tolist() == common["action"]
    assert events == ["sent OFFBOARD", "STOP: test over; rate setpoints stopped, sent HOLD"]
    assert lines == [f"fly: {e}" for e in events]


@pytest.fixture(scope="module")
def controller() -> PolicyController:
    return PolicyController(SHIPPED)  # no memory: the same input gives the same action


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def fly(controller, targets, states=2) -> tuple[FlyNode, Link]:
    clock = Clock()
    link = Link()
    n = FlyNode(controller, link, FlyConfig(lockstep=True), clock=clock, say=lambda line: None)
    for t in targets:
        n.handle(t)
    for k in range(states):
        n.handle(VehicleSample(100.0, 30_000 * k, np.array([0.2 * k, -0.1, -1.0]), np.zeros(3),
                               np.array([1.0, 0, 0, 0]), np.zeros(3)))  # fmt: skip
    return n, link


def test_a_first_target_without_velocity_is_flown_as_a_standing_one(controller) -> None:
    """One detector sample without velocity (none to difference yet): the setpoints are those of
    the same target with velocity (0, 0, 0)."""
    pos = np.array([3.0, 0.5, -1.0])
    got, link = fly(controller, [TargetSample(100.0, 1.0, pos, None)])
    _, want = fly(controller, [TargetSample(100.0, 1.0, pos, np.zeros(3))])
    assert got.phase == "prestream" and len(link.sent) == 2 and all(s[0] == "rates" for s in link.sent)
    assert link.sent == want.sent


def test_a_repeated_target_stamp_keeps_the_last_velocity(controller) -> None:
    """Two detector samples with the same stamp (no time between them): the velocity by finite
    differences stays the last one (1 m east in 0.5 s), and the flight goes on."""
    first, later = np.array([3.0, 0.0, -1.0]), np.array([3.0, 1.0, -1.0])
    targets = [TargetSample(100.0, 1.0, first), TargetSample(100.0, 1.5, later), TargetSample(100.0, 1.5, later)]
    n, link = fly(controller, targets)
    np.testing.assert_array_equal(n._target_vel, [0.0, 2.0, 0.0])
    assert n.phase == "prestream" and [s[0] for s in link.sent] == ["rates", "rates"]
    _, want = fly(controller, targets[:2])
    assert link.sent == want.sent
