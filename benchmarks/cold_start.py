"""First-run (empty compile cache) against warm-run wall time of a training recipe (issue: cold start).

``python benchmarks/cold_start.py [--preset quick] [--total-steps N] [--eager] [--eval]`` runs
``stabletracker train --preset P --seed 0`` twice in fresh processes, the first with
``TMPDIR`` and ``TORCHINDUCTOR_CACHE_DIR`` pointed at empty folders (what a user's first training
on a fresh machine pays: torch.compile lowers and builds every compiled region, and inductor
precompiles its C++ header, which it keeps under ``$TMPDIR/torchinductor_$USER`` whatever
``TORCHINDUCTOR_CACHE_DIR`` says), the second with those folders as the first left them
(torch's FX-graph and AOT-autograd caches: what every later training pays). It
prints both wall times, their difference (the first run's compile overhead) and this machine's
dense matmul GFLOP/s (machines differ ~10x), and whether the overhead meets the speed issue's
goal: at most 15 s or 10 % of the warm run, whichever is larger. With ``--eager`` also a third run
with ``compile_dynamics=false`` (nothing compiled). With ``--eval`` the same pair for
``stabletracker eval --policy checkpoints/shac_quick --suite quick`` instead (evaluation flies
eagerly, so its first run should pay nothing). A figure only when nothing else runs on the machine.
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


def timed_run(command: list[str], out: Path, cache: Path) -> float:
    """Wall time of ``stabletracker COMMAND --out OUT`` in a fresh process with its caches under ``cache``."""
    (cache / "tmp").mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(cache / "inductor"), "TMPDIR": str(cache / "tmp")}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "stabletracker", *command, "--out", str(out)], env=env, check=True,
                   stdout=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--total-steps", type=int, help="shorten the recipe (the compile overhead stays)")
    ap.add_argument("--eager", action="store_true", help="also time the recipe with nothing compiled")
    ap.add_argument("--eval", action="store_true", help="time the quick evaluation suite instead of a training")
    args = ap.parse_args()
    extra = [f"total_steps={args.total_steps}"] if args.total_steps else []
    if args.eval:
        policy = Path(__file__).resolve().parents[1] / "checkpoints" / "shac_quick"
        command = ["eval", "--policy", str(policy), "--suite", "quick"]
    else:
        command = ["train", "--preset", args.preset, "--seed", "0", "--quiet", *extra]
    print(f"matmul: {matmul_gflops():.0f} GFLOP/s; stabletracker {' '.join(command)}", flush=True)
    with tempfile.TemporaryDirectory(prefix="stabletracker_cold_") as tmp:
        root = Path(tmp)
        cold = timed_run(command, root / "cold", root / "cache")
        print(f"first run (empty compile cache): {cold:.1f} s", flush=True)
        warm = timed_run(command, root / "warm", root / "cache")
        print(f"warm run (cache from the first): {warm:.1f} s", flush=True)
        overhead, goal = cold - warm, max(15.0, 0.1 * warm)
        print(
            f"first-run compile overhead: {overhead:.1f} s ({100 * overhead / warm:.0f} % of the warm run); "
            f"goal <= {goal:.1f} s: {'met' if overhead <= goal else 'not met'}"
        )
        if args.eager and not args.eval:
            eager = timed_run([*command, "compile_dynamics=false"], root / "eager", root / "cache")
            print(f"eager run (compile_dynamics=false): {eager:.1f} s", flush=True)


if __name__ == "__main__":
    main()
