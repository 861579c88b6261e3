"""``stabletracker reproduce``: train SHAC, PPO and SAC at one preset, evaluate them with the planner and
the follower on the paper's suites, write the report. Each training runs in this process exactly as
``stabletracker train`` would run it (stabletracker/training.py), and resumes if its folder holds a
checkpoint."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stabletracker.cli._common import command_line, evaluate_and_report, run_training, select_and_print, suite_args
from stabletracker.errors import StableTrackerError
from stabletracker.training import ALGOS


def add_parser(sub) -> None:
    r = sub.add_parser("reproduce", help="train SHAC, PPO, SAC; evaluate the paper suites; write the report")
    suite_args(r, default_suites=["paper", "accel", "maneuver"], default_out="runs/reproduce")
    r.add_argument("--preset", default="quick", help="training preset for all three methods")
    r.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    r.add_argument("--device", default="cpu", help="training device, e.g. cuda (evaluation runs on the CPU)")
    r.add_argument("--select", action="store_true",
                   help="evaluate SHAC's best snapshot on the held-out selection suites instead of its final policy")
    r.set_defaults(func=run)


def _train(algo: str, run_dir: Path, args: argparse.Namespace) -> None:
    """``stabletracker train`` of ``algo`` into ``run_dir`` (or its resume), recorded as that command."""
    import traceback

    from stabletracker.algorithms.common.distributed import init_from_env
    from stabletracker.algorithms.run_folder import RunFolder
    from stabletracker.runtime import check_output_dir
    from stabletracker.training import plan_training

    resume = RunFolder(run_dir).stage() != "new"  # a trained run resumes to its end at once
    argv = ["train", "--algo", algo, "--device", args.device]
    argv += ["--resume", str(run_dir)] if resume else ["--preset", args.preset, "--out", str(run_dir), "--seed",
                                                       str(args.seed)]  # fmt: skip
    print(f"[train {algo}] -m stabletracker {' '.join(argv)}", file=sys.stderr, flush=True)
    try:
        if not resume:
            check_output_dir(run_dir)  # train's own check at the door
        init_from_env(args.device)
        plan = plan_training(algo, args.preset, run_dir, args.seed, command_line(argv), resume=resume)
        run_training(plan, 0, args.device, progress=True)
    except Exception as exc:  # the training's own error (or traceback) first, then which training failed
        if isinstance(exc, StableTrackerError):
            print(f"error: {exc}", file=sys.stderr)
        else:
            traceback.print_exc()
        raise StableTrackerError(f"training {algo} failed (see its output above); rerun to resume") from None


def run(args: argparse.Namespace) -> int:
    """Train SHAC, PPO and SAC at one preset, evaluate them with the planner and follower on the
    paper's suites, and write the report. Each training resumes if its folder holds a checkpoint.
    SHAC is evaluated as it is shipped: its final policy (``--select``: its best
    snapshot on the selection suites, as the policies shipped before were chosen)."""
    out = Path(args.out)
    train_dirs = []
    for algo in args.algos:
        run_dir = out / "train" / algo
        train_dirs.append(run_dir)
        if (run_dir / "summary.json").is_file():
            print(f"[train {algo}] already finished: {run_dir}", file=sys.stderr)
            continue
        _train(algo, run_dir, args)
    names = [str(d) for d in train_dirs]
    if "shac" in args.algos and args.select:  # SHAC's best snapshot on the held-out selection suites
        i = args.algos.index("shac")
        best = train_dirs[i] / "best_policy.pt"
        if not (best.is_file() and (train_dirs[i] / "selection.json").is_file()):
            best = select_and_print(train_dirs[i], args.seed, args.max_runs, args.duration)
        else:
            print(f"[select shac] already selected: {best}", file=sys.stderr)
        names[i] = str(best)
    evaluate_and_report(names + ["planner", "follower"], args.suite, out / "eval", train_dirs, args)
    return 0
