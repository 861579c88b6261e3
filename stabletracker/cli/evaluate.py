"""``stabletracker eval``: closed-loop evaluation of one or more policies on a suite or a custom grid."""

from __future__ import annotations

import argparse
import sys

from stabletracker.cli._args import processes, run_seconds, seed
from stabletracker.cli._common import print_groups, print_table, run_condition_suite
from stabletracker.errors import StableTrackerError


def add_parser(sub) -> None:
    from stabletracker.evaluation.suites import SUITES

    e = sub.add_parser("eval", help="closed-loop evaluation with image-plane metrics")
    e.add_argument("--policy", action="append",
                   help="follower, planner, or a trained policy file / run folder of any algorithm; repeat it to "
                   "compare policies on identical runs (default: follower)")
    e.add_argument("--suite", choices=tuple(SUITES),
                   help="a named set of runs (docs/evaluation.md): paper (216), bar (168, the acceptance bar), quick "
                   "(12), accel, maneuver, validation / validation_bar / recovery / distance_step (held-out loops, for "
                   "choosing models), perception (realistic sensor), robust / robust_validation (9 real-flight "
                   "conditions, docs/robustness.md), agile (held-out drone-like manoeuvres)")
    e.add_argument("--sensor", help="ideal (privileged target state, the default) or realistic[,KEY=VALUE...]: "
                   "camera detector + Kalman filter + own-state noise (docs/perception.md)")
    e.add_argument("--sim", help="ours (the default) or rotorpy[,aero=on|off][,rates=ours|rotorpy]: fly the runs in "
                   "RotorPy, a second simulator with its aerodynamic model (docs/second_simulator.md)")
    e.add_argument("--perturb", action="append", metavar="KEY=VALUE", help="change the simulated vehicle or world "
                   "only (repeatable), e.g. mass_scale=1.2, command_delay_steps=2, wind_mps=3 (docs/robustness.md)")
    e.add_argument("--trajectory", nargs="+",
                   help="one or more of 8, B, D, circle, accel, maneuver, valK / tightK (held-out loops), or a "
                   "CSV path with columns t,x,y,z (default 8)")
    e.add_argument("--speed", type=float, nargs="+", help="target speed(s), m/s (default 1.5)")
    e.add_argument("--distance", type=float, nargs="+", help="desired distance(s) d, m (default 3)")
    e.add_argument("--perspective", type=float, nargs="+",
                   help="start clock angle(s) around the target, deg (0 front, 90 left, 180 behind; default 0)")
    e.add_argument("--duration", type=run_seconds, help="run length, s (default 30)")
    e.add_argument("--distance-schedule", help="change the desired distance in flight: T:D[,T:D...] (s:m), "
                   "e.g. 10:1.5,20:5 (response times are printed)")
    e.add_argument("--out", help="folder for eval.json and per-policy time series (POLICY.npz)")
    e.add_argument("--seed", type=seed, default=0)
    e.add_argument("--json", action="store_true", help="print one JSON document")
    e.add_argument("--force", action="store_true", help="replace the evaluation already in --out")
    e.add_argument("--workers", type=processes, default=1,
                   help="with --sim rotorpy: processes to spread its runs over (default 1; our simulator batches)")
    e.add_argument("--bar", action="store_true", help="also check the acceptance bar (evaluation/bar.py, with the "
                   "centring check) on these runs; --suite bar is its grid")
    e.add_argument("--allow-airframe-change", action="store_true",
                   help="fly a policy whose airframe file changed since it was trained (a warning, not an error)")
    e.add_argument("--airframe", help="fly the runs on this airframe (built-in name or YAML path) with its own "
                   "flight controller, instead of the one the policy was trained on (docs/robustness.md)")
    e.set_defaults(func=run)


GRID = {"trajectory": ["8"], "speed": [1.5], "distance": [3.0], "perspective": [0.0], "duration": 30.0,
        "distance_schedule": None}  # the custom grid's defaults, for every flag not given  # fmt: skip


def _specs(args: argparse.Namespace):
    from stabletracker.evaluation.rollout import RunSpec
    from stabletracker.evaluation.suites import suite_specs

    given = [k.replace("_", "-") for k in GRID if getattr(args, k) is not None]
    if args.suite:
        if given:
            raise StableTrackerError(
                f"--suite {args.suite} fixes the runs; drop --{given[0]} (or drop --suite for a custom grid)"
            )
        return args.suite, suite_specs(args.suite)
    v = {k: getattr(args, k) if getattr(args, k) is not None else d for k, d in GRID.items()}
    schedule = _parse_schedule(v["distance_schedule"]) if v["distance_schedule"] else ()
    specs = [RunSpec(t, sp, d, p, v["duration"], distance_schedule=schedule)
             for t in v["trajectory"] for sp in v["speed"] for d in v["distance"]
             for p in v["perspective"]]  # fmt: skip
    return "custom", specs


def _parse_schedule(text: str) -> tuple[tuple[float, float], ...]:
    """``T:D,T:D`` (s:m) -> ((T, D), ...); one-line error on a malformed item."""
    from stabletracker.config import parse_finite_float

    out = []
    for item in text.split(","):
        t, sep, d = item.partition(":")
        try:
            out.append((parse_finite_float(t), parse_finite_float(d)))
        except ValueError:
            sep = ""
        if not sep:
            raise StableTrackerError(f"--distance-schedule: '{item}' is not TIME_S:DISTANCE_M (e.g. 10:1.5)")
    return tuple(out)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stabletracker.evaluation.compare import evaluate_policies
    from stabletracker.evaluation.output import results_json
    from stabletracker.evaluation.suites import CONDITION_SUITES
    from stabletracker.runtime import check_results_dir

    suite, specs = _specs(args)
    names = args.policy or ["follower"]
    out = Path(args.out) if args.out else None
    if out is not None:
        check_results_dir(out, "eval.json", args.force)
    if suite in CONDITION_SUITES:
        return run_condition_suite(args, suite, specs, names, out)
    doc = evaluate_policies(names, specs, suite=suite, seed=args.seed, out_dir=out, airframe=args.airframe,
                            progress=not args.json and sys.stderr.isatty(), sensor=args.sensor, sim=args.sim,
                            allow_airframe_change=args.allow_airframe_change, perturb=args.perturb,
                            workers=args.workers)  # fmt: skip
    if args.bar:
        from stabletracker.evaluation.bar import check_bar

        for entry in doc["policies"]:
            entry["bar"] = check_bar(entry["runs"], centring=True)  # the bar `ship` records
    # One policy: the foundation schema (policy, runs, ...) extended with suite and aggregate.
    single = {k: v for k, v in doc["policies"][0].items() if k not in ("label", "source", "series")}
    if args.json:
        print(results_json(single if len(names) == 1 else doc, indent=2))  # NaN/inf: a one-line error
        return 0
    _print(doc, len(specs), len(names), args.bar)
    if out is not None:
        print(f"wrote {out}/eval.json and one .npz of time series per policy")
    return 0


def _print(doc: dict, n_runs: int, n_policies: int, bar: bool) -> None:
    if n_runs <= 24:
        for i, entry in enumerate(doc["policies"]):
            if i:
                print()
            print_table(entry)
    if n_runs > 24 or n_policies > 1:
        print()
        print_groups(doc)
    for entry in doc["policies"]:  # the distance responses of a --distance-schedule
        for r in entry["runs"]:
            for c in r.get("distance_response", []):
                rise, settle = (f"{c[k]:.2f} s" if c[k] is not None else "never" for k in ("rise_s", "settle_s"))
                print(f"{entry['label']} {r['trajectory']} {r['speed']:g} m/s from {r['perspective_deg']:g} deg: "
                      f"d {c['from_m']:g} -> {c['to_m']:g} m at {c['t_s']:.1f} s: 90 % rise {rise}, "
                      f"settled (10 % band) after {settle}")
    for entry in doc["policies"] if bar else []:
        print(f"bar for {entry['label']}:")
        for name, item in entry["bar"]["checks"].items():
            print(f"  [{'pass' if item['pass'] else 'FAIL'}] {name}: {item['value']:.4f} (limit {item['limit']})")

