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

    grid = {"trajectory": ["8"], "speed": [1.5], "distance": [3.0], "perspective": [0.0], "duration": 30.0}
    given = [k for k in grid if getattr(args, k) is not None]
    if args.suite:
        if given:
            raise StableTrackerError(
                f"--suite {args.suite} fixes the runs; drop --{given[0]} (or drop --suite for a custom grid)"
            )
        return args.suite, suite_specs(args.suite)
    v = {k: getattr(args, k) if getattr(args, k) is not None else d for k, d in grid.items()}
    specs = [
        RunSpec(t, sp, d, p, v["duration"])
        for t in v["trajectory"]
        for sp in v["speed"]
        for d in v["distance"]
        for p in v["perspective"]
    ]
    return "custom", specs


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
            entry["bar"] = check_bar(entry["runs"])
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

    import torch

    from stabletracker.algorithms.common.distributed import init_from_env
    from stabletracker.algorithms.runner import check_run_dir, train
    from stabletracker.algorithms.shac import SHAC, preset, replace_nested
    from stabletracker.config import apply_overrides, from_dict, load_yaml

    init_from_env(args.device)  # under torchrun: join the process group (gloo on CPU, nccl on GPU)
    if args.algo not in ("shac", "ppo", "sac"):
        raise StableTrackerError(f"unknown algorithm '{args.algo}' (available: shac, ppo, sac)")
    if args.algo in ("ppo", "sac"):
        return _train_sb3(args)
    run_dir = Path(args.resume or args.out or f"runs/{args.algo}_{args.preset}_s{args.seed}")
    check_run_dir(run_dir, resume=bool(args.resume))
    if args.resume:
        saved = load_yaml(run_dir / "config.yaml")
        seed = int(saved.pop("seed"))
        first_command = saved.pop("command", "?").split(" [resumed: ")[0]
        from stabletracker.algorithms.shac import SHACConfig

        cfg = from_dict(SHACConfig, saved)
    else:
        seed = args.seed
        cfg = preset(args.preset)
        overrides = load_yaml(args.config) if args.config else {}
        overrides = apply_overrides(overrides, args.overrides)
        if overrides:
            cfg = replace_nested(cfg, overrides)
    if args.threads:
        torch.set_num_threads(args.threads)
    command = "stabletracker " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if args.resume:  # keep the command that started the run; note how it was continued
        command = f"{first_command} [resumed: {command}]"
    print(
        f"training {args.algo} ({args.preset if not args.resume else 'resumed'}) -> {run_dir}: "
        f"{cfg.total_steps:,} agent-steps, {cfg.task.num_agents} agents in "
        f"{cfg.task.num_scenes} scenes, seed {seed}",
        file=sys.stderr,
    )
    algo = SHAC(cfg, seed=seed, device=args.device)
    summary = train(algo, cfg, run_dir, seed, command, resume=bool(args.resume), progress=not args.quiet)
    print(json.dumps({k: summary[k] for k in summary if not k.startswith("losses/")}, indent=2))
    return 0


BAR_SPEEDS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
BAR_PERSPECTIVES = (0.0, 90.0, 180.0, 270.0)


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


def _selection_words(selection: dict) -> str:
    """The suites of a selection record in words (records before the recovery suite name one)."""
    suites = selection.get("suites", [selection.get("suite", "validation")])
    per = selection["best"].get("suites", {})
    parts = [
        name + (f" ({per[name]['runs']} runs, lost {100 * per[name]['lost_fraction']:.2f} %)" if name in per else "")
        for name in suites
    ]
    return " and ".join(parts) + " (held-out random loops, never 8/B/D)"


def cmd_ship(args: argparse.Namespace) -> int:
    """Copy a run's policy into a shippable folder with a model card and its measured bar."""
    import shutil
    from pathlib import Path

    import yaml

    from stabletracker.algorithms.common.checkpoint import load_checkpoint
    from stabletracker.evaluation.bar import check_bar
    from stabletracker.evaluation.policies import load_policy
    from stabletracker.evaluation.rollout import RunSpec, evaluate

    run = Path(args.run_dir)
    policy_path = Path(args.policy) if args.policy else run / "policy.pt"
    data = load_checkpoint(policy_path, expect_kind="policy")
    selection = None  # a policy chosen by `stabletracker select` carries its record
    if policy_path.name == "best_policy.pt" and (policy_path.parent / "selection.json").is_file():
        selection = json.loads((policy_path.parent / "selection.json").read_text())
    summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").is_file() else {}
    config = yaml.safe_load((run / "config.yaml").read_text())
    specs = [
        RunSpec(t, v, 3.0, p, args.duration) for t in ("8", "B", "D") for v in BAR_SPEEDS for p in BAR_PERSPECTIVES
    ]
    print(
        f"evaluating {policy_path} on {len(specs)} runs (8/B/D x 6 speeds x 4 perspectives, {args.duration:g} s)...",
        file=sys.stderr,
    )
    runs = evaluate(load_policy(str(policy_path)), specs, seed=0).summary()
    bar = check_bar(runs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(policy_path, out / "policy.pt")
    # The training record travels with the policy: `stabletracker report` draws its curves.
    for name in ("metrics.csv", "config.yaml"):
        if (run / name).is_file():
            shutil.copyfile(run / name, out / name)
    if selection is not None:
        (out / "selection.json").write_text(json.dumps(selection, indent=1))
    (out / "bar_eval.json").write_text(
        json.dumps({"policy": str(out / "policy.pt"), "runs": runs, "bar": bar}, indent=1)
    )
    meta = data.get("meta", {})
    by_speed = {}
    for v in BAR_SPEEDS:
        group = [r for r in runs if r["speed"] == v]
        by_speed[v] = {k: sum(r["mae"][k] for r in group) / len(group) for k in ("e_H", "e_V", "e_d")}
        by_speed[v]["lost"] = sum(r["lost_fraction"] for r in group) / len(group)
        by_speed[v].update(
            {f"std_{k}": sum(r["std"][k] for r in group) / len(group) for k in ("e_H", "e_V", "e_d")}
        )
    lines = [
        f"# Model card: {out.name}",
        "",
        f"- algorithm: {data['algo']}, actor {'x'.join(map(str, data['hidden']))} ELU"
        f"{' + LayerNorm' if data['layer_norm'] else ''}, "
        f"{'tanh-squashed' if data.get('squash', 'tanh') == 'tanh' else 'clipped'} CTBR output",
        f"- produced by: `{meta.get('command', '?')}`",
        f"- seed: {meta.get('seed', '?')}, git commit: {meta.get('git_commit', '?')}",
        *(
            [
                f"- policy: snapshot `{selection['best']['snapshot']}` of the run, chosen by `stabletracker select` "
                f"on {_selection_words(selection)}: {selection['criterion']}; its lost fraction there "
                f"{100 * selection['best']['lost_fraction']:.2f} % (all snapshots: `selection.json`)"
            ]
            if selection is not None
            else []
        ),
        f"- agent-steps: {meta.get('global_steps', summary.get('global_steps', '?')):,}"
        if isinstance(meta.get("global_steps"), int)
        else f"- agent-steps: {summary.get('global_steps', '?')}",
        f"- wall time: {meta.get('wall_time_s', summary.get('wall_time_s', 0)) / 60:.1f} min on "
        f"{meta.get('machine', '?')} ({meta.get('cpu', '?')}, {meta.get('threads', '?')} torch threads, "
        f"torch {meta.get('torch', '?')})",
        f"- training task: {config['task']['num_scenes']} scenes x {config['task']['agents_per_scene']} agents, "
        f"random closed paths (never the test shapes), re-drawn every {config['task']['redraw_every_steps']} "
        f"control steps, d = {config['task']['distance_m']} m",
        "",
        f"## Evaluation: unseen shapes 8, B, D, d = 3 m, 4 perspectives, {args.duration:g} s (deterministic, seed 0)",
        "",
        "| speed m/s | mean abs e_H | mean abs e_V | mean abs e_d (m) | std e_H | std e_V | std e_d | lost |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v, m in by_speed.items():
        lines.append(
            f"| {v} | {m['e_H']:.3f} | {m['e_V']:.3f} | {m['e_d']:.3f} | {m['std_e_H']:.4f} | "
            f"{m['std_e_V']:.4f} | {m['std_e_d']:.4f} | {100 * m['lost']:.2f} % |"
        )
    lines += _training_curve_lines(run / "metrics.csv")
    lines += ["", f"## Acceptance bar: {'PASS' if bar['pass'] else 'NOT MET'}", ""]
    for name, c in bar["checks"].items():
        lines.append(f"- [{'x' if c['pass'] else ' '}] {name}: {c['value']:.4f} (limit {c['limit']})")
    lines += [
        "",
        "Per-run numbers: `bar_eval.json`. Re-check: "
        f"`stabletracker eval --policy {out}/policy.pt --trajectory 8 B D --speed 0.5 1.0 1.5 2.0 2.5 3.0 "
        "--perspective 0 90 180 270 --bar`.",
        "",
    ]
    (out / "MODEL_CARD.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


def _training_curve_lines(metrics_csv) -> list[str]:
    """Model-card table: training reward (mean of the logged values in each tenth of the run) and
    the test-mode reward on held-out random paths nearest to each tenth's end."""
    import csv

    if not metrics_csv.is_file():
        return []
    train, test = [], []
    with open(metrics_csv, newline="") as f:
        for row in csv.DictReader(f):
            if row["tag"] == "reward/mean_per_step":
                train.append((int(row["step"]), float(row["value"])))
            elif row["tag"] == "eval/reward_per_step":
                test.append((int(row["step"]), float(row["value"])))
    if not train:
        return []
    last = train[-1][0]
    lines = ["", "## Training curve (reward per agent-step; `metrics.csv`)", "",
             "| agent-steps | training reward | test reward (held-out paths) |", "|---|---|---|"]
    for k in range(1, 11):
        lo, hi = last * (k - 1) / 10, last * k / 10
        chunk = [v for s, v in train if lo < s <= hi]
        near = [v for s, v in test if lo < s <= hi]
        if chunk:
            lines.append(f"| {hi / 1e6:.1f} M | {sum(chunk) / len(chunk):.4f} | "
                         f"{near[-1]:.4f} |" if near else f"| {hi / 1e6:.1f} M | {sum(chunk) / len(chunk):.4f} | - |")
    return lines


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

    import torch

    from stabletracker.algorithms.sb3 import train_sb3
    from stabletracker.config import apply_overrides, load_yaml

    run_dir = Path(args.resume or args.out or f"runs/{args.algo}_{args.preset}_s{args.seed}")
    overrides = load_yaml(args.config) if args.config else {}
    overrides = apply_overrides(overrides, args.overrides)
    if args.threads:
        torch.set_num_threads(args.threads)
    command = "stabletracker " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    print(f"training {args.algo} ({args.preset if not args.resume else 'resumed'}) -> {run_dir}", file=sys.stderr)
    summary = train_sb3(args.algo, args.preset, run_dir, args.seed, command, overrides,
                        resume=bool(args.resume), device=args.device, progress=not args.quiet)
    print(json.dumps({k: v for k, v in summary.items() if not k.startswith("losses/")}, indent=2, default=str))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from stabletracker.bench import run_benchmark, run_training_benchmark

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
    SHAC is evaluated as it is shipped: its best snapshot on the selection suites (``--final``:
    its last policy)."""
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
    if "shac" in args.algos and not args.final:  # as shipped: SHAC's best snapshot on the selection suites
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
    e.add_argument(
        "--suite",
        choices=("paper", "quick", "accel", "maneuver", "validation", "recovery"),
        help="a named set of runs: paper (216 runs), quick (12), accel (0.5 -> 4 m/s and back), maneuver, "
        "validation (256 runs on held-out random loops val0-val15 at 1-4 m/s: for model selection), "
        "recovery (128 runs of 10 s on those loops from starts banked 45 or 75 deg)",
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
    e.add_argument("--out", help="folder for eval.json and per-policy time series (POLICY.npz)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true", help="print one JSON document")
    e.add_argument(
        "--bar",
        action="store_true",
        help="also check the shipped-policy bar (issue 3) on these runs and print it",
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
    r.add_argument("--final", action="store_true",
                   help="evaluate SHAC's final policy instead of its best snapshot on the selection suites")
    r.set_defaults(func=cmd_reproduce)

    rp = sub.add_parser("report", help="figures and report.md from eval outputs and training runs")
    rp.add_argument("inputs", nargs="+", help="eval --out folders and training run folders")
    rp.add_argument("--out", required=True, help="report folder")
    rp.add_argument("--gif", action="store_true", help="also an animated GIF of one run (top + camera view)")
    rp.set_defaults(func=cmd_report)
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
