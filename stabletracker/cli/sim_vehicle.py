"""``stabletracker sim-vehicle``: our simulator as a MAVLink vehicle with a scripted target, a
stand-in for PX4 (stabletracker/deploy/vehicle.py, docs/deploy.md)."""

from __future__ import annotations

import argparse

from stabletracker.cli._args import run_seconds


def add_parser(sub) -> None:
    v = sub.add_parser("sim-vehicle", help="our simulator as a MAVLink vehicle for `fly` (a stand-in, not PX4)")
    v.add_argument("--connect", required=True, help="pymavlink URL, e.g. udpout:127.0.0.1:14540")
    v.add_argument("--trajectory", default="circle", help="the scripted target's path (as in eval)")
    v.add_argument("--speed", type=float, default=1.5, help="target speed, m/s")
    v.add_argument("--distance-m", type=float, default=3.0, help="start distance to the target, m")
    v.add_argument("--duration-s", type=run_seconds, default=20.0, help="scenario length, s (vehicle time)")
    v.add_argument("--realtime", action="store_true", help="real time (default: lock-stepped to the setpoints)")
    v.add_argument("--hover-throttle", type=float, help="the vehicle's hover throttle (default 1 / thrust-to-weight)")
    v.add_argument("--offboard-loss-s", type=float, default=0.5, help="real time: no setpoint this long -> hold")
    v.add_argument("--max-wall-s", type=float, default=600.0, help="give up after this long (wall clock), s")
    v.add_argument("--result", help="write the image-error series and their MAE to this JSON file")
    v.add_argument("--force", action="store_true", help="replace the --result file if it exists")
    v.set_defaults(func=run, output_files={"result": "--result"})


def run(args: argparse.Namespace) -> int:
    from stabletracker.deploy.run import serve_vehicle
    from stabletracker.deploy.vehicle import VehicleConfig
    from stabletracker.runtime import configure_process

    configure_process(threads=1)
    cfg = VehicleConfig(lockstep=not args.realtime, hover_throttle=args.hover_throttle,
                        offboard_loss_s=args.offboard_loss_s, max_wall_s=args.max_wall_s)  # fmt: skip
    res = serve_vehicle(args.connect, args.trajectory, args.speed, args.duration_s, args.distance_m, cfg)
    mae = res.mae()
    print(f"{res.steps} steps flown; modes: {' -> '.join(res.modes) or 'none'}")
    if mae:
        print(f"image errors MAE: e_H {mae['e_h']:.4f}, e_V {mae['e_v']:.4f}, e_d {mae['e_d']:.3f} m")
    if args.result:
        print(f"wrote {res.save(args.result)}")
    return 0
