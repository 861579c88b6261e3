"""The report's figures from aggregates and training logs; the series figures live in
:mod:`stabletracker.report.figures_series`.

Each figure function takes the loaded inputs and returns a matplotlib Figure, or a string saying
which data is missing (the figure is then skipped, not an error).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from stabletracker.report.load import METRICS, EvalInput, TrainingRun  # noqa: E402
from stabletracker.report.stats import GRID_SUITES, filter_runs, gather, group, mean_stat, speed_runs  # noqa: E402
from stabletracker.report.style import METRIC_LABEL, color_of  # noqa: E402

FigureFn = Callable[[list[EvalInput], list[TrainingRun]], "Figure | str"]
MAX_REDRAW_LINES = 200


def save(fig: Figure, base: Path, formats: tuple[str, ...]) -> list[Path]:
    """Write ``base.<fmt>`` for each format and close the figure."""
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        path = base.with_suffix(f".{fmt}")
        fig.savefig(path, dpi=110)
        paths.append(path)
    plt.close(fig)
    return paths


def trajectories_figure(base: Path, formats: tuple[str, ...]) -> list[Path]:
    """Top view of the evaluation shapes 8, B, D, drawn by :func:`stabletracker.targets.plot.plot_shapes`."""
    from stabletracker.targets.plot import plot_shapes

    return [plot_shapes(base.with_suffix(f".{fmt}")) for fmt in formats]


def training_curves(evals: list[EvalInput], trainings: list[TrainingRun]) -> Figure | str:
    """Per training run: training reward (left axis), test-mode reward (markers, right axis),
    dotted lines at target re-draws."""
    runs = [r for r in trainings if "reward/mean_per_step" in r.metrics or "eval/reward_per_step" in r.metrics]
    if not runs:
        return "no training run folder with reward/mean_per_step or eval/reward_per_step"
    fig, axes = plt.subplots(1, len(runs), figsize=(5.2 * len(runs), 4.0), squeeze=False, constrained_layout=True)
    for i, (ax, run) in enumerate(zip(axes[0], runs, strict=True)):
        color = color_of(run.algo, i)
        if "reward/mean_per_step" in run.metrics:
            steps, vals = run.metrics["reward/mean_per_step"]
            ax.plot(steps, vals, color=color, lw=1.3, label="training reward")
        ax.set_xlabel("agent-steps")
        ax.set_ylabel("training reward per step", color=color)
        title = f"{run.algo.upper()} ({run.path.name})"
        interval = run.redraw_interval_steps
        if interval:
            points = np.arange(interval, run.final_step + 1, interval)
            if len(points) <= MAX_REDRAW_LINES:
                for x in points:
                    ax.axvline(x, color="0.6", ls=":", lw=0.8, zorder=0)
                title += f"\nre-draw every {interval:,} agent-steps (dotted)"
            else:
                title += f"\nre-draw every {interval:,} agent-steps (too many to draw)"
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        if "eval/reward_per_step" in run.metrics:
            twin = ax.twinx()
            steps, vals = run.metrics["eval/reward_per_step"]
            twin.plot(steps, vals, "D", color="k", ms=5, mfc="none", label="test-mode reward")
            twin.set_ylabel("test-mode reward per step")
            twin.legend(loc="lower right", fontsize=8)
        ax.legend(loc="upper left", fontsize=8)
    return fig


def _grid_entries(evals: list[EvalInput]):
    return [e for e in gather(evals, GRID_SUITES) if e.result.runs]


def heatmap(evals: list[EvalInput], trainings: list[TrainingRun]) -> Figure | str:
    """Mean |error| (accuracy) and windowed std (stability): rows policies, columns speeds."""
    entries = _grid_entries(evals)
    if not entries:
        return "no paper/quick/custom eval output with runs"
    per, only_d3 = {}, False
    for e in entries:
        runs, flag = speed_runs(e.result.runs)
        only_d3 |= flag
        per[e.label] = group(runs, "speed")
    speeds = sorted({s for g in per.values() for s in g})
    if not speeds:
        return "no runs at d = 3.0 m"
    labels = list(per)
    fig, axes = plt.subplots(2, 3, figsize=(3.2 + 1.0 * len(speeds) * 3, 1.6 + 1.1 * len(labels)), squeeze=False,
                             constrained_layout=True)  # fmt: skip
    for row, (part, name) in enumerate((("mae", "accuracy: mean |error|"), ("std", "stability: 0.5 s window std"))):
        for col, m in enumerate(METRICS):
            grid = np.array([[mean_stat(per[lab].get(s, []), part, m) for s in speeds] for lab in labels])
            ax = axes[row, col]
            finite = grid[np.isfinite(grid)]
            vmax = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
            ax.imshow(np.nan_to_num(grid, nan=vmax), cmap="Blues_r", vmin=0.0, vmax=vmax, aspect="auto")
            for (i, j), v in np.ndenumerate(grid):
                txt = "-" if not np.isfinite(v) else f"{v:.3f}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                        color="white" if np.isfinite(v) and v < 0.4 * vmax else "black")  # fmt: skip
            ax.set_xticks(range(len(speeds)), [f"{s:g}" for s in speeds])
            ax.set_yticks(range(len(labels)), labels)
            ax.set_xlabel("target speed [m/s]")
            ax.set_title(f"{name}, {METRIC_LABEL[m]}", fontsize=9)
    scope = "runs at d = 3.0 m only" if only_d3 else "all runs"
    fig.suptitle(f"Accuracy and stability per policy and speed ({scope}; darker = better)")
    return fig


def distance(evals: list[EvalInput], trainings: list[TrainingRun]) -> Figure | str:
    """Mean |error| and windowed std per policy vs tracking distance (all other conditions pooled)."""
    entries = [e for e in _grid_entries(evals) if len(group(e.result.runs, "distance")) > 1]
    if not entries:
        return "no eval output with more than one tracking distance (paper suite)"
    fig, axes = plt.subplots(2, 3, figsize=(12.5, 6.5), constrained_layout=True)
    for k, e in enumerate(entries):
        groups = group(e.result.runs, "distance")
        ds = list(groups)
        for row, part in enumerate(("mae", "std")):
            for col, m in enumerate(METRICS):
                vals = [mean_stat(groups[d], part, m) for d in ds]
                axes[row, col].plot(ds, vals, "o-", color=color_of(e.label, k), label=e.label)
    for row, part in enumerate(("mean |error|", "mean 0.5 s window std")):
        for col, m in enumerate(METRICS):
            ax = axes[row, col]
            ax.set_title(f"{part} {METRIC_LABEL[m]}", fontsize=10)
            ax.set_xlabel("tracking distance d [m]")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Distance robustness (mean over trajectories, speeds and perspectives)")
    return fig


def front_runs(runs: list[dict], trajectory: str, speed: float) -> list[dict]:
    """Runs of the paper's error-curve setting: perspective 0, d = 3.0 m."""
    return filter_runs(runs, trajectory=trajectory, speed=speed, distance=3.0, perspective=0.0)


def figure_table() -> list[tuple[str, FigureFn | None]]:
    """(name, function) of every figure in report order; None = drawn by its own writer."""
    from stabletracker.report import figures_series as fs

    return [
        ("trajectories", None),
        ("training_curves", training_curves),
        ("error_curves", fs.error_curves),
        ("accel", fs.accel),
        ("perspectives", fs.perspectives),
        ("heatmap", heatmap),
        ("distance", distance),
        ("maneuver", fs.maneuver),
    ]


def write_figures(
    evals: list[EvalInput], trainings: list[TrainingRun], fig_dir: Path, formats: tuple[str, ...]
) -> tuple[dict[str, list[Path]], dict[str, str]]:
    """Draw every figure into ``fig_dir``; prints one line per figure written or skipped.

    Returns ({name: paths written}, {name: why skipped}).
    """
    written: dict[str, list[Path]] = {}
    skipped: dict[str, str] = {}
    for name, fn in figure_table():
        base = fig_dir / name
        if fn is None:
            paths = trajectories_figure(base, formats)
        else:
            fig = fn(evals, trainings)
            if isinstance(fig, str):
                print(f"skipped figure {name}: {fig}")
                skipped[name] = fig
                continue
            paths = save(fig, base, formats)
        written[name] = paths
        print(f"wrote figure {name}: {', '.join(str(p) for p in paths)}")
    return written, skipped
