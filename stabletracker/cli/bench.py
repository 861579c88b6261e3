"""``stabletracker bench``: simulator and training throughput, policy latency (stabletracker/bench.py)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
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
    b.add_argument("--presets", nargs="+", default=["quick", "paper"], help="SHAC presets for --what training")
    b.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from stabletracker.bench import run_benchmark, run_training_benchmark
    from stabletracker.runtime import configure_process

    configure_process()  # as `train` runs: subnormal floats flushed

    modes = (False,) if args.no_compile else (False, True)
    if args.what in ("sim", "all"):
        run_benchmark(sizes=args.agents, substeps=args.substeps, compile_modes=modes)
    if args.what in ("training", "all"):
        from stabletracker.algorithms.shac.config import preset

        for name in args.presets:  # a bad name fails before any benchmark runs
            preset(name)
        run_training_benchmark(args.presets)
    if args.what in ("export", "all") and args.policy:
        import tempfile

        from stabletracker.export import export_onnx, inference_latency

        with tempfile.TemporaryDirectory() as tmp:
            onnx_path = f"{tmp}/policy.onnx"
            export_onnx(args.policy, onnx_path)
            for name, r in inference_latency(args.policy, onnx_path).items():
                print(f"inference {name:>12}: median {r['median_us']:.1f} us, p99 {r['p99_us']:.1f} us")
    return 0
