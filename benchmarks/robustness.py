"""The robustness table of docs/robustness.md: every policy under each perturbation of the vehicle
and world (``stabletracker eval --perturb``), nominal first.

``python benchmarks/robustness.py`` evaluates each row of :data:`ROWS` with
:func:`~stabletracker.evaluation.compare.evaluate_policies` (the code path of ``stabletracker eval
--policy P ... --trajectory 8 B D --speed 1.5 3 --perspective 0 180 --perturb K=V``) and writes one
table per policy: mean |e_H|, mean |e_V| and lost fraction over 8/B/D at each speed, between the
``<!-- table -->`` and ``<!-- /table -->`` lines of ``--out``. Each finished row is kept in
``--cache`` (JSON), so an interrupted run resumes; ``--rows`` picks rows by label.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import time
from pathlib import Path

import torch

from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.evaluation.spec import RunSpec

POLICIES = ("checkpoints/shac_quick", "checkpoints/ppo_quick", "checkpoints/sac_quick", "follower", "planner")
TRAJECTORIES = ("8", "B", "D")
SPEEDS_MPS = (1.5, 3.0)
# Each row: ``eval --perturb`` items. The ranges: mass +-20 %, inertia +-30 %, motor time
# constant 20-60 ms (nominal 33 ms), command delay 0-3 steps (0 is nominal), thrust-to-weight
# -20 %, wind 3 m/s with gusts, camera mount pitch +-5 deg.
ROWS: tuple[tuple[str, ...], ...] = (
    (),
    ("mass_scale=0.8",),
    ("mass_scale=1.2",),
    ("inertia_scale=0.7",),
    ("inertia_scale=1.3",),
    ("motor_time_constant_s=0.02",),
    ("motor_time_constant_s=0.06",),
    ("command_delay_steps=1",),
    ("command_delay_steps=2",),
    ("command_delay_steps=3",),
    ("thrust_scale=0.8",),
    ("wind_mps=3", "gust_mps=1.5"),
    ("camera_pitch_deg=5",),
    ("camera_pitch_deg=-5",),
)


def specs(duration_s: float, perspectives_deg: list[float]) -> list[RunSpec]:
    return [RunSpec(t, v, 3.0, p, duration_s) for t in TRAJECTORIES for v in SPEEDS_MPS for p in perspectives_deg]


def evaluate_row(items: tuple[str, ...], policies: list[str], runs: list[RunSpec], planner_runs: list[RunSpec]) -> dict:
    """{label: {speed: {e_H, e_V, lost}}, "wall_s": {label: s}} of one perturbation row; the
    planner (if among ``policies``) on ``planner_runs``, the others on ``runs``."""
    perturbation = Perturbation.from_items(list(items))
    others = [p for p in policies if p != "planner"]
    entries = evaluate_policies(others, runs, seed=0, perturb=perturbation)["policies"] if others else []
    if "planner" in policies:
        entries += evaluate_policies(["planner"], planner_runs, seed=0, perturb=perturbation)["policies"]
    out: dict = {"wall_s": {}}
    for entry in entries:
        per_speed = entry["aggregate"]["per_speed"]
        out[entry["label"]] = {
            k: {"e_H": g["mae"]["e_H"], "e_V": g["mae"]["e_V"], "lost": g["lost_fraction"]}
            for k, g in per_speed.items()
        }
        out["wall_s"][entry["label"]] = entry["wall_time_s"]
    return out


def markdown(cache: dict, labels: list[str], header: str) -> str:
    lines = [header]
    for label in labels:
        lines += ["", f"### {label}", "",
                  "| perturbation | 1.5 m/s: \\|e_H\\| | \\|e_V\\| | lost | 3 m/s: \\|e_H\\| | \\|e_V\\| | lost |",
                  "|---|---|---|---|---|---|---|"]  # fmt: skip
        for items in ROWS:
            row = cache.get(Perturbation.from_items(list(items)).label(), {}).get(label)
            if row is None:
                continue
            cells = [f"{row[s]['e_H']:.3f} | {row[s]['e_V']:.3f} | {row[s]['lost']:.3f}" for s in ("1.5", "3.0")]
            lines.append(f"| {' '.join(items) or 'nominal'} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policies", nargs="+", default=list(POLICIES))
    ap.add_argument("--duration", type=float, default=30.0, help="seconds simulated per run")
    ap.add_argument("--perspectives", type=float, nargs="+", default=[0.0, 180.0])
    ap.add_argument("--planner-perspectives", type=float, nargs="+", default=[0.0],
                    help="the planner's subset (it costs ~15 s per 30 s run on a shared 2-core CPU)")
    ap.add_argument("--rows", nargs="*", help="labels of the rows to run (default: all)")
    ap.add_argument("--cache", default="docs/results/robustness.json")
    ap.add_argument("--out", default="docs/robustness.md", help="the page whose table block is replaced")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    runs, planner_runs = specs(args.duration, args.perspectives), specs(args.duration, args.planner_perspectives)
    cache_path = Path(args.cache)
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    for items in ROWS:
        label = Perturbation.from_items(list(items)).label()
        if label in cache or (args.rows is not None and label not in args.rows):
            continue
        tic = time.perf_counter()
        cache[label] = evaluate_row(items, args.policies, runs, planner_runs)
        cache_path.parent.mkdir(parents=True, exist_ok=True)
        cache_path.write_text(json.dumps(cache, indent=1))
        walls = ", ".join(f"{k} {v:.0f} s" for k, v in cache[label]["wall_s"].items())
        print(f"{datetime.datetime.now().isoformat(timespec='seconds')} {label}: "
              f"{time.perf_counter() - tic:.0f} s ({walls}), load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    labels = [k for k in next(iter(cache.values()), {}) if k != "wall_s"]
    header = (f"<!-- generated by benchmarks/robustness.py: runs of {args.duration:g} s, 8/B/D x {SPEEDS_MPS} m/s, "
              f"perspectives {args.perspectives} deg (planner: {args.planner_perspectives}), d = 3 m, "
              "seed 0 -->")  # fmt: skip
    out = Path(args.out)
    page = out.read_text() if out.exists() else "<!-- table -->\n<!-- /table -->\n"
    table = f"<!-- table -->\n{markdown(cache, labels, header)}<!-- /table -->"
    out.write_text(re.sub(r"<!-- table -->.*<!-- /table -->", lambda _: table, page, flags=re.S))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
