"""Time-series statistics of an evaluation run: the paper's accuracy and stability metrics.

Accuracy is the mean absolute error over time; stability ("delta") is the population standard
deviation (ddof = 0) inside a moving window of ``window_s`` seconds (0.5 s in the paper), averaged
over all full windows. Image errors are expected to come from
:func:`stabletracker.task.camera.project`, where a lost frame already counts as the worst
in-image error (|e| = 1); the fraction of lost frames is reported next to them so that a run
which loses the target cannot hide behind bounded errors.

These are evaluation statistics: they are computed without a Python loop over time, and are not
meant to be backpropagated through (the gradient of a zero standard deviation is undefined).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from stabletracker.errors import ConfigError


def window_steps(window_s: float, dt_s: float) -> int:
    """Number of samples in a window of ``window_s`` seconds at step ``dt_s``, rounded half up.

    Raises ConfigError if dt_s is not positive or the window is shorter than two steps.
    """
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ConfigError(f"dt_s must be a positive number, got {dt_s!r}")
    ratio = window_s / dt_s
    # The small tolerance accepts window_s == 2 * dt_s despite float round-off.
    if not (math.isfinite(ratio) and ratio >= 2.0 - 1e-9):
        raise ConfigError(f"window_s={window_s!r} must span at least two steps of dt_s={dt_s!r}")
    return max(2, int(math.floor(ratio + 0.5)))


def mean_abs(x: Tensor, dim: int = -1) -> Tensor:
    """Mean absolute value of ``x`` over ``dim`` (the time axis); that dimension is removed."""
    return x.abs().mean(dim=dim)


def moving_window_std(x: Tensor, window: int, dim: int = -1) -> Tensor:
    """Population standard deviation of every full window of ``window`` samples along ``dim``.

    Output index t' = t - window + 1 holds the std of ``x[..., t-window+1 : t+1]`` for
    t = window-1, ..., T-1, so ``dim`` shrinks from T to T - window + 1 (other dims unchanged).
    Each window is reduced directly (not through running sums) so that long series with a large
    offset keep full precision.

    Raises ConfigError if window < 2 or the series is shorter than one window.
    """
    if isinstance(window, bool) or not isinstance(window, int) or window < 2:
        raise ConfigError(f"moving-window length must be an integer >= 2, got {window!r}")
    steps = x.shape[dim]
    if steps < window:
        raise ConfigError(f"series of {steps} steps is shorter than the window of {window} steps")
    windows = x.movedim(dim, -1).unfold(-1, window, 1)  # (..., T - window + 1, window), a view
    std = torch.std(windows, dim=-1, correction=0)
    return std.movedim(-1, dim)


def mean_window_std(x: Tensor, window: int, dim: int = -1) -> Tensor:
    """Mean over all full windows of :func:`moving_window_std`: the paper's stability metric."""
    return moving_window_std(x, window, dim=dim).mean(dim=dim)


class RunSummary(NamedTuple):
    """Per-run statistics, each (B,).

    Attributes:
        mae_e_h: mean |e_h| (image widths / 2, dimensionless).
        mae_e_v: mean |e_v| (image heights / 2, dimensionless).
        mae_e_d: mean |e_d| in m.
        std_e_h: mean moving-window std of e_h (dimensionless).
        std_e_v: mean moving-window std of e_v (dimensionless).
        std_e_d: mean moving-window std of e_d in m.
        lost_fraction: fraction of steps with the target lost, in [0, 1].
    """

    mae_e_h: Tensor
    mae_e_v: Tensor
    mae_e_d: Tensor
    std_e_h: Tensor
    std_e_v: Tensor
    std_e_d: Tensor
    lost_fraction: Tensor


def summarize(
    e_h: Tensor, e_v: Tensor, e_d: Tensor, lost: Tensor, dt_s: float, window_s: float = 0.5
) -> RunSummary:
    """Accuracy, stability and loss statistics of B runs of T steps each.

    Args:
        e_h: (B, T) normalised horizontal image error (bounded, see the camera module).
        e_v: (B, T) normalised vertical image error.
        e_d: (B, T) m, distance error |p_t - p| - d.
        lost: (B, T) bool, target lost at that step.
        dt_s: s, time between samples.
        window_s: s, stability window length (0.5 s in the paper).

    Raises ConfigError if the window is shorter than two steps or longer than the run.
    """
    shape = e_h.shape
    if e_h.dim() != 2 or e_v.shape != shape or e_d.shape != shape or lost.shape != shape:
        raise ValueError(
            f"summarize expects four (B, T) tensors of one shape; got {tuple(e_h.shape)}, "
            f"{tuple(e_v.shape)}, {tuple(e_d.shape)}, {tuple(lost.shape)}"
        )
    if lost.dtype != torch.bool:
        raise ValueError(f"summarize expects a bool lost mask, got {lost.dtype}")
    window = window_steps(window_s, dt_s)
    return RunSummary(
        mae_e_h=mean_abs(e_h),
        mae_e_v=mean_abs(e_v),
        mae_e_d=mean_abs(e_d),
        std_e_h=mean_window_std(e_h, window),
        std_e_v=mean_window_std(e_v, window),
        std_e_d=mean_window_std(e_d, window),
        lost_fraction=lost.to(e_h.dtype).mean(dim=-1),
    )


RISE_FRACTION = 0.9  # rise time: the range has covered 90 % of a change of d
SETTLE_BAND_FRACTION = 0.1  # settling time: the range stays within 10 % of the change of d


def distance_responses(e_d_m: np.ndarray, desired_m: np.ndarray, dt_s: float,
                       start_m: np.ndarray | None = None) -> list[list[dict[str, float | None]]]:  # fmt: skip
    """Response of the range to each change of the desired distance, per run.

    ``e_d_m`` and ``desired_m`` are (B, T), sample k at time (k + 1) dt (after control step k);
    the range is ``e_d + desired``. ``start_m`` (B,): the distance each run started at (a
    schedule entry at t = 0 is a change from it; None: the first sample's, no change at 0).
    For a change from d0 to d1 at sample k: ``rise_s``, time from
    the change until the range first covers 90 % of d1 - d0; ``settle_s``, time until it enters
    the band |range - d1| <= 0.1 |d1 - d0| for good (up to the next change or the end). None when
    never reached (JSON null: a result, not a number gone wrong; NaN is no JSON).
    """
    out: list[list[dict[str, float | None]]] = []
    desired_m = np.asarray(desired_m)
    starts = desired_m[:, 0] if start_m is None else np.asarray(start_m, dtype=np.float64)
    for e_d, d, d_start in zip(np.asarray(e_d_m), desired_m, starts, strict=True):
        rng = e_d + d
        before = np.concatenate(([d_start], d[:-1]))  # the desired distance before each sample's step
        changes = np.flatnonzero(d != before)
        ends = [*changes[1:], len(d)] if changes.size else []
        rows = []
        for k, end in zip(changes, ends, strict=True):
            d0, d1 = float(before[k]), float(d[k])
            seg = rng[k:end]
            progress = (seg - d0) / (d1 - d0)
            rise = np.flatnonzero(progress >= RISE_FRACTION)
            outside = np.flatnonzero(np.abs(seg - d1) > SETTLE_BAND_FRACTION * abs(d1 - d0))
            settle = 0 if outside.size == 0 else outside[-1] + 1
            rows.append({
                "t_s": float(k * dt_s),
                "from_m": d0,
                "to_m": d1,
                "rise_s": float(rise[0] * dt_s) if rise.size else None,
                "settle_s": float(settle * dt_s) if settle < len(seg) else None,
            })  # fmt: skip
        out.append(rows)
    return out
