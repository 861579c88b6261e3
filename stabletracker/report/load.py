"""Reading the report's inputs: evaluation output folders and training run folders.

An evaluation folder holds ``eval.json`` (suite, camera, per-policy runs and aggregates) and one
``POLICY.npz`` of time series per policy; a training folder holds ``metrics.csv`` (long format
``step,tag,value``, step = agent-steps) and the resolved ``config.yaml``. Anything malformed
raises :class:`DataError` with one line naming the file and the problem.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stabletracker.errors import DataError

METRICS = ("e_H", "e_V", "e_d")
SUITES = ("paper", "quick", "accel", "maneuver", "validation", "recovery", "custom")
RUN_KEYS = ("trajectory", "speed_mps", "distance_m", "perspective_deg")
SERIES_BT = ("e_h", "e_v", "e_d", "lost", "curvature_inv_m")  # (B, T)
SERIES_BT3 = ("drone_pos_w", "drone_vel_w", "target_pos_w", "target_vel_w", "target_cam")  # (B, T, 3)
SERIES_SHAPES = {**{k: 2 for k in SERIES_BT}, **{k: 3 for k in SERIES_BT3}, "drone_quat_wxyz": 3, "actions": 3}


class Series:
    """Lazy view of one policy's ``.npz``: arrays are read (and shape-checked) on first use.

    ``B`` runs x ``T`` steps; per-run columns (trajectory, speed_mps, ...) are read at once.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._npz = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: not a readable .npz file ({exc})") from exc
        missing = [k for k in ("t_s", *RUN_KEYS, *SERIES_SHAPES) if k not in self._npz.files]
        if missing:
            raise DataError(f"{path}: missing array(s) {', '.join(missing)}")
        self._cache: dict[str, np.ndarray] = {}
        self.t_s = self._read("t_s", 1)
        self.trajectory = np.array([str(x) for x in self._read("trajectory", 1)])
        self.B, self.T = len(self.trajectory), len(self.t_s)
        self.speed_mps = self._read("speed_mps", 1).astype(np.float64)
        self.distance_m = self._read("distance_m", 1).astype(np.float64)
        self.perspective_deg = self._read("perspective_deg", 1).astype(np.float64)
        for key in RUN_KEYS[1:]:
            if len(self._cache[key]) != self.B:
                raise DataError(f"{path}: '{key}' has {len(self._cache[key])} entries, 'trajectory' {self.B}")

    def _read(self, key: str, ndim: int) -> np.ndarray:
        try:
            arr = self._npz[key]
        except (OSError, ValueError) as exc:
            raise DataError(f"{self.path}: cannot read array '{key}' ({exc})") from exc
        if arr.ndim != ndim:
            raise DataError(f"{self.path}: '{key}' has {arr.ndim} dimensions, expected {ndim}")
        self._cache[key] = arr
        return arr

    def __getitem__(self, key: str) -> np.ndarray:
        """The (B, T[, k]) array ``key``; DataError if its leading shape is not (B, T)."""
        if key in self._cache:
            return self._cache[key]
        arr = self._read(key, SERIES_SHAPES[key])
        if arr.shape[:2] != (self.B, self.T):
            raise DataError(f"{self.path}: '{key}' has shape {arr.shape}, expected ({self.B}, {self.T}, ...)")
        if key == "lost":
            arr = arr.astype(bool)
            self._cache[key] = arr
        return arr

    def select(
        self,
        trajectory: str | None = None,
        speed: float | None = None,
        distance: float | None = None,
        perspective: float | None = None,
    ) -> np.ndarray:
        """Indices of the runs matching every given condition (floats compared to 1e-6)."""
        ok = np.ones(self.B, dtype=bool)
        if trajectory is not None:
            ok &= self.trajectory == trajectory
        for col, want in ((self.speed_mps, speed), (self.distance_m, distance), (self.perspective_deg, perspective)):
            if want is not None:
                ok &= np.abs(col - want) < 1e-6
        return np.flatnonzero(ok)


@dataclass
class PolicyResult:
    """One policy of an evaluation: its runs (eval.json order), aggregate and lazy series."""

    label: str
    policy: str
    source: str
    runs: list[dict[str, Any]]
    aggregate: dict[str, Any]
    series: Series | None
    planner_stats: dict[str, Any] | None = None

    @property
    def is_ours(self) -> bool:
        return self.label.lower().startswith("shac")


@dataclass
class EvalInput:
    """An evaluation output folder."""

    path: Path
    suite: str
    seed: int
    dt_s: float
    duration_s: float
    camera: dict[str, float]
    policies: list[PolicyResult]


@dataclass
class TrainingRun:
    """A training run folder: ``metrics[tag] = (steps (N,), values (N,))``, agent-steps."""

    path: Path
    algo: str
    config: dict[str, Any]
    metrics: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def redraw_interval_steps(self) -> int | None:
        """Agent-steps between target re-draws, or None if never (or not configured)."""
        task = self.config.get("task") or {}
        try:
            every = int(task.get("redraw_every_steps", 0) or 0)
            n = int(task.get("num_scenes", 0) or 0) * int(task.get("agents_per_scene", 0) or 0)
        except (TypeError, ValueError):
            return None
        return every * n if every > 0 and n > 0 else None

    @property
    def final_step(self) -> int:
        return int(max((s.max() for s, _ in self.metrics.values() if len(s)), default=0))


def _need(obj: dict, key: str, where: str, types: type | tuple[type, ...]) -> Any:
    if not isinstance(obj, dict) or key not in obj:
        raise DataError(f"{where}: missing key '{key}'")
    value = obj[key]
    if not isinstance(value, types) or (isinstance(value, bool) and types is not bool):
        raise DataError(f"{where}: '{key}' has type {type(value).__name__}")
    return value


def _check_stats(stats: Any, where: str) -> None:
    for part in ("mae", "std"):
        block = _need(stats, part, where, dict)
        for m in METRICS:
            _need(block, m, f"{where}.{part}", (int, float))
    _need(stats, "lost_fraction", where, (int, float))


def load_eval(folder: Path) -> EvalInput:
    """Read ``folder/eval.json`` and open each policy's series file."""
    path = folder / "eval.json"
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise DataError(f"{path}: top level is not an object")
    suite = _need(meta, "suite", str(path), str)
    if suite not in SUITES:
        raise DataError(f"{path}: unknown suite '{suite}' (expected one of {', '.join(SUITES)})")
    camera = _need(meta, "camera", str(path), dict)
    for key in ("width_px", "height_px", "fx_px", "fy_px"):
        _need(camera, key, f"{path}: camera", (int, float))
    policies = []
    for i, p in enumerate(_need(meta, "policies", str(path), list)):
        where = f"{path}: policies[{i}]"
        label = _need(p, "label", where, str)
        runs = _need(p, "runs", where, list)
        for j, run in enumerate(runs):
            _need(run, "trajectory", f"{where}.runs[{j}]", str)
            for key in ("speed", "distance", "perspective_deg"):
                _need(run, key, f"{where}.runs[{j}]", (int, float))
            _check_stats(run, f"{where}.runs[{j}]")
        aggregate = _need(p, "aggregate", where, dict)
        _check_stats(_need(aggregate, "overall", f"{where}.aggregate", dict), f"{where}.aggregate.overall")
        series = None
        if p.get("series"):
            npz = folder / str(p["series"])
            if not npz.is_file():
                raise DataError(f"{where}: series file {npz} does not exist")
            series = Series(npz)
            if series.B != len(runs):
                raise DataError(f"{npz}: {series.B} runs but eval.json lists {len(runs)} for '{label}'")
        policies.append(
            PolicyResult(label, str(p.get("policy", label)), str(p.get("source", "")), runs, aggregate,
                         series, p.get("planner_stats"))
        )  # fmt: skip
    return EvalInput(folder, suite, int(meta.get("seed", 0)), float(_need(meta, "dt_s", str(path), (int, float))),
                     float(meta.get("duration_s", 0.0)), camera, policies)  # fmt: skip


def _algo_of(folder: Path, config: dict[str, Any]) -> str:
    """Top-level ``algo``, else the folder name, else tell-tale config keys."""
    if isinstance(config.get("algo"), str):
        return config["algo"].lower()
    name = folder.resolve().name.lower()
    for algo in ("shac", "ppo", "sac"):
        if algo in name:
            return algo
    if "actor_lr" in config:
        return "shac"
    if "n_epochs" in config:
        return "ppo"
    if "tau" in config and "buffer_size" in config:
        return "sac"
    return "unknown"


def read_metrics_csv(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{tag: (steps, values)}`` sorted by step. A torn last line (run still writing) is ignored."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from exc
    lines = text.splitlines()
    if not lines or [c.strip() for c in lines[0].split(",")] != ["step", "tag", "value"]:
        raise DataError(f"{path}: header must be 'step,tag,value'")
    rows: dict[str, list[tuple[float, float]]] = {}
    for n, row in enumerate(csv.reader(lines[1:]), start=2):
        if not row:
            continue
        try:
            if len(row) != 3:
                raise ValueError(f"{len(row)} fields")
            step, value = float(row[0]), float(row[2])
        except ValueError as exc:
            if n == len(lines) and not text.endswith("\n"):
                break  # the writer is mid-line
            raise DataError(f"{path}: line {n}: expected 'step,tag,value' numbers ({exc})") from exc
        if math.isfinite(value):
            rows.setdefault(row[1], []).append((step, value))
    out = {}
    for tag, pairs in rows.items():
        arr = np.array(sorted(pairs), dtype=np.float64)
        out[tag] = (arr[:, 0], arr[:, 1])
    return out


def load_training(folder: Path) -> TrainingRun:
    """Read ``metrics.csv`` and ``config.yaml`` of a training run folder."""
    cfg_path = folder / "config.yaml"
    try:
        config = yaml.safe_load(cfg_path.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise DataError(f"{cfg_path}: not valid YAML ({str(exc).splitlines()[0]})") from exc
    if not isinstance(config, dict):
        raise DataError(f"{cfg_path}: top level is not a mapping")
    return TrainingRun(folder, _algo_of(folder, config), config, read_metrics_csv(folder / "metrics.csv"))


def is_training_run(folder: Path) -> bool:
    """Whether ``folder`` is a training run the report reads (``metrics.csv`` and ``config.yaml``)."""
    return (folder / "metrics.csv").is_file() and (folder / "config.yaml").is_file()


def load_inputs(paths: list[Path]) -> tuple[list[EvalInput], list[TrainingRun]]:
    """Classify and read every input folder (a path to eval.json/metrics.csv means its folder)."""
    evals, trainings = [], []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise DataError(f"{path}: does not exist")
        if path.is_file() and path.name in ("eval.json", "metrics.csv", "config.yaml"):
            path = path.parent
        if not path.is_dir():
            raise DataError(f"{path}: not a folder (expected an eval output or a training run folder)")
        if (path / "eval.json").is_file():
            evals.append(load_eval(path))
        elif is_training_run(path):
            trainings.append(load_training(path))
        else:
            what = "neither an eval output (eval.json) nor a training run (metrics.csv + config.yaml)"
            raise DataError(f"{path}: {what}")
    return evals, trainings
