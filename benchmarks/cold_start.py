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
goal: at most 15 s or 10 % of the warm run, whichever is larger. Beside each wall time, the CPU
time the whole machine was busy meanwhile (all cores, from ``/proc/stat``: every process counts,
the compile workers and the warm-up child too, so it is a figure only alone). The first run's CPU
time over the core count, less the warm run's wall time, is the least overhead that any schedule
of the same work could reach (compiling in background processes; eager windows meanwhile only add
work).

``--eager`` adds a third run with ``compile_dynamics=false`` (nothing compiled). ``--eval`` times
``stabletracker eval --policy checkpoints/shac_quick --suite quick`` instead (evaluation flies
eagerly, so its first run should pay nothing). ``--machine-caches`` builds the instruction-set
probes and the C++ header (dynamics/warmup.py: once per machine, whatever is compiled) before the
first run, which then pays for its own graphs only. A figure only when nothing else runs on the
machine.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from stabletracker.bench import matmul_gflops


def busy_cpu_s(stat: str | None = None) -> float:
    """CPU seconds all cores have been busy since boot, from the text of ``/proc/stat`` (read when
    ``stat`` is None; NaN where there is none)."""
    try:
        text = Path("/proc/stat").read_text() if stat is None else stat
        fields = [int(x) for x in text.split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return math.nan
    # user, nice, system, irq, softirq (not idle, iowait or the time the hypervisor stole)
    return (sum(fields[:3]) + sum(fields[5:7])) / os.sysconf("SC_CLK_TCK")


def cache_env(cache: Path) -> dict[str, str]:
    """The environment of a process whose compile caches (both homes) are under ``cache``."""
    (cache / "tmp").mkdir(parents=True, exist_ok=True)
    return {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(cache / "inductor"), "TMPDIR": str(cache / "tmp")}


def timed_run(command: list[str], out: Path, cache: Path) -> tuple[float, float]:
    """Wall time and the machine's busy CPU time of ``stabletracker COMMAND --out OUT`` in a fresh
    process with its caches under ``cache``."""
    t0, cpu0 = time.perf_counter(), busy_cpu_s()
    subprocess.run([sys.executable, "-m", "stabletracker", *command, "--out", str(out)], env=cache_env(cache),
                   check=True, stdout=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t0, busy_cpu_s() - cpu0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--total-steps", type=int, help="shorten the recipe (the compile overhead stays)")
    ap.add_argument("--eager", action="store_true", help="also time the recipe with nothing compiled")
    ap.add_argument("--eval", action="store_true", help="time the quick evaluation suite instead of a training")
    ap.add_argument(
        "--machine-caches",
        action="store_true",
        help="build torch's once-per-machine caches before the first run (its own graphs only)",
    )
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
        if args.machine_caches:  # what the warm-up child builds: the same for every compiled program
            warm_up = "from stabletracker.dynamics.warmup import warm_caches; warm_caches()"
            subprocess.run([sys.executable, "-c", warm_up], env=cache_env(root / "cache"), check=True)
            print("machine caches built first (vector instruction-set probes, C++ header)", flush=True)
        cold, cold_cpu = timed_run(command, root / "cold", root / "cache")
        print(f"first run (empty compile cache): {cold:.1f} s (CPU {cold_cpu:.1f} s)", flush=True)
        warm, warm_cpu = timed_run(command, root / "warm", root / "cache")
        print(f"warm run (cache from the first): {warm:.1f} s (CPU {warm_cpu:.1f} s)", flush=True)
        overhead, goal = cold - warm, max(15.0, 0.1 * warm)
        print(
            f"first-run compile overhead: {overhead:.1f} s ({100 * overhead / warm:.0f} % of the warm run); "
            f"goal <= {goal:.1f} s: {'met' if overhead <= goal else 'not met'}",
            flush=True,
        )
        cores = os.cpu_count() or 1
        # The first run's work cannot finish sooner than its CPU time spread over every core.
        floor = cold_cpu / cores - warm
        print(f"extra CPU time of the first run: {cold_cpu - warm_cpu:.1f} s; however that work were scheduled "
              f"on {cores} cores, the overhead would be at least {floor:.1f} s", flush=True)  # fmt: skip
        if args.eager and not args.eval:
            eager, eager_cpu = timed_run([*command, "compile_dynamics=false"], root / "eager", root / "cache")
            print(f"eager run (compile_dynamics=false): {eager:.1f} s (CPU {eager_cpu:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
