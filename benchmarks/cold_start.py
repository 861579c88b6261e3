"""First-run (empty compile cache) against warm-run wall time of a training recipe (issue: cold start).

``python benchmarks/cold_start.py [--preset quick] [--total-steps N] [--eager]`` runs
``stabletracker train --preset P --seed 0`` twice in fresh processes, the first with
``TMPDIR`` and ``TORCHINDUCTOR_CACHE_DIR`` pointed at empty folders (what a user's first training
on a fresh machine pays: torch.compile lowers and builds every compiled region, and inductor
precompiles its C++ header, which it keeps under ``$TMPDIR/torchinductor_$USER`` whatever
``TORCHINDUCTOR_CACHE_DIR`` says), the second with those folders as the first left them
(torch's FX-graph and AOT-autograd caches: what every later training pays). It
prints both wall times, their difference (the first run's compile overhead) and this machine's
dense matmul GFLOP/s (machines differ ~10x); with ``--eager`` also a third run with
``compile_dynamics=false`` (nothing compiled). A figure only when nothing else runs on the machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from stabletracker.bench import matmul_gflops


def timed_train(out: Path, cache: Path, preset: str, extra: list[str]) -> float:
    (cache / "tmp").mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(cache / "inductor"), "TMPDIR": str(cache / "tmp")}
    cmd = [sys.executable, "-m", "stabletracker", "train", "--preset", preset, "--seed", "0", "--out", str(out),
           "--quiet", *extra]  # fmt: skip
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--total-steps", type=int, help="shorten the recipe (the compile overhead stays)")
    ap.add_argument("--eager", action="store_true", help="also time the recipe with nothing compiled")
    args = ap.parse_args()
    extra = [f"total_steps={args.total_steps}"] if args.total_steps else []
    print(f"matmul: {matmul_gflops():.0f} GFLOP/s; stabletracker train --preset {args.preset} --seed 0 "
          f"{' '.join(extra)}".rstrip(), flush=True)  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="stabletracker_cold_") as tmp:
        root = Path(tmp)
        cold = timed_train(root / "cold", root / "cache", args.preset, extra)
        print(f"first run (empty compile cache): {cold:.1f} s", flush=True)
        warm = timed_train(root / "warm", root / "cache", args.preset, extra)
        print(f"warm run (cache from the first): {warm:.1f} s", flush=True)
        print(f"first-run compile overhead: {cold - warm:.1f} s ({100 * (cold - warm) / warm:.0f} % of the warm run)")
        if args.eager:
            eager = timed_train(root / "eager", root / "cache", args.preset, [*extra, "compile_dynamics=false"])
            print(f"eager run (compile_dynamics=false): {eager:.1f} s", flush=True)


if __name__ == "__main__":
    main()
