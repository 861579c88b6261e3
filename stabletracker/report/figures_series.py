"""Figures drawn from the per-policy time series (``POLICY.npz``): error curves, the sudden
acceleration test with camera frames, start perspectives and the maneuver run."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from stabletracker.report.load import EvalInput, TrainingRun  # noqa: E402
from stabletracker.report.stats import (  # noqa: E402
    GRID_SUITES,
    Entry,
    find_ramps,
    gather,
    ours,
    pitch_up_deg,
    runs_named,
)
from stabletracker.report.style import METRIC_LABEL, color_of  # noqa: E402

SERIES_KEY = {"e_H": "e_h", "e_V": "e_v", "e_d": "e_d"}
ERROR_COLUMNS = (("D", 1.5), ("D", 3.0), ("B", 1.5), ("B", 3.0), ("8", 1.5), ("8", 3.0))
PERSPECTIVE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
TARGET_SIZE_M = 0.5  # drawn size of the target in the camera frames


def plot_lost_dashed(ax: Axes, t: np.ndarray, y: np.ndarray, lost: np.ndarray, color: str, label: str) -> None:
    """Solid where the target is visible, dashed where it is lost (segments joined)."""
    near_lost = lost | np.roll(lost, 1) | np.roll(lost, -1)
    ax.plot(t, np.where(lost, np.nan, y), color=color, lw=1.1, label=label)
    if lost.any():
        ax.plot(t, np.where(near_lost, y, np.nan), color=color, lw=1.1, ls="--")


def shade_curvature(ax: Axes, t: np.ndarray, kappa: np.ndarray, kappa_max: float, show_label: bool) -> None:
    """Grey curvature fill on a secondary axis behind the error lines."""
    twin = ax.twinx()
    twin.fill_between(t, 0.0, kappa, color="0.85", lw=0)
    twin.set_ylim(0.0, 1.05 * max(kappa_max, 1e-6))
    twin.tick_params(labelsize=7, colors="0.5")
    if show_label:
        twin.set_ylabel("curvature [1/m]", color="0.5", fontsize=8)
    ax.set_zorder(twin.get_zorder() + 1)
    ax.patch.set_visible(False)


def _series_entries(evals: list[EvalInput], suites: tuple[str, ...]) -> list[Entry]:
    return gather(evals, suites, need_series=True)


def error_curves(evals: list[EvalInput], trainings: list[TrainingRun]) -> Figure | str:
    """e_H, e_V, e_d over time on D, B, 8 at 1.5 and 3.0 m/s from the front (perspective 0, d 3 m)."""
    entries = _series_entries(evals, GRID_SUITES)
    cols = []
    for traj, speed in ERROR_COLUMNS:
        picks = [(e, e.result.series.select(traj, speed, 3.0, 0.0)) for e in entries]
        picks = [(e, int(idx[0])) for e, idx in picks if len(idx)]
        if picks:
            cols.append((traj, speed, picks))
    if not cols:
        return "no paper/quick series with runs on D/B/8 at 1.5 or 3.0 m/s, perspective 0, d = 3.0 m"
    kappa_max = max(float(e.result.series["curvature_inv_m"][i].max()) for _, _, p in cols for e, i in p)
    fig, axes = plt.subplots(3, len(cols), figsize=(3.3 * len(cols) + 1.0, 7.5), squeeze=False, sharex="col",
                             constrained_layout=True)  # fmt: skip
    for c, (traj, speed, picks) in enumerate(cols):
        first, i0 = picks[0]
        t = first.result.series.t_s
        for r, m in enumerate(SERIES_KEY):
            ax = axes[r, c]
            shade_curvature(ax, t, first.result.series["curvature_inv_m"][i0], kappa_max, c == len(cols) - 1)
            for k, (e, i) in enumerate(picks):
                s = e.result.series
                plot_lost_dashed(ax, s.t_s, s[SERIES_KEY[m]][i], s["lost"][i], color_of(e.label, k), e.label)
            ax.grid(alpha=0.3)
            if c == 0:
                ax.set_ylabel(METRIC_LABEL[m])
        axes[0, c].set_title(f'"{traj}" at {speed:g} m/s')
        axes[-1, c].set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle("Error curves from the front (perspective 0 deg, d = 3.0 m); grey = curvature, dashed = lost")
    return fig


def camera_frame(ax: Axes, camera: dict, cam_xyz: np.ndarray, lost: bool, title: str) -> None:
    """First-person view: image rectangle, central 10 % box, target disc of size f * 0.5 m / depth."""
    w, h = float(camera["width_px"]), float(camera["height_px"])
    fx, fy = float(camera["fx_px"]), float(camera["fy_px"])
    ax.add_patch(Rectangle((0, 0), w, h, fill=True, fc="0.95", ec="k", lw=1))
    ax.add_patch(Rectangle((0.45 * w, 0.45 * h), 0.1 * w, 0.1 * h, fill=False, ec="tab:green", ls="--", lw=0.8))
    right, down, depth = (float(x) for x in cam_xyz)
    if lost or depth <= 1e-6:
        ax.text(w / 2, h / 2, "lost", ha="center", va="center", color="tab:red", fontsize=12, weight="bold")
    else:
        u, v = w / 2 + fx * right / depth, h / 2 + fy * down / depth
        radius = max(0.5 * TARGET_SIZE_M * fx / depth, 3.0)
        ax.add_patch(Circle((u, v), radius, color="tab:red", clip_on=True))
    ax.set_xlim(-0.02 * w, 1.02 * w)
    ax.set_ylim(1.02 * h, -0.02 * h)  # image v grows downwards
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title, fontsize=7)


def _frame_times(t: np.ndarray, ramps: list, dt_s: float, n: int = 6) -> list[int]:
    """Indices of the camera frames: 3 around each of the first two ramps, else evenly spaced."""
    if ramps:
        idx = []
        for ramp in ramps[:2]:
            for off_s in (-0.3, 0.3, 1.0):
                base = ramp.start if off_s < 0 else ramp.end
                idx.append(int(np.clip(base + round(off_s / dt_s), 0, len(t) - 1)))
        return sorted(idx)
    return [int(i) for i in np.linspace(0, len(t) - 1, n)]


def accel(evals: list[EvalInput], trainings: list[TrainingRun]) -> Figure | str:
    """Sudden acceleration test: target speed, errors, relative height, pitch, camera frames."""
    picks = runs_named(evals, "accel")
    if not picks:
        return "no series with an 'accel' run (accel suite)"
    chosen = ours([e for e, _ in picks]) or picks[0][0]
    ci = dict((e.label, i) for e, i in picks)[chosen.label]
    s0 = chosen.result.series
    t = s0.t_s
    speed = np.linalg.norm(s0["target_vel_w"][ci], axis=-1)
    dt_s = float(chosen.source.dt_s)
    ramps = find_ramps(speed)
    frames = _frame_times(t, ramps, dt_s)
    fig = plt.figure(figsize=(13.0, 15.0), constrained_layout=True)
    gs = fig.add_gridspec(7, len(frames), height_ratios=[1, 1, 1, 1, 1, 1, 1.3])
    axes = [fig.add_subplot(gs[r, :]) for r in range(6)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    axes[0].plot(t, speed, color="k", lw=1.3)
    axes[0].set_ylabel("target speed [m/s]")
    for k, (e, i) in enumerate(picks):
        s, col = e.result.series, color_of(e.label, k)
        for r, m in enumerate(SERIES_KEY, start=1):
            plot_lost_dashed(axes[r], s.t_s, s[SERIES_KEY[m]][i], s["lost"][i], col, e.label)
        axes[4].plot(s.t_s, s["drone_pos_w"][i, :, 2] - s["target_pos_w"][i, :, 2], color=col, label=e.label)
        axes[5].plot(s.t_s, pitch_up_deg(s["drone_quat_wxyz"][i]), color=col, label=e.label)
    for r, m in enumerate(SERIES_KEY, start=1):
        axes[r].set_ylabel(METRIC_LABEL[m])
    axes[4].set_ylabel("height above target [m]")
    axes[5].set_ylabel("nose up [deg]")
    axes[5].set_xlabel("time [s]")
    axes[1].legend(fontsize=8, loc="upper right")
    for ax in axes:
        ax.grid(alpha=0.3)
        for ramp in ramps:
            ax.axvspan(t[ramp.start], t[min(ramp.end + round(1.0 / dt_s), len(t) - 1)], color="gold", alpha=0.25)
        for j in frames:
            ax.axvline(t[j], color="0.5", lw=0.6, ls=":")
    lost = s0["lost"][ci]
    for col, j in enumerate(frames):
        ax = fig.add_subplot(gs[6, col])
        camera_frame(
            ax,
            chosen.source.camera,
            s0["target_cam"][ci, j],
            bool(lost[j]),
            f"{chosen.label} t={t[j]:.2f} s\ne_H {s0['e_h'][ci, j]:+.2f} e_V {s0['e_v'][ci, j]:+.2f}",
        )
    fig.suptitle("Sudden acceleration / braking (yellow: ramp + 1 s; dotted: camera frames below)")
    return fig


def perspectives(evals: list[EvalInput], trainings: list[TrainingRun]) -> Figure | str:
    """Trajectory 8 at 1.5 m/s from every start perspective: top view and errors, one column per policy."""
    cols = []
    for e in _series_entries(evals, GRID_SUITES):
        s = e.result.series
        idx = s.select("8", 1.5, 3.0)
        if len({round(float(p), 3) for p in s.perspective_deg[idx]}) > 1:
            cols.append((e, idx[np.argsort(s.perspective_deg[idx], kind="stable")]))
    if not cols:
        return "no paper/quick series with several start perspectives on '8' at 1.5 m/s, d = 3.0 m"
    fig, axes = plt.subplots(4, len(cols), figsize=(4.3 * len(cols) + 0.5, 12.0), squeeze=False, sharey="row",
                             constrained_layout=True)  # fmt: skip
    for c, (e, idx) in enumerate(cols):
        s = e.result.series
        top = axes[0, c]
        top.plot(*s["target_pos_w"][idx[0], :, :2].T, color="0.6", lw=3, label="target")
        for k, i in enumerate(idx):
            color = PERSPECTIVE_COLORS[k % len(PERSPECTIVE_COLORS)]
            name = f"{s.perspective_deg[i]:g} deg"
            top.plot(*s["drone_pos_w"][i, :, :2].T, color=color, lw=1, label=name)
            top.plot(*s["drone_pos_w"][i, 0, :2], "o", color=color, ms=5)
            for r, m in enumerate(SERIES_KEY, start=1):
                plot_lost_dashed(axes[r, c], s.t_s, s[SERIES_KEY[m]][i], s["lost"][i], color, name)
        top.set_aspect("equal", adjustable="datalim")
        top.set_title(f"{e.label}: top view (dots = drone starts)", fontsize=10)
        top.set_xlabel("x east [m]")
        top.set_ylabel("y north [m]")
        top.legend(fontsize=7)
        for r, m in enumerate(SERIES_KEY, start=1):
            axes[r, c].set_ylabel(METRIC_LABEL[m])
            axes[r, c].grid(alpha=0.3)
        axes[-1, c].set_xlabel("time [s]")
    fig.suptitle('Start perspectives on "8" at 1.5 m/s, d = 3.0 m')
    return fig


def maneuver(evals: list[EvalInput], trainings: list[TrainingRun]) -> Figure | str:
    """Maneuver run: top and side views of drone and target paths, errors over time."""
    picks = runs_named(evals, "maneuver")
    if not picks:
        return "no series with a 'maneuver' run (maneuver suite)"
    fig = plt.figure(figsize=(13.0, 12.0), constrained_layout=True)
    gs = fig.add_gridspec(4, 2, height_ratios=[1.6, 1, 1, 1])
    top, side = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])
    err = [fig.add_subplot(gs[r, :]) for r in range(1, 4)]
    for ax in (side, *err[1:]):
        ax.sharex(err[0])
    s0, i0 = picks[0][0].result.series, picks[0][1]
    top.plot(*s0["target_pos_w"][i0, :, :2].T, color="k", lw=2.5, alpha=0.5, label="target")
    side.plot(s0.t_s, s0["target_pos_w"][i0, :, 2], color="k", lw=2.5, alpha=0.5, label="target")
    for k, (e, i) in enumerate(picks):
        s, col = e.result.series, color_of(e.label, k)
        top.plot(*s["drone_pos_w"][i, :, :2].T, color=col, lw=1, label=e.label)
        side.plot(s.t_s, s["drone_pos_w"][i, :, 2], color=col, lw=1, label=e.label)
        for r, m in enumerate(SERIES_KEY):
            plot_lost_dashed(err[r], s.t_s, s[SERIES_KEY[m]][i], s["lost"][i], col, e.label)
    top.set_aspect("equal", adjustable="datalim")
    top.set(title="top view", xlabel="x east [m]", ylabel="y north [m]")
    side.set(title="height over time", xlabel="time [s]", ylabel="z up [m]")
    top.legend(fontsize=8)
    _mark_phases(err[0], float(s0.t_s[-1]))
    for r, m in enumerate(SERIES_KEY):
        err[r].set_ylabel(METRIC_LABEL[m])
        err[r].grid(alpha=0.3)
    err[-1].set_xlabel("time [s]")
    for ax in (top, side):
        ax.grid(alpha=0.3)
    fig.suptitle("Maneuver sequence (dashed = lost)")
    return fig


def _mark_phases(ax: Axes, t_end_s: float) -> None:
    """Phase boundaries of the scripted maneuver (labels above the axis)."""
    from stabletracker.targets import maneuver_phases

    for name, start, _ in maneuver_phases():
        if start <= t_end_s:
            ax.axvline(start, color="0.6", lw=0.7, ls=":")
            ax.text(start, 1.01, name, transform=ax.get_xaxis_transform(), fontsize=6, rotation=30)
