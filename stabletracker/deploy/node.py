"""The fly loop: vehicle state and target in, policy, SET_ATTITUDE_TARGET out, faults handled.

All I/O goes through a :class:`Link` (the pymavlink one is ``deploy/mavlink.py``), time through
a clock, so tests drive the node without sockets. One cycle, on a vehicle state sample: build
the training observation, run the policy, check the action, map it to normalised thrust + FRD
body rates, send, log. In real time the node acts on the first state at or after each control
tick (``ctrl_dt_s`` of the policy's training); ``lockstep`` acts on every state (a stand-in
vehicle that waits for each setpoint before it steps).

Phases: ``prestream`` (setpoints stream, PX4 needs > 2 Hz of them before it accepts OFFBOARD),
then, after ``prestream_s``, the OFFBOARD and ARM commands if asked, ``flying``; ``stopped``
after a fault, the flight duration or Ctrl-C. Every stop sends one safe command (none when no
vehicle state was ever received: there is no vehicle to command) and no rate setpoint after it
(the faults latch: a person re-engages). ``stabletracker fly`` exits with the stop's code
(:data:`EXIT_CODES`, the table of docs/deploy.md):

| stop | safe command | exit code |
|---|---|---|
| vehicle state older than ``stale_odometry_ms`` | ``failsafe`` (hold, or land) | 3 |
| a non-finite observation or action (checked before anything is sent) | ``failsafe`` | 4 |
| target older than ``stale_target_ms`` | hold | 5 |
| flight duration reached, Ctrl-C | hold | 0 |
| no vehicle state or target within ``wait_s`` (then a StableTrackerError) | ``failsafe`` / hold | 2 |
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from stabletracker.deploy.log import FlightLog
from stabletracker.deploy.policy import PolicyController
from stabletracker.deploy.samples import TargetSample, VehicleSample
from stabletracker.errors import ConfigError, StableTrackerError

SAFE_COMMANDS = ("hold", "land")
# The exit code of `stabletracker fly` per kind of stop: 0 for the ends a user asks for, one code
# per failsafe so that a script supervising the flight can tell them apart; 2 is the CLI's code
# for a user error, which "nothing received within --wait-s" also raises.
EXIT_CODES = {"end": 0, "nothing_received": 2, "stale_state": 3, "non_finite": 4, "stale_target": 5}
# One cycle's latency in parts (ms; they add up to it): from the state's arrival to the cycle's
# start (the fault checks and any other samples of the same read), the observation and the policy
# (one graph, deploy/policy.py), and the checks, thrust map and send of the setpoint.
STAGES = ("wait", "obs_policy", "send")


class Link(Protocol):
    """The node's I/O."""

    def poll(self, timeout_s: float) -> list[VehicleSample | TargetSample]:
        """Samples that arrived, waiting up to ``timeout_s`` for the first."""
        ...

    def send_rates(self, answer_usec: int, thrust: float, rates_frd_radps: np.ndarray) -> None:
        """SET_ATTITUDE_TARGET; ``answer_usec`` is the stamp of the state it answers."""
        ...

    def command(self, name: str) -> None:
        """One of "offboard", "arm", "hold", "land"."""
        ...


@dataclass(frozen=True)
class FlyConfig:
    stale_odometry_ms: float = 200.0  # older vehicle state: stop, failsafe
    stale_target_ms: float = 500.0  # older target: stop, hold
    failsafe: str = "hold"  # safe command on stale odometry or a non-finite action: hold or land
    prestream_s: float = 1.0  # setpoints streamed before OFFBOARD/ARM are sent
    offboard: bool = False  # send the OFFBOARD mode switch after the pre-stream
    arm: bool = False  # send ARM after the pre-stream
    lockstep: bool = False  # act on every state sample (stand-in vehicle), not at the control rate
    duration_s: float | None = None  # vehicle time flown after the pre-stream, then hold (None: until stopped)
    wait_s: float = 10.0  # for the first vehicle state and target, then an error

    def __post_init__(self) -> None:
        if self.failsafe not in SAFE_COMMANDS:
            raise ConfigError(f"failsafe must be one of {', '.join(SAFE_COMMANDS)}, got '{self.failsafe}'")
        for key in ("stale_odometry_ms", "stale_target_ms", "wait_s"):
            if not 0 < getattr(self, key) < math.inf:
                raise ConfigError(f"{key} must be > 0 and finite, got {getattr(self, key)}")
        if not 0 <= self.prestream_s < math.inf:
            raise ConfigError(f"prestream_s must be >= 0 and finite, got {self.prestream_s}")
        if self.duration_s is not None and not 0 < self.duration_s < math.inf:
            raise ConfigError(f"duration_s must be > 0 and finite, got {self.duration_s}")


@dataclass
class FlyReport:
    cycles: int
    stop_reason: str
    safe_command: str  # "" when none was sent (no vehicle state was ever received)
    latency_ms: np.ndarray  # (cycles,) state received -> setpoint sent
    exit_code: int = 0  # EXIT_CODES of the stop
    stages_ms: np.ndarray | None = None  # (cycles, len(STAGES)) the latency in its parts

    def stop_line(self) -> str:
        sent = f"vehicle sent {self.safe_command.upper()}" if self.safe_command else NOTHING_SENT
        return f"stopped: {self.stop_reason}; {sent}"

    def latency_line(self) -> str:
        if not len(self.latency_ms):
            return "no control cycles"
        p50, p99 = np.percentile(self.latency_ms, [50, 99])
        line = f"{self.cycles} cycles, loop latency (state in -> setpoint out) p50 {p50:.2f} ms, p99 {p99:.2f} ms"
        if self.stages_ms is not None and len(self.stages_ms):
            parts = np.percentile(self.stages_ms, 50, axis=0)
            line += " (p50 " + ", ".join(f"{n} {v:.2f}" for n, v in zip(STAGES, parts, strict=True)) + " ms)"
        return line


NOTHING_SENT = "no vehicle state was ever received, so no command was sent"


class FlyNode:
    """See the module docstring. ``say`` prints the node's log lines (default: stderr)."""

    def __init__(
        self, controller: PolicyController, link: Link, cfg: FlyConfig | None = None, log: FlightLog | None = None,
        clock: Callable[[], float] = time.perf_counter, say: Callable[[str], None] | None = None,
    ) -> None:  # fmt: skip
        self.controller, self.link, self.cfg, self.log, self.clock = controller, link, cfg or FlyConfig(), log, clock
        self.say = say or (lambda line: print(line, file=sys.stderr, flush=True))
        self.phase = "prestream"
        self.vehicle: VehicleSample | None = None
        self.target: TargetSample | None = None
        self._target_vel = np.zeros(3)
        self._latency_ms: list[float] = []
        self._stages_ms: list[tuple[float, ...]] = []
        self._tick_s = -math.inf  # the next control tick, node clock s
        self._prestream_start_s: float | None = None
        self._flight_start_usec: int | None = None
        self.stop_reason, self.safe_command, self.exit_code = "", "", 0

    # ----------------------------------------------------------------- the loop
    def run(self, poll_s: float = 0.002) -> FlyReport:
        """Until a stop (fault, duration, Ctrl-C); the vehicle is left in the safe command's mode."""
        start_s = self.clock()
        try:
            while self.phase != "stopped":
                for sample in self.link.poll(poll_s):
                    self.handle(sample)
                    if self.phase == "stopped":
                        break
                self.check_faults(start_s)
        except KeyboardInterrupt:
            self.stop("interrupted (Ctrl-C)", "hold", "end")
        return self.report()

    def report(self) -> FlyReport:
        return FlyReport(len(self._latency_ms), self.stop_reason, self.safe_command, np.array(self._latency_ms),
                         self.exit_code, np.array(self._stages_ms).reshape(-1, len(STAGES)))  # fmt: skip

    def handle(self, sample: VehicleSample | TargetSample) -> None:
        if self.phase == "stopped":
            return
        if isinstance(sample, TargetSample):
            self._on_target(sample)
            return
        self.vehicle = sample
        if self.target is None:
            return  # nothing to track yet (a missing target is a fault after wait_s)
        self.check_faults()  # a stale target is never flown on
        due = self.cfg.lockstep or sample.recv_s >= self._tick_s - 0.25 * self.controller.ctrl_dt_s
        if self.phase != "stopped" and due:
            self._cycle(sample)

    def _on_target(self, sample: TargetSample) -> None:
        prev, self.target = self.target, sample
        if sample.vel_ned_mps is not None:
            self._target_vel = np.asarray(sample.vel_ned_mps, dtype=np.float64)
        elif prev is not None and sample.time_s > prev.time_s:  # a detector without velocity
            self._target_vel = (sample.pos_ned_m - prev.pos_ned_m) / (sample.time_s - prev.time_s)

    def _cycle(self, vehicle: VehicleSample) -> None:
        assert self.target is not None
        start_s = self.clock()
        # Control ticks one period apart; a state up to a quarter period early or late is on time
        # (message jitter), a later one (or the first) restarts the ticks from itself.
        dt_s = self.controller.ctrl_dt_s
        if vehicle.recv_s - self._tick_s > 0.25 * dt_s:
            self._tick_s = vehicle.recv_s
        self._tick_s += dt_s
        obs, action = self.controller.step(vehicle, self.target, self._target_vel)
        policy_done_s = self.clock()
        if not np.all(np.isfinite(obs)):  # a NaN/inf in a state or target sample: its action is never sent
            bad = np.flatnonzero(~np.isfinite(obs)).tolist()
            self.stop(f"non-finite observation (entries {bad} of {obs.size}, from the vehicle state or the target)",
                      self.cfg.failsafe, "non_finite")  # fmt: skip
            return
        if not np.all(np.isfinite(action)):
            self.stop(f"non-finite action {action.tolist()} (the policy's output)", self.cfg.failsafe, "non_finite")
            return
        thrust, rates_frd = self.controller.thrust_map.setpoint(action)
        self.link.send_rates(vehicle.time_usec, thrust, rates_frd)
        sent_s = self.clock()
        marks = (vehicle.recv_s, start_s, policy_done_s, sent_s)
        stages_ms = tuple((b - a) * 1e3 for a, b in zip(marks[:-1], marks[1:], strict=True))
        latency_ms = (sent_s - vehicle.recv_s) * 1e3
        self._latency_ms.append(latency_ms)
        self._stages_ms.append(stages_ms)
        if self.log is not None:
            self.log.cycle(vehicle.time_usec * 1e-6, self.phase, obs, action, thrust, rates_frd, latency_ms,
                           dict(zip(STAGES, stages_ms, strict=True)))  # fmt: skip
        self._advance_phase(vehicle)

    def _advance_phase(self, vehicle: VehicleSample) -> None:
        now = self.clock()
        if self.phase == "prestream":
            if self._prestream_start_s is None:
                self._prestream_start_s = now
            if now - self._prestream_start_s >= self.cfg.prestream_s:
                for name, wanted in (("offboard", self.cfg.offboard), ("arm", self.cfg.arm)):
                    if wanted:
                        self.link.command(name)
                        self.event(f"sent {name.upper()}")
                self.phase, self._flight_start_usec = "flying", vehicle.time_usec
                self.controller.reset_memory()  # engaged: the policy's history starts from here
        elif self.cfg.duration_s is not None and self._flight_start_usec is not None:
            if (vehicle.time_usec - self._flight_start_usec) * 1e-6 >= self.cfg.duration_s - 1e-9:
                self.stop(f"flight duration {self.cfg.duration_s:g} s reached", "hold", "end")

    def check_faults(self, start_s: float | None = None) -> None:
        """Stale vehicle state or target (and, given the node's ``start_s``, nothing at all within
        ``wait_s``)."""
        if self.phase == "stopped":
            return
        now, c = self.clock(), self.cfg
        if self.vehicle is None or self.target is None:
            if start_s is not None and now - start_s > c.wait_s:
                missing = "vehicle state" if self.vehicle is None else "target"
                # HOLD reaches a vehicle that reported its state but had no target; without a
                # state there is no vehicle to command (stop() sends nothing then).
                self.stop(f"no {missing} within {c.wait_s:g} s", "hold", "nothing_received")
                raise StableTrackerError(f"no {missing} received within {c.wait_s:g} s")
            return
        odom_age_ms = (now - self.vehicle.recv_s) * 1e3
        if odom_age_ms > c.stale_odometry_ms:
            # One decimal: an age just past the limit must not read as equal to it ("250 ms > 250 ms").
            self.stop(f"vehicle state stale ({odom_age_ms:.1f} ms > {c.stale_odometry_ms:g} ms)", c.failsafe,
                      "stale_state")  # fmt: skip
            return
        target_age_ms = (now - self.target.recv_s) * 1e3
        if target_age_ms > c.stale_target_ms:
            self.stop(f"target lost ({target_age_ms:.1f} ms > {c.stale_target_ms:g} ms)", "hold", "stale_target")

    def stop(self, reason: str, safe_command: str, kind: str) -> None:
        """No rate setpoint after this; one safe command, logged; ``kind`` of :data:`EXIT_CODES`.
        Without a vehicle state ever received nothing is sent (a udpin link has no address to send
        to) and the log says so, rather than claim a command no vehicle got."""
        if self.phase == "stopped":
            return
        self.phase, self.stop_reason, self.exit_code = "stopped", reason, EXIT_CODES[kind]
        if self.vehicle is None:
            self.event(f"STOP: {reason}; {NOTHING_SENT}")
            return
        self.safe_command = safe_command
        self.link.command(safe_command)
        self.event(f"STOP: {reason}; rate setpoints stopped, sent {safe_command.upper()}")

    def event(self, line: str) -> None:
        self.say(f"fly: {line}")
        if self.log is not None:
            self.log.event(line)
