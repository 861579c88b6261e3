"""Command line: ``stabletracker eval | bench | demo``.

Every user mistake (bad argument, missing or malformed file, invalid config) prints one line
``error: ...`` and exits with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from stabletracker.errors import StableTrackerError

BUILTIN_POLICIES = ("follower",)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own code)
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _load_policy(name: str):
    from stabletracker.baselines.follower import FollowerPolicy

    if name == "follower":
        return FollowerPolicy()
    raise StableTrackerError(f"unknown policy '{name}' (built-in: {', '.join(BUILTIN_POLICIES)})")


def _print_table(doc: dict) -> None:
    print(f"policy: {doc['policy']}")
    head = f"{'trajectory':>12} {'speed':>6} {'dist':>5} {'persp':>6} | {'|e_H|':>6} {'|e_V|':>6} {'|e_d|':>6} | " \
           f"{'sd e_H':>6} {'sd e_V':>6} {'sd e_d':>6} | {'lost':>6}"
    print(head)
    print("-" * len(head))
    for r in doc["runs"]:
        m, s = r["mae"], r["std"]
        print(f"{r['trajectory'][-12:]:>12} {r['speed']:>6.2f} {r['distance']:>5.2f} {r['perspective_deg']:>6.0f} | "
              f"{m['e_H']:>6.3f} {m['e_V']:>6.3f} {m['e_d']:>6.3f} | "
              f"{s['e_H']:>6.3f} {s['e_V']:>6.3f} {s['e_d']:>6.3f} | {100 * r['lost_fraction']:>5.1f}%")


def cmd_eval(args: argparse.Namespace) -> int:
    from stabletracker.evaluation.rollout import RunSpec, evaluate

    policy = _load_policy(args.policy)
    specs = [RunSpec(t, args.speed, args.distance, args.perspective, args.duration)
             for t in args.trajectory]
    result = evaluate(policy, specs, seed=args.seed)
    doc = {"policy": args.policy, "runs": result.summary()}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        _print_table(doc)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from stabletracker.bench import run_benchmark

    modes = (False,) if args.no_compile else (False, True)
    run_benchmark(sizes=args.agents, substeps=args.substeps, compile_modes=modes)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from stabletracker.evaluation.rollout import RunSpec, evaluate

    print("StableTracker demo: the geometric follower on the evaluation loops (30 s each, d = 3 m)")
    specs = [RunSpec(t, v, 3.0, 0.0, 30.0) for t in ("circle", "8", "B", "D") for v in (1.5, 3.0)]
    result = evaluate(_load_policy("follower"), specs, seed=args.seed)
    _print_table({"policy": "follower", "runs": result.summary()})
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="stabletracker", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    e = sub.add_parser("eval", help="closed-loop evaluation with image-plane metrics")
    e.add_argument("--policy", default="follower", help="follower (more in later releases)")
    e.add_argument("--trajectory", nargs="+", default=["8"],
                   help="one or more of 8, B, D, circle, or a CSV path with columns t,x,y,z")
    e.add_argument("--speed", type=float, default=1.5, help="target speed, m/s")
    e.add_argument("--distance", type=float, default=3.0, help="desired distance d, m")
    e.add_argument("--perspective", type=float, default=0.0,
                   help="start clock angle around the target, deg (0 front, 90 left, 180 behind)")
    e.add_argument("--duration", type=float, default=30.0, help="run length, s")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true", help="print one JSON document")
    e.set_defaults(func=cmd_eval)

    b = sub.add_parser("bench", help="simulator throughput (agent-steps/s)")
    b.add_argument("--agents", type=int, nargs="+", default=[256, 4096])
    b.add_argument("--substeps", type=int, default=6)
    b.add_argument("--no-compile", action="store_true", help="eager only")
    b.set_defaults(func=cmd_bench)

    d = sub.add_parser("demo", help="the README's main job on built-in defaults")
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except StableTrackerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
