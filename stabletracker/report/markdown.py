"""report.md: inputs, embedded figures, result tables and the claims with their verdicts."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from stabletracker.report.claims import Verdict, f3
from stabletracker.report.load import METRICS, EvalInput, TrainingRun
from stabletracker.report.stats import distances_vary, group_table, speed_runs

CAPTIONS = {
    "trajectories": "Evaluation paths 8, B, D (top view, colour = curvature).",
    "training_curves": "Training reward (line, left axis) and test-mode reward (markers, right axis) against "
    "agent-steps; dotted lines mark target re-draws.",
    "error_curves": "e_H, e_V, e_d over time on D, B, 8 at 1.5 and 3.0 m/s from the front; grey = path curvature, "
    "dashed = target lost.",
    "accel": "Sudden acceleration 0.5 -> 4.0 m/s and braking back: target speed, errors, height above the target, "
    "pitch, and first-person camera frames (central 10 % box dashed).",
    "perspectives": "Trajectory 8 at 1.5 m/s from each start perspective: top view and errors.",
    "heatmap": "Accuracy (mean |error|) and stability (mean 0.5 s window std) per policy and speed.",
    "distance": "Accuracy and stability against the tracking distance.",
    "maneuver": "Maneuver sequence: top view, height and errors over time.",
    "run": "One run animated: top view and the drone's camera view.",
}
COLUMNS = [f"mae {m}" for m in METRICS] + [f"std {m}" for m in METRICS]


def _rel(path: Path, start: Path) -> str:
    return Path(os.path.relpath(path, start)).as_posix()


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


def _group_rows(ev: EvalInput, key: str, only_d3: bool) -> list[list[str]]:
    rows = []
    for p in ev.policies:
        runs = speed_runs(p.runs)[0] if only_d3 else p.runs
        for value, stats in group_table(runs, key).items():
            name = f"{value:g}" if isinstance(value, float) else str(value)
            rows.append([p.label, name, *(f3(stats[c]) for c in COLUMNS), f3(100 * stats["lost_fraction"]),
                         str(int(stats["runs"]))])  # fmt: skip
    return rows


def eval_section(ev: EvalInput, out_dir: Path) -> list[str]:
    """Tables of one eval input: overall, per speed, per trajectory, per distance (if several)."""
    lines = [f"### `{ev.path}` (suite {ev.suite}, seed {ev.seed}, dt {ev.dt_s:g} s, "
             f"{ev.duration_s:g} s runs)", ""]  # fmt: skip
    head = ["policy", "source", *COLUMNS, "lost %", "runs"]
    rows = []
    for p in ev.policies:
        o = p.aggregate["overall"]
        stats = [f3(o[part][m]) for part in ("mae", "std") for m in METRICS]
        n_runs = str(o.get("runs", len(p.runs)))
        rows.append([p.label, f"`{p.source}`" if p.source else "", *stats, f3(100 * o["lost_fraction"]), n_runs])
    lines += ["Overall (from eval.json; e_d and its std in m, std = mean 0.5 s moving-window std):", ""]
    lines += _table(head, rows)
    vary = any(distances_vary(p.runs) for p in ev.policies)
    note = " (runs at d = 3.0 m only)" if vary else ""
    groups = (("speed", "speed [m/s]"), ("trajectory", "trajectory"), ("perspective", "perspective [deg]"),
              ("start_tilt", "start tilt [deg]"))  # fmt: skip
    for key, title in groups:
        rows = _group_rows(ev, key, vary)
        if len({r[1] for r in rows}) > 1 or key in ("speed", "trajectory"):
            lines += [f"Per {key}{note}:", ""] + _table(["policy", title, *COLUMNS, "lost %", "runs"], rows)
    if vary:
        lines += ["Per distance (all runs):", ""]
        lines += _table(["policy", "distance [m]", *COLUMNS, "lost %", "runs"], _group_rows(ev, "distance", False))
    for p in ev.policies:
        if isinstance(p.planner_stats, dict):
            nums = [f"{k} {f3(float(v))}" for k, v in p.planner_stats.items()
                    if isinstance(v, (int, float)) and not isinstance(v, bool)]  # fmt: skip
            if nums:
                lines += [f"Planner statistics ({p.label}): " + ", ".join(nums), ""]
    return lines


def training_section(trainings: list[TrainingRun], out_dir: Path) -> list[str]:
    """One row per training run: final training reward, best test reward, steps, steps/s."""
    rows = []
    for r in trainings:
        m = r.metrics
        final = f3(float(m["reward/mean_per_step"][1][-1])) if "reward/mean_per_step" in m else "n/a"
        best = "n/a"
        if "eval/reward_per_step" in m:
            steps, vals = m["eval/reward_per_step"]
            k = int(np.argmax(vals))
            best = f"{f3(float(vals[k]))} at {f3(float(steps[k]))}"
        # Whole agent-steps/s: f3 switches format at 1e4, which mixed "2690.550" with "10,282".
        sps = f"{float(np.median(m['charts/agent_steps_per_s'][1])):,.0f}" if "charts/agent_steps_per_s" in m else "n/a"
        interval = r.redraw_interval_steps
        rows.append([r.algo, f"`{r.path}`", f3(float(r.final_step)), final, best, sps,
                     f3(float(interval)) if interval else "never"])  # fmt: skip
    head = ["algorithm", "run", "agent-steps", "final training reward", "best test reward (step)",
            "agent-steps/s (median)", "re-draw every"]  # fmt: skip
    return ["## Training runs", ""] + _table(head, rows)


def claims_section(verdicts: list[Verdict]) -> list[str]:
    lines = ["## Claims", "", "Claims of the paper (its Sec. IV-V, listed in docs/sources.md), judged on these inputs. "
             "Rules: `stabletracker/report/claims.py`.", ""]  # fmt: skip
    for v in verdicts:
        lines += [f"- **{v.claim}** {v.title}: **{v.verdict}**. {v.detail}."]
    return lines + [""]


def write_markdown(
    out_dir: Path,
    evals: list[EvalInput],
    trainings: list[TrainingRun],
    figures: dict[str, list[Path]],
    skipped: dict[str, str],
    verdicts: list[Verdict],
) -> Path:
    """Write ``out_dir/report.md`` and return its path."""
    lines = ["# StableTracker report", "", "## Inputs", ""]
    for ev in evals:
        labels = ", ".join(p.label for p in ev.policies)
        lines.append(f"- evaluation `{ev.path}`: suite {ev.suite}, policies {labels}")
    for r in trainings:
        lines.append(f"- training run `{r.path}`: {r.algo}, {f3(float(r.final_step))} agent-steps")
    lines += ["", "## Figures", ""]
    for name, paths in figures.items():
        png = next((p for p in paths if p.suffix == ".png"), paths[0])
        others = ", ".join(f"[{p.suffix[1:]}]({_rel(p, out_dir)})" for p in paths if p != png)
        lines += [f"### {name}", "", f"![{name}]({_rel(png, out_dir)})", "", CAPTIONS.get(name, "") +
                  (f" ({others})" if others else ""), ""]  # fmt: skip
    for name, why in skipped.items():
        lines += [f"- figure `{name}` skipped: {why}"]
    lines += ["", "## Evaluation results", ""] if evals else []
    for ev in evals:
        lines += eval_section(ev, out_dir)
    if trainings:
        lines += training_section(trainings, out_dir)
    lines += claims_section(verdicts)
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
