"""SHAC training throughput of this tree against a git revision, both measured in one call:
``python benchmarks/throughput_ratio.py REV [--preset quick] [--rounds 3] [--windows 5]``.

The revision's package is unpacked (``git archive``) into a temporary folder. Each round runs
``stabletracker.bench.run_training_benchmark`` once for the revision and once for this tree, each
in a fresh process, the order alternating between rounds, so that the host's drift (this 2-core
VM's speed wanders by 20-30 % within minutes) falls on both alike. Per round it prints both
agent-steps/s and their ratio; at the end the median of the per-round ratios, which is the figure.
Every process prints the dense 512-wide matmul GFLOP/s it measured before its windows. A
figure only when nothing else runs on the machine. The compile cache is shared: the first
round of each side may compile; compilation is outside the timed windows either way.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROBE = """
import json, sys
from stabletracker.runtime import configure_process
configure_process(threads={threads})
from stabletracker.bench import run_training_benchmark
rows = run_training_benchmark([{preset!r}], windows={windows})
print("ROW " + json.dumps(rows[0]))
"""


def _unpack(rev: str, into: Path) -> Path:
    archive = into / "rev.tar"
    with archive.open("wb") as out:
        done = subprocess.run(["git", "archive", rev, "stabletracker"], cwd=REPO, stdout=out, stderr=subprocess.PIPE,
                              text=True)  # fmt: skip
    if done.returncode != 0:
        raise SystemExit(f"error: no package at revision {rev!r} ({done.stderr.strip().splitlines()[-1:]})")
    with tarfile.open(archive) as tar:
        tar.extractall(into / "tree", filter="data")
    return into / "tree"


def _measure(tree: Path, preset: str, windows: int, threads: int) -> tuple[float, str]:
    code = PROBE.format(preset=preset, windows=windows, threads=threads)
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"error: the benchmark in {tree} failed: {out.stderr.strip().splitlines()[-1:]}")
    lines = out.stdout.splitlines()
    row = json.loads(next(line for line in lines if line.startswith("ROW "))[4:])
    gflops = next(line for line in lines if "GFLOP/s" in line).split("matmul ")[1].split(" GFLOP/s")[0]
    return row["agent_steps_per_s"], gflops


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the git revision to compare against, e.g. main or a commit")
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--windows", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.windows < 1:
        print("error: --rounds and --windows must be >= 1", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="throughput_ratio_") as tmp:
        base = _unpack(args.rev, Path(tmp))
        sides = {args.rev: base, "this tree": REPO}
        ratios = []
        for r in range(args.rounds):
            order = list(sides.items()) if r % 2 == 0 else list(sides.items())[::-1]
            rates = {}
            for name, tree in order:
                rates[name], gflops = _measure(tree, args.preset, args.windows, args.threads)
                print(f"round {r + 1}: {name:>12}: {rates[name]:8.0f} agent-steps/s (matmul {gflops} GFLOP/s)",
                      flush=True)
            ratios.append(rates["this tree"] / rates[args.rev])
            print(f"round {r + 1}: ratio this tree / {args.rev} = {ratios[-1]:.2f}", flush=True)
    print(f"{args.preset}: throughput ratio this tree / {args.rev}, median of {args.rounds} rounds: "
          f"{statistics.median(ratios):.2f} (rounds: {', '.join(f'{x:.2f}' for x in ratios)})")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
