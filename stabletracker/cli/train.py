"""``stabletracker train``: one training run of SHAC (ours), PPO or SAC (stabletracker/training.py)."""

from __future__ import annotations

import argparse
import sys

from stabletracker.cli._args import seed
from stabletracker.cli._common import command_line, run_training


def add_parser(sub) -> None:
    t = sub.add_parser("train", help="train a tracking policy")
    t.add_argument("--algo", default="shac", help="shac (ours) | ppo | sac (Stable-Baselines3 baselines)")
    t.add_argument("--preset", default="quick",
                   help="quick (this CPU, minutes) | robust (quick over real-flight variation) | paper (GPU) | tiny")
    t.add_argument("--out", help="run folder (default runs/ALGO_PRESET_sSEED)")
    t.add_argument("--seed", type=seed, default=0)
    t.add_argument("--config", help="YAML file of config overrides (strict keys)")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR")
    t.add_argument("--device", default="cpu")
    t.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument(
        "overrides", nargs="*", help="key=value overrides, e.g. total_steps=1000000 task.num_scenes=8"
    )
    t.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stabletracker.algorithms.common.distributed import init_from_env
    from stabletracker.training import default_run_dir, plan_training

    init_from_env(args.device)  # under torchrun: join the process group (gloo on CPU, nccl on GPU)
    run_dir = Path(args.resume or args.out or default_run_dir(args.algo, args.preset, args.seed))
    plan = plan_training(args.algo, args.preset, run_dir, args.seed, command_line(sys.argv[1:]), args.config,
                         args.overrides, resume=bool(args.resume))  # fmt: skip
    run_training(plan, args.threads, args.device, progress=not args.quiet)
    return 0
