"""The fly node without sockets: a fake link and clock. Every fault ends in the documented safe
command with no rate setpoint after it (stabletracker/deploy/node.py)."""

import numpy as np
import pytest
import torch

from stabletracker.deploy.frames import frd_flu, ned_enu, quat_ned_enu, rotate_wxyz
from stabletracker.deploy.node import STAGES, FlyConfig, FlyNode
from stabletracker.deploy.policy import PolicyController
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.errors import StableTrackerError
from stabletracker.evaluation.spec import RunSpec, build_target
from stabletracker.task import TrackingTask


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeLink:
    """Records what the node sends; ``poll`` hands out queued samples (or raises one)."""

    def __init__(self) -> None:
        self.sent: list[tuple] = []
        self.queue: list = []

    def poll(self, timeout_s):
        out, self.queue = self.queue, []
        for item in out:
            if isinstance(item, BaseException):
                raise item
        return out

    def send_rates(self, answer_usec, thrust, rates_frd_radps):
        self.sent.append(("rates", answer_usec, thrust, tuple(rates_frd_radps)))

    def command(self, name):
        self.sent.append(("command", name))

    def after_stop(self, name: str) -> list[tuple]:
        i = self.sent.index(("command", name))
        return self.sent[i + 1 :]


@pytest.fixture
def controller(shipped) -> PolicyController:
    return PolicyController(shipped)


def vehicle(t_s: float, recv_s: float, pos_ned=(0.0, 0.0, -1.0)) -> VehicleSample:
    return VehicleSample(recv_s, round(t_s * 1e6), np.array(pos_ned), np.zeros(3), np.array([1.0, 0, 0, 0]),
                         np.zeros(3))  # fmt: skip


def target(recv_s: float, t_s: float = 0.0, pos_ned=(3.0, 0.0, -1.0), vel=(0.0, 0.0, 0.0)) -> TargetSample:
    return TargetSample(recv_s, t_s, np.array(pos_ned), None if vel is None else np.array(vel))


def node(controller, **cfg) -> tuple[FlyNode, FakeLink, Clock]:
    link, clock, lines = FakeLink(), Clock(), []
    n = FlyNode(controller, link, FlyConfig(**cfg), clock=clock, say=lines.append)
    n.lines = lines
    return n, link, clock


def test_cycle_sends_rates_then_offboard_and_arm_after_the_prestream(controller) -> None:
    n, link, clock = node(controller, prestream_s=0.05, offboard=True, arm=True)
    n.handle(target(clock.t))
    for k in range(4):  # 30 ms control period: a state each period
        n.handle(vehicle(k * 0.03, clock.t))
        clock.t += 0.03
    kinds = [s[0] if s[0] == "rates" else s[1] for s in link.sent]
    assert kinds == ["rates", "rates", "rates", "offboard", "arm", "rates"]  # 60 ms >= 50 ms of pre-stream
    assert link.sent[0][1] == 0 and link.sent[1][1] == 30_000  # each answers its state's stamp
    assert n.phase == "flying"


def test_real_time_node_acts_at_the_control_rate(controller) -> None:
    n, link, clock = node(controller)
    n.handle(target(clock.t))
    for k in range(9):  # states at 100 Hz: the node acts on every third (33 Hz)
        n.handle(vehicle(k * 0.01, clock.t))
        clock.t += 0.01
    assert [s[1] for s in link.sent] == [0, 30_000, 60_000]


@pytest.mark.parametrize("failsafe", ["hold", "land"])
def test_stale_odometry_stops_rates_and_sends_the_failsafe(controller, failsafe) -> None:
    n, link, clock = node(controller, failsafe=failsafe, stale_odometry_ms=200)
    n.handle(target(clock.t))
    n.handle(vehicle(0.0, clock.t))
    clock.t += 0.15
    n.handle(target(clock.t))
    n.check_faults(0.0)
    assert n.phase == "prestream"  # 150 ms: not stale yet
    clock.t += 0.1  # 250 ms since the last state
    n.check_faults(0.0)
    n.handle(vehicle(0.3, clock.t))  # a late state after the stop changes nothing
    assert link.sent[-1] == ("command", failsafe) and link.after_stop(failsafe) == []
    assert n.safe_command == failsafe and "vehicle state stale" in n.stop_reason and n.report().exit_code == 3
    assert n.lines[-1] == f"fly: STOP: vehicle state stale (250.0 ms > 200 ms); rate setpoints stopped, sent " \
        f"{failsafe.upper()}"


@pytest.mark.parametrize("bad", ["action", "observation"])
def test_non_finite_action_or_observation_is_never_sent(controller, bad, monkeypatch) -> None:
    n, link, clock = node(controller, failsafe="land")
    n.handle(target(clock.t))
    n.handle(vehicle(0.0, clock.t))
    clock.t += 0.03
    if bad == "action":
        step = controller.step
        monkeypatch.setattr(controller, "step", lambda *a: (step(*a)[0], np.array([0.0, np.nan, 0.0, 0.0], np.float32)))
        n.handle(vehicle(0.03, clock.t))
        reason = "non-finite action [0.0, nan, 0.0, 0.0] (the policy's output)"
    else:
        n.handle(vehicle(0.03, clock.t, pos_ned=(np.nan, 0.0, -1.0)))
        reason = "non-finite observation (entries [10, 11, 12, 17] of 18, from the vehicle state or the target)"
    assert [s[0] for s in link.sent] == ["rates", "command"] and link.sent[-1] == ("command", "land")
    assert n.stop_reason == reason and n.report().exit_code == 4  # as docs/deploy.md states them
    assert n.lines[-1] == f"fly: STOP: {reason}; rate setpoints stopped, sent LAND"


def test_lost_target_holds(controller) -> None:
    n, link, clock = node(controller, stale_target_ms=500, stale_odometry_ms=200)
    n.handle(target(clock.t))
    for k in range(20):  # the vehicle keeps reporting, the target does not
        n.handle(vehicle(k * 0.03, clock.t))
        n.check_faults(0.0)
        clock.t += 0.03
    assert link.sent[-1] == ("command", "hold") and link.after_stop("hold") == []
    assert "target lost" in n.stop_reason and n.report().exit_code == 5
    assert sum(s[0] == "rates" for s in link.sent) == 17  # 0 .. 480 ms, then > 500 ms


def test_ctrl_c_and_the_flight_duration_end_in_hold(controller) -> None:
    n, link, clock = node(controller)
    n.handle(target(clock.t))
    n.handle(vehicle(0.0, clock.t))
    link.queue = [KeyboardInterrupt()]
    report = n.run()
    assert link.sent[-1] == ("command", "hold") and report.stop_reason.startswith("interrupted")
    assert report.exit_code == 0 and report.stop_line() == "stopped: interrupted (Ctrl-C); vehicle sent HOLD"
    assert report.cycles == 0 or len(report.latency_ms) == report.cycles

    n, link, clock = node(controller, prestream_s=0.0, lockstep=True, duration_s=0.09)
    n.handle(target(clock.t))
    for k in range(6):
        n.handle(vehicle(k * 0.03, clock.t))
    assert [s[1] for s in link.sent if s[0] == "rates"] == [0, 30_000, 60_000, 90_000]
    assert link.sent[-1] == ("command", "hold") and "duration" in n.stop_reason and n.report().exit_code == 0


def test_nothing_received_is_an_error_after_the_safe_command(controller) -> None:
    # A vehicle heard, no target: the vehicle is told to hold.
    n, link, clock = node(controller, wait_s=1.0)
    n.handle(vehicle(0.0, clock.t))
    clock.t += 2.0
    with pytest.raises(StableTrackerError, match="no target received within 1 s"):
        n.check_faults(100.0)
    assert link.sent == [("command", "hold")] and n.lines[-1].endswith("sent HOLD")
    # No vehicle ever heard: there is no one to command, and the log does not claim a HOLD was sent.
    n, link, clock = node(controller, wait_s=1.0)
    clock.t += 2.0
    with pytest.raises(StableTrackerError, match="no vehicle state received within 1 s"):
        n.check_faults(100.0)
    assert link.sent == [] and "HOLD" not in n.lines[-1]
    assert n.lines[-1] == "fly: STOP: no vehicle state within 1 s; no vehicle state was ever received, so no " \
        "command was sent"
    assert n.report().stop_line().endswith("; no vehicle state was ever received, so no command was sent")


def test_ctrl_c_before_any_vehicle_state_sends_nothing(controller) -> None:
    n, link, _ = node(controller)
    link.queue = [target(100.0), KeyboardInterrupt()]
    report = n.run()
    assert link.sent == [] and report.exit_code == 0 and report.safe_command == ""
    assert report.stop_line() == "stopped: interrupted (Ctrl-C); no vehicle state was ever received, so no command " \
        "was sent"


@pytest.mark.parametrize(("kind", "code"), [("end", 0), ("stale_state", 3), ("non_finite", 4), ("stale_target", 5)])
def test_fly_exits_with_the_code_of_its_stop(kind: str, code: int, shipped, monkeypatch, capsys) -> None:
    """The table of docs/deploy.md: 0 for a normal end, one code per failsafe."""
    import stabletracker.deploy.run as deploy_run
    import stabletracker.runtime as runtime
    from stabletracker.cli import main
    from stabletracker.deploy.node import EXIT_CODES, FlyReport

    assert EXIT_CODES[kind] == code
    report = FlyReport(0, "why", "hold", np.array([]), EXIT_CODES[kind])
    monkeypatch.setattr(deploy_run, "fly", lambda *args: report)
    monkeypatch.setattr(runtime, "configure_process", lambda threads: None)  # the test process's threads stay
    assert main(["fly", "--policy", shipped, "--connect", "udpin:127.0.0.1:14540"]) == code
    assert capsys.readouterr().out.startswith("stopped: why; vehicle sent HOLD\n")


def test_target_velocity_by_finite_differences(controller) -> None:
    n, _, clock = node(controller)
    n.handle(target(clock.t, 1.0, (3.0, 0.0, -1.0), vel=None))
    n.handle(target(clock.t, 1.5, (3.0, 1.0, -1.0), vel=None))  # 1 m east in 0.5 s
    np.testing.assert_allclose(n._target_vel, [0.0, 2.0, 0.0])


def test_observation_is_the_tasks_for_the_same_state(controller) -> None:
    """A tilted, moving drone as PX4 would report it (NED, velocity in body FRD) gives the
    observation the task builds from our own state."""
    cfg = controller.task
    import dataclasses

    task = TrackingTask(dataclasses.replace(cfg, num_scenes=1, agents_per_scene=1), target=build_target(
        RunSpec("circle", 1.5)))  # fmt: skip
    state, _ = task.reset_at(torch.tensor([40.0]), torch.tensor([3.0]), tilt_deg=torch.tensor([25.0]))
    q = state.quad._replace(vel_w=torch.tensor([[0.4, -1.2, 0.3]]), omega_b=torch.tensor([[0.5, -0.2, 1.1]]))
    state = state._replace(quad=q)
    expected = task.observe(state, noise=False)[0].numpy()
    quat_ned = quat_ned_enu(q.quat_wxyz[0].double().numpy())
    vel_frd = rotate_wxyz(quat_ned * np.array([1, -1, -1, -1]), ned_enu(q.vel_w[0].double().numpy()))
    sample = VehicleSample(0.0, 0, ned_enu(q.pos_w[0].double().numpy()), vel_frd, quat_ned,
                           frd_flu(q.omega_b[0].double().numpy()), vel_in_body=True)  # fmt: skip
    tgt = task.target_state(state.time_s)
    got, _ = controller.step(sample, target(0.0, 0.0, ned_enu(tgt.pos_w[0].double().numpy())),
                             ned_enu(tgt.vel_w[0].double().numpy()))  # fmt: skip
    assert got.shape == (18,)
    np.testing.assert_allclose(got, expected, atol=2e-6)


def test_onnx_runtime_gives_the_torch_observation_and_action(shipped) -> None:
    torch_ctrl, onnx_ctrl = PolicyController(shipped), PolicyController(shipped, runtime="onnx")
    for k in range(3):
        sample = vehicle(0.03 * k, 0.0, pos_ned=(0.2 * k, -0.1, -1.0))
        want, got = (c.step(sample, target(0.0), np.array([1.5, 0.0, 0.0])) for c in (torch_ctrl, onnx_ctrl))
        np.testing.assert_allclose(got[0], want[0], atol=1e-5)
        np.testing.assert_allclose(got[1], want[1], atol=1e-5)
    # and the graph's action is the policy's own on that observation
    with torch.no_grad():
        np.testing.assert_allclose(want[1], torch_ctrl.actor(torch.from_numpy(want[0]).reshape(1, -1))[0].numpy(),
                                   atol=1e-6)  # fmt: skip


def test_the_latency_parts_add_up_and_the_report_names_them(controller) -> None:
    class Ticking(Clock):  # every reading 1 ms after the last: each part has a known size
        def __call__(self) -> float:
            self.t += 0.001
            return self.t

    link, clock = FakeLink(), Ticking()
    n = FlyNode(controller, link, FlyConfig(), clock=clock, say=lambda line: None)
    n.handle(target(clock.t))
    for k in range(3):
        n.handle(vehicle(k * 0.03, clock.t))
        clock.t += 0.03
    report = n.report()
    assert report.cycles == 3 and report.stages_ms.shape == (3, len(STAGES))
    np.testing.assert_allclose(report.stages_ms.sum(axis=1), report.latency_ms, atol=1e-9)
    # one reading by the fault check before the cycle, then one at each mark: 2, 1, 1 ms
    np.testing.assert_allclose(report.stages_ms, [[2.0, 1.0, 1.0]] * 3, atol=1e-9)
    assert "(p50 wait 2.00, obs_policy 1.00, send 1.00 ms)" in report.latency_line()
