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
    """A built-in baseline by name, or a trained checkpoint (policy.pt, checkpoint.pt, run folder)."""
    from pathlib import Path

    from stabletracker.baselines.follower import FollowerPolicy

    if name == "follower":
        return FollowerPolicy()
    if Path(name).exists() or name.endswith(".pt"):
        from stabletracker.algorithms.common.policy import LearnedPolicy

        path = Path(name)
        if path.is_dir():
            path = path / "policy.pt"
        return LearnedPolicy.load(path)
    raise StableTrackerError(
        f"unknown policy '{name}' (built-in: {', '.join(BUILTIN_POLICIES)}, or a checkpoint path)")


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
    doc = {"policy": getattr(policy, "name", args.policy), "runs": result.summary()}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        _print_table(doc)
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    import shlex
    from pathlib import Path

    import torch

    from stabletracker.algorithms.runner import check_run_dir, train
    from stabletracker.algorithms.shac import SHAC, preset, replace_nested
    from stabletracker.config import apply_overrides, from_dict, load_yaml

    from stabletracker.algorithms.common.distributed import init_from_env

    init_from_env(args.device)  # under torchrun: join the process group (gloo on CPU, nccl on GPU)
    if args.algo != "shac":
        raise StableTrackerError(f"unknown algorithm '{args.algo}' (available: shac)")
    run_dir = Path(args.resume or args.out or f"runs/{args.algo}_{args.preset}_s{args.seed}")
    check_run_dir(run_dir, resume=bool(args.resume))
    if args.resume:
        saved = load_yaml(run_dir / "config.yaml")
        seed = int(saved.pop("seed"))
        saved.pop("command", None)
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
    print(f"training {args.algo} ({args.preset if not args.resume else 'resumed'}) -> {run_dir}: "
          f"{cfg.total_steps:,} agent-steps, {cfg.task.num_agents} agents in "
          f"{cfg.task.num_scenes} scenes, seed {seed}", file=sys.stderr)
    algo = SHAC(cfg, seed=seed, device=args.device)
    summary = train(algo, cfg, run_dir, seed, command, resume=bool(args.resume),
                    progress=not args.quiet)
    print(json.dumps({k: summary[k] for k in summary if not k.startswith("losses/")}, indent=2))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from stabletracker.export import export_onnx, inference_latency

    err = export_onnx(args.checkpoint, args.onnx)
    print(f"wrote {args.onnx} (onnxruntime vs torch max |diff| {err:.1e})")
    if args.latency:
        for name, r in inference_latency(args.checkpoint, args.onnx).items():
            print(f"{name:>12}: median {r['median_us']:.1f} us, p99 {r['p99_us']:.1f} us per observation")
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
    e.add_argument("--policy", default="follower", help="follower, or a trained policy file / run folder")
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

    t = sub.add_parser("train", help="train a tracking policy")
    t.add_argument("--algo", default="shac", help="shac")
    t.add_argument("--preset", default="quick", help="quick (this CPU, minutes) | paper (GPU scale) | tiny")
    t.add_argument("--out", help="run folder (default runs/ALGO_PRESET_sSEED)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--config", help="YAML file of config overrides (strict keys)")
    t.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR")
    t.add_argument("--device", default="cpu")
    t.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("overrides", nargs="*", help="key=value overrides, e.g. total_steps=1000000 task.num_scenes=8")
    t.set_defaults(func=cmd_train)

    b = sub.add_parser("bench", help="simulator throughput (agent-steps/s)")
    b.add_argument("--agents", type=int, nargs="+", default=[256, 4096])
    b.add_argument("--substeps", type=int, default=6)
    b.add_argument("--no-compile", action="store_true", help="eager only")
    b.set_defaults(func=cmd_bench)

    x = sub.add_parser("export", help="export a trained policy to ONNX (normaliser inside)")
    x.add_argument("--checkpoint", required=True, help="policy.pt, checkpoint.pt or a run folder")
    x.add_argument("--onnx", required=True, help="output .onnx path")
    x.add_argument("--latency", action="store_true", help="also print single-observation latency")
    x.set_defaults(func=cmd_export)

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
