"""Aggregation of run summaries and the on-disk form of an evaluation: ``eval.json`` + ``LABEL.npz``.

``eval.json`` holds the suite, seed, timing, camera and, per policy, the per-run summaries of
:meth:`EvalResult.summary`, an ``aggregate`` block (means over runs per speed, trajectory,
distance and perspective) and the name of its time-series file. Each ``LABEL.npz`` holds
:meth:`EvalResult.arrays`: (B, T) series and per-run spec columns. ``stabletracker report`` reads
exactly this (see :mod:`stabletracker.report`).

Every results document goes to JSON through :func:`results_json`: NaN and inf are no JSON, so a
non-finite number is a one-line error naming the run and the quantity, never a file or a
``--json`` print that other tools cannot read.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from stabletracker.atomic import write_atomic
from stabletracker.errors import NonFiniteError
from stabletracker.evaluation.rollout import EvalResult
from stabletracker.task import CameraConfig

_METRICS = ("e_H", "e_V", "e_d")


def group_stats(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over ``runs`` of each run's mean absolute error, windowed std and lost fraction."""
    n = len(runs)
    mean = lambda xs: float(sum(xs) / n) if n else float("nan")  # noqa: E731
    return {
        "runs": n,
        "mae": {k: mean([r["mae"][k] for r in runs]) for k in _METRICS},
        "std": {k: mean([r["std"][k] for r in runs]) for k in _METRICS},
        "lost_fraction": mean([r["lost_fraction"] for r in runs]),
    }


def _grouped(runs: list[dict[str, Any]], key: Callable[[dict[str, Any]], str]) -> dict[str, Any]:
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault(key(r), []).append(r)
    return {k: group_stats(v) for k, v in groups.items()}


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``aggregate`` block: overall and per speed / trajectory / distance / perspective.
    Group keys are strings ("1.5", "D"), in first-seen order."""
    return {
        "overall": group_stats(runs),
        "per_speed": _grouped(runs, lambda r: str(float(r["speed"]))),
        "per_trajectory": _grouped(runs, lambda r: str(r["trajectory"])),
        "per_distance": _grouped(runs, lambda r: str(float(r["distance"]))),
        "per_perspective": _grouped(runs, lambda r: str(float(r["perspective_deg"]))),
    }


def _non_finite(obj: Any, path: str = "", where: str = "") -> Iterator[tuple[str, str, float]]:
    """(the run and policy it lies in or "", dotted path, value) of every NaN/inf in ``obj``; a
    path inside a run starts at the run (``mae.e_H``)."""
    if isinstance(obj, float):
        if not math.isfinite(obj):
            yield where, path, obj
    elif isinstance(obj, dict):
        if "runs" in obj and ("label" in obj or "policy" in obj):  # a policy's entry, or eval --json's one
            where = f"policy {obj.get('label', obj.get('policy'))}"
        if "trajectory" in obj and "speed" in obj:  # a run summary (EvalResult.summary)
            run = (f"run {obj['trajectory']} at {obj['speed']:g} m/s, d {obj['distance']:g} m, from "
                   f"{obj['perspective_deg']:g} deg")  # fmt: skip
            where, path = run + (f" ({where})" if where else ""), ""
        for key, value in obj.items():
            yield from _non_finite(value, f"{path}.{key}" if path else str(key), where)
    elif isinstance(obj, (list, tuple)):
        for i, value in enumerate(obj):
            yield from _non_finite(value, f"{path}[{i}]", where)


def results_json(doc: dict[str, Any], indent: int | None = 1) -> str:
    """``doc`` as strict JSON text; a NaN/inf anywhere in it is a :class:`NonFiniteError` naming
    the quantity and, within a run, the run (the first such run: the aggregates over it are
    non-finite because of it)."""
    found = list(_non_finite(doc))
    if found:
        where, path, value = next((f for f in found if f[0].startswith("run ")), found[0])
        raise NonFiniteError(f"{where + ': ' if where else ''}{path} is not finite ({value}: the flight or the "
                             "policy produced NaN/inf, so there is no number to write)")  # fmt: skip
    return json.dumps(doc, indent=indent, allow_nan=False)  # allow_nan=False: nothing non-finite slips out


def save_series(path: Path, result: EvalResult) -> None:
    """Write ``result.arrays()`` as an uncompressed npz, atomically."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would append .npz to a name
            np.savez(f, **result.arrays())

    write_atomic(path, write)


def save_evaluation(out_dir: Path, doc: dict[str, Any], results: dict[str, EvalResult]) -> Path:
    """Write ``eval.json`` (``doc``) and one npz per policy label into ``out_dir``; a non-finite
    number in ``doc`` is an error before anything is written."""
    text = results_json(doc)
    out_dir.mkdir(parents=True, exist_ok=True)
    for label, result in results.items():
        save_series(out_dir / f"{label}.npz", result)
    path = out_dir / "eval.json"
    write_atomic(path, lambda tmp: tmp.write_text(text))
    return path


def camera_block(camera: CameraConfig) -> dict[str, float]:
    return {
        "width_px": camera.width_px,
        "height_px": camera.height_px,
        "fx_px": camera.fx_px,
        "fy_px": camera.fy_px,
        "hfov_deg": camera.hfov_deg,
        "mount_pitch_deg": camera.mount_pitch_deg,
    }
