"""What several commands share: the suite flags, the result tables, a training as ``train`` runs
it, and the demo's and reproduction's evaluate-then-report. Printing only; the numbers come from
the library (:mod:`stabletracker.evaluation.output` aggregates, :mod:`stabletracker.report` reports)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from stabletracker.cli._args import run_seconds, seed
from stabletracker.training import TrainingPlan


def command_line(argv: Sequence[str]) -> str:
    """The command a run records: ``stabletracker ARGV``, shell-quoted."""
    return "stabletracker " + " ".join(shlex.quote(a) for a in argv)


def suite_args(p: argparse.ArgumentParser, default_suites: list[str], default_out: str) -> None:
    from stabletracker.evaluation.suites import SUITES

    p.add_argument("--out", default=default_out, help=f"output folder (default {default_out})")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--suite", nargs="+", default=default_suites, choices=tuple(SUITES),
                   help=f"evaluation suites (default: {' '.join(default_suites)})")  # fmt: skip
    p.add_argument("--max-runs", type=int, help="only the first N runs of each suite (smoke tests)")
    p.add_argument("--duration", type=run_seconds, help="cut every run to this many seconds (smoke tests)")


def print_table(doc: dict) -> None:
    """One row per run of one policy's entry."""
    print(f"policy: {doc['policy']}")
    head = (
        f"{'trajectory':>12} {'speed':>6} {'dist':>5} {'persp':>6} | {'|e_H|':>6} {'|e_V|':>6} {'|e_d|':>6} | "
        f"{'sd e_H':>6} {'sd e_V':>6} {'sd e_d':>6} | {'lost':>6}"
    )
    print(head)
    print("-" * len(head))
    for r in doc["runs"]:
        m, s = r["mae"], r["std"]
        print(
            f"{r['trajectory'][-12:]:>12} {r['speed']:>6.2f} {r['distance']:>5.2f} {r['perspective_deg']:>6.0f} | "
            f"{m['e_H']:>6.3f} {m['e_V']:>6.3f} {m['e_d']:>6.3f} | "
            f"{s['e_H']:>6.3f} {s['e_V']:>6.3f} {s['e_d']:>6.3f} | {100 * r['lost_fraction']:>5.1f}%"
        )


def print_groups(doc: dict) -> None:
    """Per-policy means by speed and by trajectory (each entry's ``aggregate`` block, from
    evaluation/output.py): the readable view of a large suite."""
    width = max([10] + [len(e["label"]) for e in doc["policies"]])  # labels in full: they tell policies apart
    head = f"{'policy':>{width}} {'group':>10} {'runs':>4} | {'|e_H|':>6} {'|e_V|':>6} {'|e_d|':>6} | " \
        f"{'sd e_H':>6} {'sd e_V':>6} {'sd e_d':>6} | {'lost':>6}"
    print(head)
    print("-" * len(head))
    for entry in doc["policies"]:
        agg = entry["aggregate"]
        rows = [("all", agg["overall"])]
        rows += [(f"{k} m/s", v) for k, v in agg["per_speed"].items()] if len(agg["per_speed"]) > 1 else []
        rows += [(f"traj {k}", v) for k, v in agg["per_trajectory"].items()] if len(agg["per_trajectory"]) > 1 else []
        rows += [(f"d {k} m", v) for k, v in agg["per_distance"].items()] if len(agg["per_distance"]) > 1 else []
        for group, g in rows:
            m, sd = g["mae"], g["std"]
            print(
                f"{entry['label']:>{width}} {group[:10]:>10} {g['runs']:>4} | {m['e_H']:>6.3f} {m['e_V']:>6.3f} "
                f"{m['e_d']:>6.3f} | {sd['e_H']:>6.3f} {sd['e_V']:>6.3f} {sd['e_d']:>6.3f} | "
                f"{100 * g['lost_fraction']:>5.1f}%"
            )


def run_training(plan: TrainingPlan, threads: int, device: str, progress: bool) -> None:
    """A checked training plan as ``train`` runs it: process flags,
    one line to stderr, the training, its summary as JSON on stdout."""
    from stabletracker.runtime import configure_process

    configure_process(threads, flush_denormal=plan.flush_denormal)  # once, here (stabletracker/runtime.py)
    print(plan.banner(), file=sys.stderr)
    summary = plan.run(device, progress=progress)
    print(json.dumps({k: v for k, v in summary.items() if not k.startswith("losses/")}, indent=2, default=str))


def select_and_print(run: Path, seed: int, max_runs: int | None, duration_s: float | None) -> Path:
    """Score every snapshot of ``run`` on the selection suites and write ``best_policy.pt`` (and
    ``selection.json``); returns the path of the best policy."""
    from stabletracker.evaluation.select import select_best as select

    best = select(run, seed, max_runs, duration_s)["best"]
    print(f"best: {best['snapshot']} ({best['global_steps']:,} agent-steps): lost "
          f"{100 * best['lost_fraction']:.2f} % over the suites, |e_H| {best['abs_e_h']:.3f}, "
          f"|e_V| {best['abs_e_v']:.3f}")  # fmt: skip
    print(f"wrote {run / 'best_policy.pt'} and {run / 'selection.json'}")
    return run / "best_policy.pt"


def evaluate_and_report(names: list[str], suites: list[str], out: Path, training_dirs: list[Path],
                        args: argparse.Namespace) -> None:  # fmt: skip
    """Every policy in ``names`` on each suite (cut by ``--max-runs`` / ``--duration``) into
    ``out/SUITE``, a group table per suite, then the report over those and the training runs."""
    import time

    from stabletracker.evaluation.compare import evaluate_policies
    from stabletracker.evaluation.suites import suite_runs
    from stabletracker.report import build_report
    from stabletracker.report.load import is_training_run

    eval_dirs = []
    for suite in suites:
        specs = suite_runs(suite, args.max_runs, args.duration)
        t0 = time.perf_counter()
        print(f"[{suite}] {len(specs)} runs x {len(names)} policies ({specs[0].duration_s:.0f} s each) ...",
              file=sys.stderr, flush=True)
        doc = evaluate_policies(names, specs, suite=suite, seed=args.seed, out_dir=out / suite, progress=True)
        print(f"[{suite}] done in {time.perf_counter() - t0:.0f} s -> {out / suite}", file=sys.stderr, flush=True)
        print(f"\nsuite {suite}:")
        print_groups(doc)
        eval_dirs.append(out / suite)
    # Training curves come from run folders (and shipped folders that kept their metrics.csv).
    report = build_report(eval_dirs + [d for d in training_dirs if is_training_run(d)], out / "report")
    print(f"\nreport: {report}  (figures in {report.parent / 'figures'})")


def run_condition_suite(args: argparse.Namespace, suite: str, specs, names: list[str], out) -> int:
    """A suite flown once per robustness condition (evaluation/robust.py): a table per policy."""
    from stabletracker.errors import StableTrackerError
    from stabletracker.evaluation.output import results_json
    from stabletracker.evaluation.robust import evaluate_robust, robust_table

    for flag in ("sensor", "perturb", "sim"):
        if getattr(args, flag):
            raise StableTrackerError(f"--suite {suite} sets the sensor and perturbation per condition; drop --{flag}")
    doc = evaluate_robust(names, specs, suite=suite, seed=args.seed, progress=not args.json and sys.stderr.isatty(),
                          allow_airframe_change=args.allow_airframe_change, out_dir=out,
                          airframe=args.airframe)  # fmt: skip
    if args.json:
        print(results_json(doc, indent=2))  # NaN/inf: a one-line error
        return 0
    for label, passed in doc["pass"].items():
        print(f"{label} on {suite} ({len(specs)} runs per condition):")
        print("\n".join(robust_table(doc, label)))
        if args.bar:
            print(f"robustness bar for {label}: {'PASS' if passed else 'FAIL'}")
    return 0
