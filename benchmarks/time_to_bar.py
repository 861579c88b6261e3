"""Time to the bar, per seed, from a sweep: ``python benchmarks/time_to_bar.py SWEEP_DIR``.

A sweep (``stabletracker sweep --preset quick --seeds 0-9 --snapshots --out SWEEP_DIR``) trains
each seed with the default command and checks every snapshot and the final policy on the ``bar``
suite (unseen shapes 8, B, D at 1.5, 3 and 4.5 m, with the centring check; a measurement, never a
choice). This prints, per seed, the agent-steps and wall time at which a snapshot first passes,
whether the final policy passes and the run's whole recipe time, and the medians.

The recipe's time is the training's wall time plus, for a recipe that trims (the quick preset since
2026-12-15, afternoon: ``trim=true``), the vertical trim's (evaluation/trim.py, ~5 s), for a seed
whose *final* policy passes (the recipe ships the final policy; no selection step), NaN for one
whose final policy fails; a snapshot's time likewise includes the trim of that snapshot. Wall
times are those the runs recorded (``time.perf_counter`` inside the training loop, from the first
window to the last checkpoint, and around the trim); they are figures only when the sweep ran
alone on the machine (``--jobs 1``), which ``sweep.json`` records.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
from pathlib import Path


def rows_of(sweep_dir: Path) -> tuple[dict, list[dict]]:
    doc = json.loads((sweep_dir / "sweep.json").read_text())
    out = []
    for t in doc["trials"]:
        first = t.get("first_pass")
        out.append({
            "trial": Path(t["run"]).name,
            "first_pass_steps": first["agent_steps"] if first else None,
            "first_pass_s": first["wall_time_s"] if first else math.nan,
            "final_pass": t["pass"],
            "train_s": t["wall_time_s"],
            "recipe_s": t["wall_time_s"] if t["pass"] else math.nan,
            "has_snapshots": "snapshots" in t,
        })  # fmt: skip
    return doc, out


def _median(values: list[float]) -> float:
    """Median with failures (NaN) counted as slower than any success (a failed seed is not fast)."""
    ordered = sorted(values, key=lambda v: (math.isnan(v), v))
    return ordered[len(ordered) // 2] if len(ordered) % 2 else (
        statistics.fmean(ordered[len(ordered) // 2 - 1 : len(ordered) // 2 + 1]))  # fmt: skip


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__)
        return 2
    folder = Path(argv[0])
    if not (folder / "sweep.json").is_file():
        print(f"error: {folder / 'sweep.json'} not found (run stabletracker sweep --snapshots first)", file=sys.stderr)
        return 2
    doc, rows = rows_of(folder)
    print(f"sweep {folder}: preset {doc['preset']}, {doc['jobs']} job(s) x {doc['threads']} thread(s)"
          f"{'' if doc['jobs'] == 1 else ' (several at once: the wall times are not figures)'}")  # fmt: skip
    print(f"{'trial':>12} | {'first passing snapshot':>26} | {'final policy':>12} | {'recipe':>9}")
    for r in rows:
        first = ("not checked" if not r["has_snapshots"] else "none" if r["first_pass_steps"] is None
                 else f"{r['first_pass_steps'] / 1e6:.2f} M steps, {r['first_pass_s']:.0f} s")  # fmt: skip
        print(f"{r['trial']:>12} | {first:>26} | {'PASS' if r['final_pass'] else 'FAIL':>12} | {r['train_s']:>7.0f} s")
    passed = sum(r["final_pass"] for r in rows)
    median_train_s = statistics.median(r["train_s"] for r in rows)
    print(f"final policies passing: {passed}/{len(rows)}; median recipe time (training and any trim) "
          f"{median_train_s:.0f} s")
    print(f"median time to a passing final policy (a failing seed counts as slowest): "
          f"{_words(_median([r['recipe_s'] for r in rows]))}")  # fmt: skip
    if any(r["has_snapshots"] for r in rows):
        with_snap = sum(r["first_pass_steps"] is not None for r in rows)
        print(f"seeds with a passing snapshot: {with_snap}/{len(rows)}; median time to the first one: "
              f"{_words(_median([r['first_pass_s'] for r in rows]))}")  # fmt: skip
    return 0


def _words(seconds: float) -> str:
    return "none: fewer than half the seeds got there" if math.isnan(seconds) else f"{seconds:.0f} s"


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
