"""The fly node's rules pinned by hand values (stabletracker/deploy/node.py): the config's one-line
refusals, the report's lines, the default log printer, the run loop, the control ticks, the flight
duration and the fault thresholds at and just inside their bounds. A fake controller (a fixed
observation and action, a 0.25 s control period: every time below is exact in binary) keeps each
test free of the policy and its float rounding."""

import math

import numpy as np
import pytest
from test_node import Clock  # a settable clock at 100 s

from stabletracker.deploy.node import FlyConfig, FlyNode, FlyReport
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.errors import ConfigError, StableTrackerError

OBS = (np.arange(18) / 8).astype(np.float32)
ACTION = np.array([0.5, -0.25, 0.125, 0.0], np.float32)


class FakeThrustMap:
    def setpoint(self, action):
        return 0.5 + float(action[0]) / 4, np.asarray(action[1:], np.float64) * 2


class FakeController:
    """What the node uses of a PolicyController; records the target velocity of each step."""

    def __init__(self, dt_s: float = 0.25) -> None:
        self.ctrl_dt_s, self.thrust_map, self.target_vels, self.resets = dt_s, FakeThrustMap(), [], 0

    def step(self, vehicle, target, target_vel):
        self.target_vels.append(target_vel)
        return OBS.copy(), ACTION.copy()

    def reset_memory(self):
        self.resets += 1


class ScriptLink:
    """Hands out ``batches`` one per poll (an exception is raised); then silence: each poll waits
    its whole timeout (the fake clock advances by it), and after ``guard`` silent polls a Ctrl-C
    ends a loop that would otherwise never stop."""

    def __init__(self, clock: Clock, batches=(), guard: int = 5000) -> None:
        self.clock, self.batches, self.guard = clock, list(batches), guard
        self.sent: list[tuple] = []
        self.timeouts: list[float] = []

    def poll(self, timeout_s):
        self.timeouts.append(timeout_s)
        if self.batches:
            batch = self.batches.pop(0)
            if isinstance(batch, BaseException):
                raise batch
            return batch
        self.guard -= 1
        if self.guard < 0:
            raise KeyboardInterrupt
        self.clock.t += timeout_s
        return []

    def send_rates(self, answer_usec, thrust, rates_frd_radps):
        self.sent.append(("rates", answer_usec, thrust, tuple(rates_frd_radps)))

    def command(self, name):
        self.sent.append(("command", name))

    def stamps(self) -> list[int]:
        return [s[1] for s in self.sent if s[0] == "rates"]

    def commands(self) -> list[str]:
        return [s[1] for s in self.sent if s[0] == "command"]


def vehicle(recv_s: float, usec: int | None = None) -> VehicleSample:
    """A state received at ``recv_s``; its stamp is the time since 100 s unless given."""
    usec = round((recv_s - 100.0) * 1e6) if usec is None else usec
    return VehicleSample(recv_s, usec, np.array([0.0, 0.0, -1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))


def target(recv_s: float, t_s: float = 0.0, vel=(0.0, 0.0, 0.0)) -> TargetSample:
    return TargetSample(recv_s, t_s, np.array([3.0, 0.0, -1.0]), None if vel is None else np.array(vel))


def node(batches=(), **cfg) -> tuple[FlyNode, ScriptLink, Clock]:
    clock, lines = Clock(), []
    link = ScriptLink(clock, batches)
    n = FlyNode(FakeController(), link, FlyConfig(**cfg), clock=clock, say=lines.append)
    n.lines = lines
    return n, link, clock


def feed(n: FlyNode, clock: Clock, recvs) -> None:
    """Each state handled at the moment it arrives."""
    for r in recvs:
        clock.t = r
        n.handle(vehicle(r))


# ------------------------------------------------------------------ FlyConfig's refusals
def test_config_refuses_an_unknown_failsafe_naming_the_choices() -> None:
    with pytest.raises(ConfigError) as err:
        FlyConfig(failsafe="crash")
    assert str(err.value) == "failsafe must be one of hold, land, got 'crash'"


@pytest.mark.parametrize("key", ["stale_odometry_ms", "stale_target_ms", "wait_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_config_refuses_a_limit_that_is_not_positive_and_finite(key, value) -> None:
    with pytest.raises(ConfigError) as err:
        FlyConfig(**{key: value})
    assert str(err.value) == f"{key} must be > 0 and finite, got {value}"


@pytest.mark.parametrize("value", [-0.5, math.inf])
def test_config_refuses_a_prestream_that_is_negative_or_infinite(value) -> None:
    with pytest.raises(ConfigError) as err:
        FlyConfig(prestream_s=value)
    assert str(err.value) == f"prestream_s must be >= 0 and finite, got {value}"
    assert FlyConfig(prestream_s=0.0).prestream_s == 0.0  # no pre-stream at all is allowed


@pytest.mark.parametrize("value", [0.0, -2.0, math.inf])
def test_config_refuses_a_duration_that_is_not_positive_and_finite(value) -> None:
    with pytest.raises(ConfigError) as err:
        FlyConfig(duration_s=value)
    assert str(err.value) == f"duration_s must be > 0 and finite, got {value}"


# ------------------------------------------------------------------ FlyReport's lines
def test_latency_line_of_no_cycles() -> None:
    assert FlyReport(0, "why", "hold", np.array([])).latency_line() == "no control cycles"


def test_latency_line_gives_p50_p99_and_the_median_parts_by_hand() -> None:
    # latencies 1..4 ms: p50 2.5, p99 3.97 (numpy's linear percentile); parts' medians 1, 1.5, 2.5
    stages = np.array([[0.5, 1.0, 2.0], [1.5, 2.0, 3.0], [0.5, 1.0, 2.0], [1.5, 2.0, 3.0]])
    report = FlyReport(4, "why", "hold", np.array([1.0, 2.0, 3.0, 4.0]), 0, stages)
    assert report.latency_line() == ("4 cycles, loop latency (state in -> setpoint out) p50 2.50 ms, p99 3.97 ms "
                                     "(p50 wait 1.00, obs_policy 1.50, send 2.50 ms)")  # fmt: skip


def test_latency_line_without_recorded_parts() -> None:
    """A report built without its parts (stages_ms defaults to None) still gives the latency line."""
    report = FlyReport(2, "why", "hold", np.array([1.0, 3.0]))
    assert report.latency_line() == "2 cycles, loop latency (state in -> setpoint out) p50 2.00 ms, p99 2.98 ms"


def test_report_before_any_stop_says_no_stop_yet() -> None:
    n, link, clock = node()
    n.handle(target(clock.t))
    n.handle(vehicle(clock.t))
    report = n.report()
    assert link.stamps() == [0] and report.cycles == 1
    assert (report.stop_reason, report.safe_command, report.exit_code) == ("", "", 0)


# ------------------------------------------------------------------ the default log printer
def test_without_say_the_node_prints_its_lines_to_stderr(capsys) -> None:
    clock = Clock()
    n = FlyNode(FakeController(), ScriptLink(clock), FlyConfig(), clock=clock)
    n.stop("why", "hold", "end")
    out, err = capsys.readouterr()
    assert out == ""
    assert err == "fly: STOP: why; no vehicle state was ever received, so no command was sent\n"


# ------------------------------------------------------------------ the run loop
def test_run_waits_for_samples_in_short_polls_so_a_silent_vehicle_is_caught_at_once() -> None:
    """Each poll waits at most 2 ms: a vehicle that falls silent is found stale within a poll of
    the limit, not a second later."""
    n, link, clock = node([[target(100.0), vehicle(100.0)]], stale_odometry_ms=200)
    report = n.run()
    assert set(link.timeouts) == {0.002}
    assert report.exit_code == 3 and report.stop_reason == "vehicle state stale (202.0 ms > 200 ms)"
    assert link.stamps() == [0] and link.commands() == ["hold"]


def test_run_raises_when_nothing_arrives_within_wait_s() -> None:
    n, link, clock = node(wait_s=1.0)
    with pytest.raises(StableTrackerError, match=r"^no vehicle state received within 1 s$"):
        n.run()
    assert 101.0 < clock.t < 101.01 and n.exit_code == 2 and link.sent == []


def test_run_handles_every_sample_of_one_poll() -> None:
    """A target and a state read in the same poll: both are handled, the state is flown on."""
    n, link, _ = node([[target(100.0), vehicle(100.0)], KeyboardInterrupt()])
    report = n.run()
    assert link.stamps() == [0] and link.commands() == ["hold"]
    assert report.cycles == 1 and report.stop_reason == "interrupted (Ctrl-C)" and report.exit_code == 0


def test_run_returns_the_report_of_a_stop_inside_a_poll() -> None:
    """A stale target found while handling a state: run() returns that stop's report, the later
    state of the same poll is not flown."""
    n, link, _ = node([[target(99.0), vehicle(100.0), vehicle(100.0, 30_000)]])
    report = n.run()
    assert isinstance(report, FlyReport)
    assert report.exit_code == 5 and report.stop_reason == "target lost (1000.0 ms > 500 ms)"
    assert link.sent == [("command", "hold")] and report.cycles == 0


# ------------------------------------------------------------------ control ticks (period 0.25 s)
def test_a_state_a_quarter_period_early_is_on_time() -> None:
    n, link, clock = node(stale_odometry_ms=2000, stale_target_ms=2000)
    n.handle(target(100.0))
    feed(n, clock, [100.0, 100.1875])  # next tick 100.25; 100.1875 is exactly a quarter period early
    assert link.stamps() == [0, 187_500]


def test_a_state_a_quarter_period_late_keeps_the_ticks() -> None:
    n, link, clock = node(stale_odometry_ms=2000, stale_target_ms=2000)
    n.handle(target(100.0))
    # 100.3125 is exactly a quarter period late for the 100.25 tick: on time, the next tick is
    # 100.5, so 100.45 (within a quarter period of it) is flown too
    feed(n, clock, [100.0, 100.3125, 100.45])
    assert link.stamps() == [0, 312_500, 450_000]


def test_a_state_more_than_a_quarter_period_late_restarts_the_ticks() -> None:
    n, link, clock = node(stale_odometry_ms=2000, stale_target_ms=2000)
    n.handle(target(100.0))
    # 100.375 is half a period late: the ticks restart from it (next 100.625), so 100.5 is early
    feed(n, clock, [100.0, 100.375, 100.5, 100.625])
    assert link.stamps() == [0, 375_000, 625_000]


# ------------------------------------------------------------------ engage and the flight duration
def test_engage_sends_and_logs_offboard_then_arm() -> None:
    n, link, clock = node(prestream_s=0.0, offboard=True, arm=True)
    n.handle(target(clock.t))
    n.handle(vehicle(clock.t))
    assert link.sent[1:] == [("command", "offboard"), ("command", "arm")]
    assert n.lines == ["fly: sent OFFBOARD", "fly: sent ARM"] and n.phase == "flying"


def test_the_duration_counts_from_the_engage_stamp_not_from_zero() -> None:
    n, link, _ = node(prestream_s=0.0, lockstep=True, duration_s=0.09)
    n.handle(target(100.0))
    for k in range(6):  # vehicle time starts at 10 s
        n.handle(vehicle(100.0, 10_000_000 + 30_000 * k))
    assert link.stamps() == [10_000_000, 10_030_000, 10_060_000, 10_090_000] and link.commands() == ["hold"]
    assert n.stop_reason == "flight duration 0.09 s reached"


def test_a_duration_reached_exactly_ends_the_flight() -> None:
    # 90000 us * 1e-6 equals 0.090000001 - 1e-9 exactly: the flight ends on that state
    n, link, _ = node(prestream_s=0.0, lockstep=True, duration_s=0.090000001)
    n.handle(target(100.0))
    for k in range(6):
        n.handle(vehicle(100.0, 30_000 * k))
    assert link.stamps() == [0, 30_000, 60_000, 90_000] and link.commands() == ["hold"]


# ------------------------------------------------------------------ the fault checks
def test_nothing_received_is_no_fault_until_wait_s_has_passed() -> None:
    n, link, clock = node(wait_s=1.0)
    clock.t = 100.5
    n.check_faults(100.0)
    clock.t = 101.0  # exactly wait_s: not yet
    n.check_faults(100.0)
    assert n.phase == "prestream" and link.sent == [] and n.lines == []
    clock.t = 101.25
    with pytest.raises(StableTrackerError, match="no vehicle state received within 1 s"):
        n.check_faults(100.0)


def test_no_target_within_wait_s_holds_even_with_land_as_failsafe() -> None:
    """docs: nothing within wait_s -> failsafe / hold: with a vehicle heard it is told to hold."""
    n, link, clock = node(wait_s=1.0, failsafe="land")
    n.handle(vehicle(100.0))
    clock.t = 102.0
    with pytest.raises(StableTrackerError, match="no target received within 1 s"):
        n.check_faults(100.0)
    assert link.sent == [("command", "hold")] and n.safe_command == "hold"
    assert n.lines == ["fly: STOP: no target within 1 s; rate setpoints stopped, sent HOLD"]


STALE_CASES = [(200, 0.1999, False), (250, 0.25, False), (250, 0.2501, True)]


@pytest.mark.parametrize(("limit_ms", "age_s", "stale"), STALE_CASES)
def test_vehicle_state_is_stale_only_when_older_than_the_limit(limit_ms, age_s, stale) -> None:
    """199.9 ms is inside a 200 ms limit, exactly 250 ms is not older than 250 ms, 250.1 ms is."""
    n, link, clock = node(stale_odometry_ms=limit_ms)
    n.handle(target(100.0))
    n.handle(vehicle(100.0))
    clock.t = 100.0 + age_s
    n.handle(target(clock.t))
    n.check_faults(0.0)
    assert (n.phase == "stopped") == stale and link.commands() == (["hold"] if stale else [])
    if stale:
        assert n.stop_reason == "vehicle state stale (250.1 ms > 250 ms)" and n.exit_code == 3


@pytest.mark.parametrize(("age_s", "lost"), [(0.4999, False), (0.5, False), (0.5001, True)])
def test_target_is_lost_only_when_older_than_the_limit(age_s, lost) -> None:
    n, link, clock = node(stale_target_ms=500)
    n.handle(target(100.0))
    feed(n, clock, [100.0 + age_s])  # a fresh state; the fault check runs before its cycle
    assert (n.phase == "stopped") == lost and link.commands() == (["hold"] if lost else [])
    assert link.stamps() == ([] if lost else [round(age_s * 1e6)])


def test_a_stopped_node_checks_no_faults() -> None:
    """The stop latches: after a Ctrl-C with nothing heard, a later check past wait_s neither
    raises nor changes the stop."""
    n, link, clock = node([KeyboardInterrupt()], wait_s=1.0)
    report = n.run()
    clock.t += 20.0
    n.check_faults(100.0)
    assert report.stop_reason == n.stop_reason == "interrupted (Ctrl-C)" and n.exit_code == 0 and link.sent == []


def test_a_second_stop_sends_nothing_and_keeps_the_first() -> None:
    n, link, clock = node()
    n.handle(target(clock.t))
    n.handle(vehicle(clock.t))
    n.stop("first", "hold", "end")
    n.stop("second", "land", "stale_state")
    assert link.commands() == ["hold"] and n.stop_reason == "first" and n.exit_code == 0
    assert n.lines == ["fly: STOP: first; rate setpoints stopped, sent HOLD"]
