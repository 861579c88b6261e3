"""Library entry points of ``stabletracker fly`` and ``stabletracker sim-vehicle``."""

from __future__ import annotations

from pathlib import Path

from stabletracker.deploy.log import FlightLog
from stabletracker.deploy.mavlink import MavlinkLink
from stabletracker.deploy.node import FlyConfig, FlyNode, FlyReport
from stabletracker.deploy.policy import PolicyController
from stabletracker.deploy.vehicle import SimVehicle, VehicleConfig, VehicleResult
from stabletracker.evaluation.spec import RunSpec, build_target


def fly(policy: str, url: str, cfg: FlyConfig, target: str = "mavlink:2", runtime: str = "torch",
        distance_m: float = 3.0, hover_throttle: float | None = None, log_path: str | Path | None = None,
        state_messages: str = "odometry", origin: tuple[float, float, float] | None = None) -> FlyReport:  # fmt: skip
    """Load ``policy``, connect to ``url`` and fly until a stop (node.py); the report's latency is
    the node's own measurement."""
    controller = PolicyController(policy, runtime, distance_m, hover_throttle)
    link = MavlinkLink(url, target, state_messages=state_messages, origin=origin)
    log = FlightLog(log_path) if log_path else None
    try:
        return FlyNode(controller, link, cfg, log).run()
    finally:
        link.close()
        if log is not None:
            log.close()


def serve_vehicle(url: str, trajectory: str = "circle", speed_mps: float = 1.5, duration_s: float = 20.0,
                  distance_m: float = 3.0, cfg: VehicleConfig | None = None) -> VehicleResult:  # fmt: skip
    """Run the stand-in vehicle on one scripted run (vehicle.py) until it ends."""
    spec = RunSpec(trajectory, speed_mps, distance_m=distance_m, duration_s=duration_s)
    build_target(spec)  # an unknown trajectory is a one-line error before the socket opens
    return SimVehicle(url, spec, cfg=cfg).run()
