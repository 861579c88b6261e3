"""The sim-to-sim gap as markdown tables: ``python benchmarks/sim_gap.py OURS_DIR ROTORPY_DIR``.

Each folder is an ``eval --out`` of one policy on the same runs, one in our simulator and one
with ``--sim rotorpy`` (docs/second_simulator.md gives the commands). Prints the bar's checks
(evaluation/bar.py, with the centring check) side by side, then per speed at each distance the
mean |e_H|, |e_V|, |e_d| and the mean / max lost fraction.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

from stabletracker.evaluation.bar import check_bar


def _runs(folder: Path) -> tuple[dict, list[dict]]:
    doc = json.loads((folder / "eval.json").read_text())
    return doc, doc["policies"][0]["runs"]


def _per_speed(runs: list[dict]) -> dict[tuple[float, float], dict[str, float]]:
    groups: dict[tuple[float, float], list[dict]] = defaultdict(list)
    for r in runs:
        groups[(r["distance"], r["speed"])].append(r)
    out = {}
    for key, g in sorted(groups.items()):
        n = len(g)
        out[key] = {
            "runs": n,
            **{k: sum(r["mae"][k] for r in g) / n for k in ("e_H", "e_V", "e_d")},
            "lost_mean": sum(r["lost_fraction"] for r in g) / n,
            "lost_max": max(r["lost_fraction"] for r in g),
        }
    return out


def main(ours_dir: str, rotorpy_dir: str) -> None:
    (doc_a, a), (doc_b, b) = _runs(Path(ours_dir)), _runs(Path(rotorpy_dir))
    key = [(r["trajectory"], r["speed"], r["distance"], r["perspective_deg"]) for r in a]
    if key != [(r["trajectory"], r["speed"], r["distance"], r["perspective_deg"]) for r in b]:
        raise SystemExit("error: the two evaluations are not of the same runs")
    sim = doc_b.get("sim", "ours")
    print(f"{len(a)} runs, seed {doc_a['seed']}; right: {sim}\n")
    bar_a, bar_b = check_bar(a, centring=True), check_bar(b, centring=True)
    print("| bar check | limit | ours | RotorPy |")
    print("|---|---|---|---|")
    for name, ca in bar_a["checks"].items():
        cb = bar_b["checks"][name]
        cell = lambda c: f"{c['value']:.4f} {'pass' if c['pass'] else '**FAIL**'}"  # noqa: E731
        label = name.replace("|", "\\|")  # a markdown cell
        print(f"| {label} | {ca['limit']:g} | {cell(ca)} | {cell(cb)} |")
    print(f"| **bar** | | {'pass' if bar_a['pass'] else 'FAIL'} | {'pass' if bar_b['pass'] else 'FAIL'} |\n")
    print("| d m | speed m/s | runs | \\|e_H\\| ours / RotorPy | \\|e_V\\| ours / RotorPy | \\|e_d\\| m ours / RotorPy "
          "| lost mean (max) ours | lost mean (max) RotorPy |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    ga, gb = _per_speed(a), _per_speed(b)
    for (d, v), x in ga.items():
        y = gb[(d, v)]
        print(
            f"| {d:g} | {v:g} | {x['runs']} | {x['e_H']:.4f} / {y['e_H']:.4f} | {x['e_V']:.4f} / {y['e_V']:.4f} | "
            f"{x['e_d']:.3f} / {y['e_d']:.3f} | {100 * x['lost_mean']:.2f} % ({100 * x['lost_max']:.1f} %) | "
            f"{100 * y['lost_mean']:.2f} % ({100 * y['lost_max']:.1f} %) |"
        )
    wall = [d["policies"][0]["wall_time_s"] for d in (doc_a, doc_b)]
    print(f"\nwall time: ours {wall[0]:.0f} s, RotorPy {wall[1]:.0f} s")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__.splitlines()[0])
    main(sys.argv[1], sys.argv[2])
