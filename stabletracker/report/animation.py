"""Animated GIF of one run: top view (drone, target, trails) next to the drone's camera view."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

from stabletracker.report.figures_series import camera_frame  # noqa: E402
from stabletracker.report.load import EvalInput  # noqa: E402
from stabletracker.report.stats import Entry, gather, ours, runs_named  # noqa: E402


def pick_run(evals: list[EvalInput]) -> tuple[Entry, int] | None:
    """Ours' accel run, else ours' (or the first policy's) "8" at 1.5 m/s from the front, else run 0."""
    accel = runs_named(evals, "accel")
    mine = next(((e, i) for e, i in accel if e.result.is_ours), None)
    if mine:
        return mine
    from stabletracker.report.load import SUITES

    entries = gather(evals, SUITES, need_series=True)
    entry = ours(entries) or (entries[0] if entries else None)
    if entry is None:
        return None
    idx = entry.result.series.select("8", 1.5, 3.0, 0.0)
    return entry, int(idx[0]) if len(idx) else 0


def write_gif(evals: list[EvalInput], path: Path, max_frames: int = 120, fps: int = 10) -> Path | str:
    """Write the GIF of :func:`pick_run` (at most ``max_frames`` evenly spaced samples); returns
    the path, or a string saying which data is missing."""
    found = pick_run(evals)
    if found is None:
        return "no eval output with time series"
    entry, i = found
    s, camera = entry.result.series, entry.source.camera
    frames = np.unique(np.linspace(0, s.T - 1, min(max_frames, s.T)).astype(int))
    dpos, tpos = s["drone_pos_w"][i], s["target_pos_w"][i]
    quat, cam, lost = s["drone_quat_wxyz"][i], s["target_cam"][i], s["lost"][i]
    w, x, y, z = quat.T
    fwd = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)], -1)  # body x in world, xy part
    fig, (top, view) = plt.subplots(1, 2, figsize=(9.0, 4.2), constrained_layout=True)
    both = np.vstack([dpos[:, :2], tpos[:, :2]])
    lo, hi = both.min(0) - 1.0, both.max(0) + 1.0

    def draw(k: int) -> None:
        j = frames[k]
        top.clear()
        view.clear()
        top.plot(*tpos[: j + 1, :2].T, color="0.6", lw=2)
        top.plot(*dpos[: j + 1, :2].T, color="tab:blue", lw=1)
        top.plot(*tpos[j, :2], "o", color="tab:red", ms=7)
        top.plot(*dpos[j, :2], "s", color="tab:blue", ms=6)
        top.annotate("", xy=dpos[j, :2] + 0.8 * fwd[j], xytext=dpos[j, :2],
                     arrowprops={"arrowstyle": "->", "color": "tab:blue"})  # fmt: skip
        top.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal", xlabel="x east [m]", ylabel="y north [m]")
        top.set_title(f"{entry.label}: {s.trajectory[i]} at {s.speed_mps[i]:g} m/s, t = {s.t_s[j]:.2f} s", fontsize=9)
        camera_frame(
            view, camera, cam[j], bool(lost[j]), f"camera: e_H {s['e_h'][i, j]:+.2f}, e_V {s['e_v'][i, j]:+.2f}"
        )

    anim = FuncAnimation(fig, draw, frames=len(frames))
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=70)
    plt.close(fig)
    return path
