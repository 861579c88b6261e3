"""Command line: ``stabletracker eval | train | select | ship | export | bench | demo | reproduce | report``.

Every user mistake (bad argument, missing or malformed file, invalid config) prints one line
``error: ...`` and exits with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from stabletracker.errors import StableTrackerError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own code)
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _print_table(doc: dict) -> None:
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


def _print_groups(doc: dict) -> None:
    """Per-policy means by speed and by trajectory: the readable view of a large suite."""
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


def _eval_specs(args: argparse.Namespace):
    from stabletracker.evaluation.rollout import RunSpec
    from stabletracker.evaluation.suites import suite_specs

    grid = {"trajectory": ["8"], "speed": [1.5], "distance": [3.0], "perspective": [0.0], "duration": 30.0,
            "distance_schedule": None}
    given = [k.replace("_", "-") for k in grid if getattr(args, k) is not None]
    if args.suite:
        if given:
            raise StableTrackerError(
                f"--suite {args.suite} fixes the runs; drop --{given[0]} (or drop --suite for a custom grid)"
            )
        return args.suite, suite_specs(args.suite)
    v = {k: getattr(args, k) if getattr(args, k) is not None else d for k, d in grid.items()}
    schedule = _parse_schedule(v["distance_schedule"]) if v["distance_schedule"] else ()
    specs = [
        RunSpec(t, sp, d, p, v["duration"], distance_schedule=schedule)
        for t in v["trajectory"]
        for sp in v["speed"]
        for d in v["distance"]
        for p in v["perspective"]
    ]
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


def _print_responses(doc: dict) -> None:
    for entry in doc["policies"]:
        for r in entry["runs"]:
            for c in r.get("distance_response", []):
                print(f"{entry['label']} {r['trajectory']} {r['speed']:g} m/s from {r['perspective_deg']:g} deg: "
                      f"d {c['from_m']:g} -> {c['to_m']:g} m at {c['t_s']:.1f} s: 90 % rise {c['rise_s']:.2f} s, "
                      f"settled (10 % band) after {c['settle_s']:.2f} s")


def cmd_eval(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stabletracker.evaluation.compare import evaluate_policies

    suite, specs = _eval_specs(args)
    names = args.policy or ["follower"]
    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not out.is_dir():
        raise StableTrackerError(f"--out {out} exists and is not a folder")
    doc = evaluate_policies(names, specs, suite=suite, seed=args.seed, out_dir=out,
                            progress=not args.json and sys.stderr.isatty())
    if args.bar:
        from stabletracker.evaluation.bar import check_bar

        for entry in doc["policies"]:
            entry["bar"] = check_bar(entry["runs"], centring=True)  # the bar `ship` records
    # One policy: the foundation schema (policy, runs, ...) extended with suite and aggregate.
    single = {k: v for k, v in doc["policies"][0].items() if k not in ("label", "source", "series")}
    if args.json:
        print(json.dumps(single if len(names) == 1 else doc, indent=2))
        return 0
    if len(specs) <= 24:
        for i, entry in enumerate(doc["policies"]):
            if i:
                print()
            _print_table(entry)
    if len(specs) > 24 or len(names) > 1:
        print()
        _print_groups(doc)
    _print_responses(doc)
    for entry in doc["policies"]:
        if args.bar:
            print(f"bar for {entry['label']}:")
            for name, item in entry["bar"]["checks"].items():
                print(f"  [{'pass' if item['pass'] else 'FAIL'}] {name}: {item['value']:.4f} (limit {item['limit']})")
    if out is not None:
        print(f"wrote {out}/eval.json and one .npz of time series per policy")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    import shlex
    from pathlib import Path

    from stabletracker.algorithms.common.distributed import init_from_env
    from stabletracker.algorithms.runner import check_run_dir
    from stabletracker.algorithms.shac.run import resolve_config, resumed, train_shac
    from stabletracker.config import apply_overrides, load_yaml
    from stabletracker.runtime import configure_process

    init_from_env(args.device)  # under torchrun: join the process group (gloo on CPU, nccl on GPU)
    if args.algo not in ("shac", "ppo", "sac"):
        raise StableTrackerError(f"unknown algorithm '{args.algo}' (available: shac, ppo, sac)")
    if args.algo in ("ppo", "sac"):
        return _train_sb3(args)
    run_dir = Path(args.resume or args.out or f"runs/{args.algo}_{args.preset}_s{args.seed}")
    check_run_dir(run_dir, resume=bool(args.resume))  # before any work
    overrides = apply_overrides(load_yaml(args.config) if args.config else {}, args.overrides)
    command = "stabletracker " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if args.resume:
        cfg, seed, first_command = resumed(run_dir, overrides)
        command = f"{first_command} [resumed: {command}]"  # keep the command that started the run
    else:
        seed, cfg = args.seed, resolve_config(args.preset, overrides)
    configure_process(args.threads)  # threads and flush-to-zero, once, here (stabletracker/runtime.py)
    print(
        f"training {args.algo} ({args.preset if not args.resume else 'resumed'}) -> {run_dir}: "
        f"{cfg.total_steps:,} agent-steps, {cfg.task.num_agents} agents in "
        f"{cfg.task.num_scenes} scenes, seed {seed}",
        file=sys.stderr,
    )
    summary = train_shac(cfg, run_dir, seed, command, args.device, resume=bool(args.resume), progress=not args.quiet)
    print(json.dumps({k: summary[k] for k in summary if not k.startswith("losses/")}, indent=2))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    import shlex
    from pathlib import Path

    from stabletracker.config import apply_overrides, load_yaml
    from stabletracker.sweep import parse_seeds, run_sweep

    if args.jobs < 1 or args.threads < 0:
        raise StableTrackerError("--jobs must be >= 1 and --threads >= 0")
    threads = args.threads or (2 if args.jobs == 1 else 1)
    overrides = apply_overrides(load_yaml(args.config) if args.config else {}, args.overrides)
    command = "stabletracker " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    doc = run_sweep(args.preset, parse_seeds(args.seeds), Path(args.out), overrides, args.grid, args.jobs,
                    threads, args.engine, args.address, args.snapshots, command, args.duration)  # fmt: skip
    print((Path(args.out) / "SWEEP.md").read_text())
    print(f"{doc['passed']}/{len(doc['trials'])} trials pass the bar; wrote {args.out}/sweep.json and SWEEP.md")
    return 0


def cmd_select(args: argparse.Namespace) -> int:
    """Evaluate a run's snapshots on the selection suites (validation, recovery); copy the best to best_policy.pt."""
    from pathlib import Path

    run = Path(args.run_dir)
    if not run.is_dir():
        raise StableTrackerError(f"run folder not found: {run}")
    if args.threads:  # one thread each lets two selections share a 2-core machine
        import torch

        torch.set_num_threads(args.threads)
    _select_best(run, args)
    return 0


def _select_best(run, args: argparse.Namespace):
    """Score every snapshot of ``run`` on the selection suites and write ``best_policy.pt`` (and
    ``selection.json``); returns the path of the best policy."""
    from stabletracker.evaluation.select import SELECTION_SUITES, list_snapshots, select_snapshot

    list_snapshots(run)  # fail before the first evaluation
    # Always the held-out suites: choosing on a suite with 8/B/D would tune on the test shapes.
    suites = {name: _suite_runs(name, args) for name in SELECTION_SUITES}
    sizes = " and ".join(f"{name} ({len(s)} runs x {s[0].duration_s:g} s)" for name, s in suites.items())
    print(f"selecting on {sizes} per snapshot", file=sys.stderr)
    record = select_snapshot(run, suites, seed=args.seed)
    best = record["best"]
    print(f"best: {best['snapshot']} ({best['global_steps']:,} agent-steps): lost "
          f"{100 * best['lost_fraction']:.2f} % over the suites, |e_H| {best['abs_e_h']:.3f}, "
          f"|e_V| {best['abs_e_v']:.3f}")  # fmt: skip
    print(f"wrote {run / 'best_policy.pt'} and {run / 'selection.json'}")
    return run / "best_policy.pt"


def cmd_ship(args: argparse.Namespace) -> int:
    """Copy a run's policy into a shippable folder with a model card and its measured bar."""
    from pathlib import Path

    from stabletracker.report.model_card import ship_policy

    _, card = ship_policy(Path(args.run_dir), Path(args.out), Path(args.policy) if args.policy else None,
                          args.duration, Path(args.sweep) if args.sweep else None)  # fmt: skip
    print(card)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from stabletracker.export import export_onnx, inference_latency

    err = export_onnx(args.checkpoint, args.onnx)
    print(f"wrote {args.onnx} (onnxruntime vs torch max |diff| {err:.1e})")
    if args.latency:
        for name, r in inference_latency(args.checkpoint, args.onnx).items():
            print(f"{name:>12}: median {r['median_us']:.1f} us, p99 {r['p99_us']:.1f} us per observation")
    return 0


def _train_sb3(args: argparse.Namespace) -> int:
    import shlex
    from pathlib import Path

    from stabletracker.algorithms.sb3 import train_sb3
    from stabletracker.config import apply_overrides, load_yaml

    run_dir = Path(args.resume or args.out or f"runs/{args.algo}_{args.preset}_s{args.seed}")
    overrides = load_yaml(args.config) if args.config else {}
    overrides = apply_overrides(overrides, args.overrides)
    from stabletracker.runtime import configure_process

    configure_process(args.threads, flush_denormal=False)  # SB3 trains as it always has here
    command = "stabletracker " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    print(f"training {args.algo} ({args.preset if not args.resume else 'resumed'}) -> {run_dir}", file=sys.stderr)
    summary = train_sb3(args.algo, args.preset, run_dir, args.seed, command, overrides,
                        resume=bool(args.resume), device=args.device, progress=not args.quiet)
    print(json.dumps({k: v for k, v in summary.items() if not k.startswith("losses/")}, indent=2, default=str))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from stabletracker.bench import run_benchmark, run_training_benchmark
    from stabletracker.runtime import configure_process

    configure_process()  # as `train` runs: subnormal floats flushed

    modes = (False,) if args.no_compile else (False, True)
    if args.what in ("sim", "all"):
        run_benchmark(sizes=args.agents, substeps=args.substeps, compile_modes=modes)
    if args.what in ("training", "all"):
        run_training_benchmark()
    if args.what in ("export", "all") and args.policy:
        import tempfile

        from stabletracker.export import export_onnx, inference_latency

        with tempfile.TemporaryDirectory() as tmp:
            onnx_path = f"{tmp}/policy.onnx"
            export_onnx(args.policy, onnx_path)
            for name, r in inference_latency(args.policy, onnx_path).items():
                print(f"inference {name:>12}: median {r['median_us']:.1f} us, p99 {r['p99_us']:.1f} us")
    return 0


SHIPPED = ("shac_quick", "ppo_quick", "sac_quick")  # folders under checkpoints/, in table order


def _checkpoints_dir():
    from pathlib import Path

    return Path(__file__).resolve().parent.parent / "checkpoints"


def _suite_runs(suite: str, args: argparse.Namespace):
    """The suite's runs, optionally cut to the first ``--max-runs`` and to ``--duration`` s
    (for smoke tests; the defaults are the whole suite)."""
    import dataclasses

    from stabletracker.evaluation.suites import suite_specs

    specs = suite_specs(suite)
    if getattr(args, "max_runs", None):
        specs = specs[: args.max_runs]
    if getattr(args, "duration", None):
        specs = [dataclasses.replace(s, duration_s=args.duration) for s in specs]
    return specs


def _evaluate_and_report(names: list[str], suites: list[str], out, training_dirs: list, args) -> None:
    import time

    from stabletracker.evaluation.compare import evaluate_policies
    from stabletracker.report import build_report

    eval_dirs = []
    for suite in suites:
        specs = _suite_runs(suite, args)
        t0 = time.perf_counter()
        print(f"[{suite}] {len(specs)} runs x {len(names)} policies ({specs[0].duration_s:.0f} s each) ...",
              file=sys.stderr, flush=True)
        doc = evaluate_policies(names, specs, suite=suite, seed=args.seed, out_dir=out / suite, progress=True)
        print(f"[{suite}] done in {time.perf_counter() - t0:.0f} s -> {out / suite}", file=sys.stderr, flush=True)
        print(f"\nsuite {suite}:")
        _print_groups(doc)
        eval_dirs.append(out / suite)
    # Training curves come from run folders (and shipped folders that kept their metrics.csv).
    runs = [d for d in training_dirs if (d / "metrics.csv").is_file() and (d / "config.yaml").is_file()]
    report = build_report(eval_dirs + runs, out / "report")
    print(f"\nreport: {report}  (figures in {report.parent / 'figures'})")


def cmd_demo(args: argparse.Namespace) -> int:
    """The README's main job: every shipped policy, the planner and the follower on the quick suite
    and the acceleration test, with the paper's figures and a claims report in runs/demo/."""
    from pathlib import Path

    shipped = [_checkpoints_dir() / name for name in SHIPPED if (_checkpoints_dir() / name / "policy.pt").is_file()]
    names = args.policies or [str(p) for p in shipped] + ["planner", "follower"]
    print(
        "StableTracker demo: shapes 8, B, D (never seen in training) and the 0.5 -> 4 -> 0.5 m/s "
        f"acceleration test; policies: {', '.join(names)}\n"
    )
    missing = [n for n in SHIPPED if not (_checkpoints_dir() / n / "policy.pt").is_file()]
    if missing and not args.policies:
        print(f"(not shipped, skipped: {', '.join(missing)}; train with `stabletracker train --algo ...`)")
    _evaluate_and_report(names, args.suite, Path(args.out), shipped, args)
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Train SHAC, PPO and SAC at one preset, evaluate them with the planner and follower on the
    paper's suites, and write the report. Each training resumes if its folder holds a checkpoint.
    SHAC is evaluated as it is shipped since 2026-12-15: its final policy (``--select``: its best
    snapshot on the selection suites, as the policies shipped before were chosen)."""
    import subprocess
    from pathlib import Path

    out = Path(args.out)
    train_dirs = []
    for algo in args.algos:
        run = out / "train" / algo
        train_dirs.append(run)
        if (run / "summary.json").is_file():
            print(f"[train {algo}] already finished: {run}", file=sys.stderr)
            continue
        cmd = [sys.executable, "-m", "stabletracker", "train", "--algo", algo, "--device", args.device]
        if (run / "checkpoint.pt").is_file():
            cmd += ["--resume", str(run)]
        else:
            cmd += ["--preset", args.preset, "--out", str(run), "--seed", str(args.seed)]
        print(f"[train {algo}] {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
        if subprocess.run(cmd, check=False).returncode != 0:
            raise StableTrackerError(f"training {algo} failed (see its output above); rerun to resume")
    names = [str(d) for d in train_dirs]
    if "shac" in args.algos and args.select:  # SHAC's best snapshot on the held-out selection suites
        i = args.algos.index("shac")
        best = train_dirs[i] / "best_policy.pt"
        if not (best.is_file() and (train_dirs[i] / "selection.json").is_file()):
            best = _select_best(train_dirs[i], args)
        else:
            print(f"[select shac] already selected: {best}", file=sys.stderr)
        names[i] = str(best)
    _evaluate_and_report(names + ["planner", "follower"], args.suite, out / "eval", train_dirs, args)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stabletracker.report import build_report

    path = build_report([Path(p) for p in args.inputs], Path(args.out), gif=args.gif)
    print(f"report: {path}")
    return 0


def _suite_args(p: argparse.ArgumentParser, default_suites: list[str], default_out: str) -> None:
    p.add_argument("--out", default=default_out, help=f"output folder (default {default_out})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--suite", nargs="+", default=default_suites,
                   choices=("paper", "quick", "accel", "maneuver", "recovery"),
                   help=f"evaluation suites (default: {' '.join(default_suites)})")
    p.add_argument("--max-runs", type=int, help="only the first N runs of each suite (smoke tests)")
    p.add_argument("--duration", type=float, help="cut every run to this many seconds (smoke tests)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="stabletracker", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    e = sub.add_parser("eval", help="closed-loop evaluation with image-plane metrics")
    e.add_argument(
        "--policy",
        action="append",
        help="follower, planner, or a trained policy file / run folder of any algorithm; repeat it to "
        "compare policies on identical runs (default: follower)",
    )
    from stabletracker.evaluation.suites import SUITES

    e.add_argument(
        "--suite",
        choices=tuple(SUITES),
        help="a named set of runs: paper (216 runs), bar (168: the acceptance bar's grid at 1.5, 3 and 4.5 m), "
        "quick (12), accel (0.5 -> 4 m/s and back), maneuver, "
        "validation (256 runs on held-out random loops val0-val15 at 1-4 m/s: for model selection), "
        "recovery (128 runs of 10 s on those loops from starts banked 45 or 75 deg), "
        "distance_step (32 runs on those loops: d 3 -> 1.5 m at 10 s -> 5 m at 20 s)",
    )
    e.add_argument(
        "--trajectory",
        nargs="+",
        help="one or more of 8, B, D, circle, accel, maneuver, or a CSV path with columns t,x,y,z (default 8)",
    )
    e.add_argument("--speed", type=float, nargs="+", help="target speed(s), m/s (default 1.5)")
    e.add_argument("--distance", type=float, nargs="+", help="desired distance(s) d, m (default 3)")
    e.add_argument(
        "--perspective",
        type=float,
        nargs="+",
        help="start clock angle(s) around the target, deg (0 front, 90 left, 180 behind; default 0)",
    )
    e.add_argument("--duration", type=float, help="run length, s (default 30)")
    e.add_argument(
        "--distance-schedule",
        help="change the desired distance in flight: T:D[,T:D...] (s:m), e.g. 10:1.5,20:5 (response times "
        "are printed)",
    )
    e.add_argument("--out", help="folder for eval.json and per-policy time series (POLICY.npz)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true", help="print one JSON document")
    e.add_argument(
        "--bar",
        action="store_true",
        help="also check the acceptance bar (evaluation/bar.py, with the centring check) on these runs; "
        "--suite bar is its grid",
    )
    e.set_defaults(func=cmd_eval)

    t = sub.add_parser("train", help="train a tracking policy")
    t.add_argument("--algo", default="shac", help="shac (ours) | ppo | sac (Stable-Baselines3 baselines)")
    t.add_argument("--preset", default="quick", help="quick (this CPU, minutes) | paper (GPU scale) | tiny")
    t.add_argument("--out", help="run folder (default runs/ALGO_PRESET_sSEED)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--config", help="YAML file of config overrides (strict keys)")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR")
    t.add_argument("--device", default="cpu")
    t.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument(
        "overrides", nargs="*", help="key=value overrides, e.g. total_steps=1000000 task.num_scenes=8"
    )
    t.set_defaults(func=cmd_train)

    sw = sub.add_parser("sweep", help="train a SHAC recipe under several seeds; per-seed bar table")
    sw.add_argument("--preset", default="quick", help="quick | paper | tiny")
    sw.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 0,3,5 (default 0-9)")
    sw.add_argument("--out", required=True, help="sweep folder: one run folder per trial, sweep.json, SWEEP.md")
    sw.add_argument("--config", help="YAML file of config overrides for every trial (strict keys)")
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                    help="an override axis; repeat for a grid (every combination x every seed)")
    sw.add_argument("--jobs", type=int, default=1, help="trainings at once with --engine local (default 1)")
    sw.add_argument("--threads", type=int, default=0,
                    help="torch threads per training (default: 2 with --jobs 1, else 1)")
    sw.add_argument("--engine", choices=("local", "ray"), default="local",
                    help="local: process pool on this machine; ray: Ray tasks (pip install 'stabletracker[sweep]')")
    sw.add_argument("--address", help="Ray cluster address (e.g. auto); default: a local Ray instance")
    sw.add_argument("--snapshots", action="store_true",
                    help="also check every snapshot: first passing agent-steps and wall time (time to bar)")
    sw.add_argument("--duration", type=float, help="cut every bar run to this many seconds (smoke tests)")
    sw.add_argument("overrides", nargs="*", help="key=value overrides for every trial")
    sw.set_defaults(func=cmd_sweep)

    b = sub.add_parser("bench", help="simulator throughput (agent-steps/s)")
    b.add_argument("--agents", type=int, nargs="+", default=[256, 4096])
    b.add_argument("--substeps", type=int, default=6)
    b.add_argument("--no-compile", action="store_true", help="eager only")
    b.add_argument(
        "--what",
        choices=("sim", "training", "export", "all"),
        default="sim",
        help="simulator steps/s, SHAC training steps/s per preset, or policy latency",
    )
    b.add_argument("--policy", help="policy file for --what export/all")
    b.set_defaults(func=cmd_bench)

    se = sub.add_parser(
        "select", help="choose a run's best snapshot on the validation and recovery suites (never 8/B/D)"
    )
    se.add_argument("run_dir")
    se.add_argument("--seed", type=int, default=0)
    se.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    se.add_argument("--max-runs", type=int, help="only the first N runs of the suite (smoke tests)")
    se.add_argument("--duration", type=float, help="cut every run to this many seconds (smoke tests)")
    se.set_defaults(func=cmd_select)

    sh = sub.add_parser("ship", help="package a run's policy with a model card and its measured bar")
    sh.add_argument("run_dir")
    sh.add_argument("--out", required=True, help="e.g. checkpoints/shac_quick")
    sh.add_argument("--policy", help="policy file to ship (default RUN_DIR/policy.pt; e.g. RUN_DIR/best_policy.pt "
                    "from `stabletracker select`)")  # fmt: skip
    sh.add_argument("--duration", type=float, default=30.0, help="length of each bar run, s (default 30)")
    sh.add_argument("--sweep", help="sweep.json of the recipe's seeds: its per-seed table goes into the card")
    sh.set_defaults(func=cmd_ship)

    x = sub.add_parser("export", help="export a trained policy to ONNX (normaliser inside)")
    x.add_argument("--checkpoint", required=True, help="policy.pt, checkpoint.pt or a run folder")
    x.add_argument("--onnx", required=True, help="output .onnx path")
    x.add_argument("--latency", action="store_true", help="also print single-observation latency")
    x.set_defaults(func=cmd_export)

    d = sub.add_parser("demo", help="the README's main job: shipped policies vs baselines, figures, report")
    _suite_args(d, default_suites=["quick", "accel"], default_out="runs/demo")
    d.add_argument("--policies", nargs="+", help="override the policies (default: shipped + planner + follower)")
    d.set_defaults(func=cmd_demo)

    r = sub.add_parser("reproduce", help="train SHAC, PPO, SAC; evaluate the paper suites; write the report")
    _suite_args(r, default_suites=["paper", "accel", "maneuver"], default_out="runs/reproduce")
    r.add_argument("--preset", default="quick", help="training preset for all three methods")
    r.add_argument("--algos", nargs="+", default=["shac", "ppo", "sac"], choices=("shac", "ppo", "sac"))
    r.add_argument("--device", default="cpu", help="training device, e.g. cuda (evaluation runs on the CPU)")
    r.add_argument("--select", action="store_true",
                   help="evaluate SHAC's best snapshot on the held-out selection suites instead of its final policy")
    r.set_defaults(func=cmd_reproduce)

    rp = sub.add_parser("report", help="figures and report.md from eval outputs and training runs")
    rp.add_argument("inputs", nargs="+", help="eval --out folders and training run folders")
    rp.add_argument("--out", required=True, help="report folder")
    rp.add_argument("--gif", action="store_true", help="also an animated GIF of one run (top + camera view)")
    rp.set_defaults(func=cmd_report)
    return p


def _check_at_the_door(args: argparse.Namespace) -> None:
    """A device that does not exist here and an output folder that cannot be written are one-line
    errors before any work starts (not a traceback minutes later)."""
    from stabletracker.runtime import check_device, check_output_dir

    if getattr(args, "device", None):
        check_device(args.device)
    if getattr(args, "out", None):
        check_output_dir(args.out)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _check_at_the_door(args)
        return args.func(args)
    except StableTrackerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
