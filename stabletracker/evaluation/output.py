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

import dataclasses
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from stabletracker.atomic import write_atomic
from stabletracker.errors import NonFiniteError
from stabletracker.evaluation.metrics import distance_responses, summarize
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task import CameraConfig


@dataclass
class EvalResult:
    """Time series of B runs over T steps (numpy, float64) and the run specs."""

    specs: list[RunSpec]
    dt_s: float
    e_h: np.ndarray  # (B, T)
    e_v: np.ndarray
    e_d: np.ndarray  # m
    lost: np.ndarray  # bool
    drone_pos_w: np.ndarray  # (B, T, 3)
    drone_vel_w: np.ndarray  # (B, T, 3) m/s
    drone_quat_wxyz: np.ndarray  # (B, T, 4) body FLU -> world ENU
    target_pos_w: np.ndarray  # (B, T, 3)
    target_vel_w: np.ndarray  # (B, T, 3) m/s
    target_cam: np.ndarray  # (B, T, 3) m, target in the camera frame (right, down, depth)
    actions: np.ndarray  # (B, T, 4) normalised CTBR commands
    curvature_inv_m: np.ndarray  # (B, T)
    desired_distance_m: np.ndarray  # (B, T) m, the d in force at each sample
    # Realistic sensing only (else None): the perception series of :class:`_PerceptionRecorder`,
    # saved with a "perception_" prefix.
    perception: dict[str, np.ndarray] | None = None

    @classmethod
    def concatenate(cls, parts: list[EvalResult]) -> EvalResult:
        """One result of the parts' runs, in order (parts of one evaluation: same dt and T)."""
        first = parts[0]
        series = {name: np.concatenate([getattr(p, name) for p in parts]) for name in cls.series_names()}
        perception = None
        if first.perception is not None:
            perception = {k: np.concatenate([p.perception[k] for p in parts]) for k in first.perception}
        return cls(specs=[s for p in parts for s in p.specs], dt_s=first.dt_s, perception=perception, **series)

    @classmethod
    def series_names(cls) -> list[str]:
        """The (B, T, ...) time-series fields (not the specs, dt or the perception dict)."""
        return [f.name for f in dataclasses.fields(cls) if f.name not in ("specs", "dt_s", "perception")]

    @property
    def t_s(self) -> np.ndarray:
        """(T,) s, time of each sample (after each control step)."""
        return self.dt_s * np.arange(1, self.e_h.shape[1] + 1)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every series and the per-run spec columns, as saved in a suite's ``POLICY.npz``."""
        out = {"t_s": self.t_s}
        out.update({name: getattr(self, name) for name in self.series_names()})
        out.update({f"perception_{k}": v for k, v in (self.perception or {}).items()})
        out["trajectory"] = np.array([s.trajectory for s in self.specs])
        out["speed_mps"] = np.array([s.speed_mps for s in self.specs], dtype=np.float64)
        out["distance_m"] = np.array([s.distance_m for s in self.specs], dtype=np.float64)
        out["perspective_deg"] = np.array([s.perspective_deg for s in self.specs], dtype=np.float64)
        out["start_tilt_deg"] = np.array([s.start_tilt_deg for s in self.specs], dtype=np.float64)
        return out

    def summary(self, window_s: float = 0.5) -> list[dict]:
        t = lambda x: torch.as_tensor(x)  # noqa: E731
        s = summarize(t(self.e_h), t(self.e_v), t(self.e_d), t(self.lost), self.dt_s, window_s)
        start_m = np.array([spec.distance_m for spec in self.specs], dtype=np.float64)
        responses = distance_responses(self.e_d, self.desired_distance_m, self.dt_s, start_m)
        runs = []
        for i, spec in enumerate(self.specs):
            runs.append(
                {
                    # float(): the JSON schema promises numbers of type float, also for int specs.
                    "trajectory": spec.trajectory,
                    "speed": float(spec.speed_mps),
                    "distance": float(spec.distance_m),
                    "perspective_deg": float(spec.perspective_deg),
                    "duration_s": float(spec.duration_s),
                    "start_tilt_deg": float(spec.start_tilt_deg),
                    "mae": {
                        "e_H": float(s.mae_e_h[i]),
                        "e_V": float(s.mae_e_v[i]),
                        "e_d": float(s.mae_e_d[i]),
                    },
                    "std": {
                        "e_H": float(s.std_e_h[i]),
                        "e_V": float(s.std_e_v[i]),
                        "e_d": float(s.std_e_d[i]),
                    },
                    "lost_fraction": float(s.lost_fraction[i]),
                    "motion": self._motion_summary(i),
                    **({"distance_response": responses[i]} if spec.distance_schedule else {}),
                    **({"perception": self._perception_summary(i)} if self.perception is not None else {}),
                }
            )
        return runs

    def _motion_summary(self, i: int) -> dict[str, float]:
        """Run ``i``'s mean speed relative to the target (m/s) and mean height above it (m). A
        tracker that circles the target (from above, nose pitched at it: the tilted thrust is the
        centripetal force) keeps it centred at the right range and passes every image and range
        check; these two numbers show it (docs/evaluation.md, "Orbits")."""
        rel_speed = np.linalg.norm(self.drone_vel_w[i] - self.target_vel_w[i], axis=-1)
        above = self.drone_pos_w[i, :, 2] - self.target_pos_w[i, :, 2]
        return {"rel_speed_mps": float(rel_speed.mean()), "height_above_target_m": float(above.mean())}

    def _perception_summary(self, i: int) -> dict[str, float]:
        """Run ``i``'s detector and estimator figures: fraction of steps with a detection delivered,
        mean target position error of the estimate (m) and the longest gap between detections (s)."""
        p = self.perception
        assert p is not None
        err = np.linalg.norm(p["est_target_pos_w"][i] - self.target_pos_w[i], axis=-1)
        return {
            "detected_fraction": float(p["detected"][i].mean()),
            "est_pos_err_m": float(err.mean()),
            "max_gap_s": float(p["since_detection_s"][i].max()),
        }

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
