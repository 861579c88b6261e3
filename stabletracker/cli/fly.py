"""``stabletracker fly``: a shipped policy flying a PX4 vehicle in offboard mode over MAVLink
(stabletracker/deploy, docs/deploy.md)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    f = sub.add_parser("fly", help="fly a policy on a PX4 vehicle over MAVLink (offboard body rates)",
                       description="Exit code: 0 at the flight's end (--duration-s, Ctrl-C), 3 on stale vehicle "
                       "state, 4 on a non-finite observation or action, 5 on a lost target, 2 on a user error or "
                       "nothing received within --wait-s (docs/deploy.md).")  # fmt: skip
    f.add_argument("--policy", required=True, help="policy.pt, checkpoint.pt or a run folder")
    f.add_argument("--connect", required=True, help="pymavlink URL, e.g. udpin:127.0.0.1:14540")
    f.add_argument("--target", default="mavlink:2", help="mavlink:SYSID, follow_target or udp:HOST:PORT (JSON lines)")
    f.add_argument("--runtime", choices=("torch", "onnx"), default="torch", help="run the policy in torch or ONNX")
    f.add_argument("--distance-m", type=float, default=3.0, help="desired distance to the target, m")
    f.add_argument("--hover-throttle", type=float, help="normalised thrust that hovers (PX4 MPC_THR_HOVER); "
                   "default 1 / thrust-to-weight of the policy's airframe")  # fmt: skip
    f.add_argument("--arm", action="store_true", help="send ARM after the pre-stream")
    f.add_argument("--offboard", action="store_true", help="switch to OFFBOARD after the pre-stream")
    f.add_argument("--prestream-s", type=float, default=1.0, help="setpoints streamed before OFFBOARD/ARM, s")
    f.add_argument("--stale-odometry-ms", type=float, default=200.0, help="older vehicle state: stop + failsafe")
    f.add_argument("--stale-target-ms", type=float, default=500.0, help="older target: stop + hold")
    f.add_argument("--failsafe", choices=("hold", "land"), default="hold", help="on stale state or a bad action")
    f.add_argument("--state-messages", choices=("odometry", "split"), default="odometry",
                   help="ODOMETRY, or LOCAL_POSITION_NED + ATTITUDE_QUATERNION")  # fmt: skip
    f.add_argument("--origin", help="LAT,LON,ALT of local NED for geodetic targets (default: GPS_GLOBAL_ORIGIN)")
    f.add_argument("--duration-s", type=float, help="fly this long (vehicle time) after the pre-stream, then hold")
    f.add_argument("--lockstep", action="store_true", help="act on every state (the lock-stepped sim-vehicle)")
    f.add_argument("--wait-s", type=float, default=10.0, help="wait this long for the first state and target")
    f.add_argument("--log", help="write every cycle (observation, action, latency) to this JSON-lines file")
    f.add_argument("--force", action="store_true", help="replace the --log file if it exists")
    f.set_defaults(func=run, output_files={"log": "--log"})


def _origin(text: str | None) -> tuple[float, float, float] | None:
    from stabletracker.errors import ConfigError

    if text is None:
        return None
    from stabletracker.config import parse_finite_float

    try:
        lat, lon, alt = (parse_finite_float(x) for x in text.split(","))
    except ValueError:  # not three numbers, or one of them inf/nan
        raise ConfigError(f"--origin must be LAT,LON,ALT, three finite numbers, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and abs(alt) <= 1e5):
        raise ConfigError(f"--origin: need -90 <= LAT <= 90 deg, -180 <= LON <= 180 deg and |ALT| <= 100000 m, "
                          f"got {text!r}")
    return lat, lon, alt


def run(args: argparse.Namespace) -> int:
    from stabletracker.deploy.node import FlyConfig
    from stabletracker.deploy.run import fly
    from stabletracker.runtime import configure_process

    configure_process(threads=1)  # one observation per cycle: threads only add wake-up latency
    cfg = FlyConfig(
        stale_odometry_ms=args.stale_odometry_ms, stale_target_ms=args.stale_target_ms, failsafe=args.failsafe,
        prestream_s=args.prestream_s, offboard=args.offboard, arm=args.arm, lockstep=args.lockstep,
        duration_s=args.duration_s, wait_s=args.wait_s,
    )  # fmt: skip
    report = fly(args.policy, args.connect, cfg, args.target, args.runtime, args.distance_m, args.hover_throttle,
                 args.log, args.state_messages, _origin(args.origin))  # fmt: skip
    print(report.stop_line())
    print(report.latency_line())
    return report.exit_code  # 0 for a normal end, one code per failsafe (node.EXIT_CODES, docs/deploy.md)
