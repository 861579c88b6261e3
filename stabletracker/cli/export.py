"""``stabletracker export``: a trained policy as ONNX, normaliser inside (stabletracker/export.py)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    x = sub.add_parser("export", help="export a trained policy to ONNX (normaliser inside)")
    x.add_argument("--checkpoint", required=True, help="policy.pt, checkpoint.pt or a run folder")
    x.add_argument("--onnx", required=True, help="output .onnx path")
    x.add_argument("--latency", action="store_true", help="also print single-observation latency")
    x.add_argument("--force", action="store_true", help="replace the --onnx file if it exists")
    x.set_defaults(func=run, output_files={"onnx": "--onnx"})


def run(args: argparse.Namespace) -> int:
    from stabletracker.export import export_onnx, inference_latency

    err = export_onnx(args.checkpoint, args.onnx)
    print(f"wrote {args.onnx} (onnxruntime vs torch max |diff| {err:.1e})")
    if args.latency:
        for name, r in inference_latency(args.checkpoint, args.onnx).items():
            print(f"{name:>12}: median {r['median_us']:.1f} us, p99 {r['p99_us']:.1f} us per observation")
    return 0
