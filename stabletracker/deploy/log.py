"""The fly node's log: one JSON line per control cycle (and one per event), and its summary.

A cycle line: ``{"t_s", "phase", "obs", "action", "thrust", "rates_frd_radps", "latency_ms",
"stages_ms"}`` (vehicle time s, the policy's observation and action, the normalised thrust and FRD
body rates sent, state-in to setpoint-out ms, and that latency in its parts: ``{"wait",
"obs_policy", "send"}`` ms, deploy/node.py's STAGES); an event line: ``{"event": "..."}``.
``stabletracker flylog`` prints the summary and plots it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from stabletracker.errors import StableTrackerError


class FlightLog:
    """Appends lines to ``path`` (line-buffered, so a crash keeps every cycle before it)."""

    def __init__(self, path: str | Path) -> None:
        try:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "w", buffering=1)  # noqa: SIM115 - closed by close()
        except OSError as exc:
            raise StableTrackerError(f"cannot write the flight log {path}: {exc.strerror}") from None

    def cycle(self, t_s: float, phase: str, obs: np.ndarray, action: np.ndarray, thrust: float,
              rates_frd_radps: np.ndarray, latency_ms: float,
              stages_ms: dict[str, float] | None = None) -> None:  # fmt: skip
        record = {
            "t_s": round(t_s, 6), "phase": phase, "obs": [float(x) for x in obs], "action": [float(x) for x in action],
            "thrust": float(thrust), "rates_frd_radps": [float(x) for x in rates_frd_radps],
            "latency_ms": round(latency_ms, 4),
        }  # fmt: skip
        if stages_ms is not None:
            record["stages_ms"] = {k: round(v, 4) for k, v in stages_ms.items()}
        self._write(record)

    def event(self, line: str) -> None:
        self._write({"event": line})

    def _write(self, record: dict[str, Any]) -> None:
        self._file.write(json.dumps(record) + "\n")

    def close(self) -> None:
        self._file.close()


def read_log(path: str | Path) -> tuple[list[dict[str, Any]], list[str]]:
    """(cycle records, event lines) of a flight log."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise StableTrackerError(f"cannot read the flight log {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise StableTrackerError(f"{path}: not a flight log (not UTF-8 text)") from None
    cycles, events = [], []
    for i, line in enumerate(lines, 1):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            raise StableTrackerError(f"{path}:{i}: not a flight log line") from None
        if isinstance(rec, dict) and isinstance(rec.get("event"), str):
            events.append(rec["event"])
        elif _is_cycle(rec):
            cycles.append(rec)
        else:
            raise StableTrackerError(f"{path}:{i}: not a flight log line (a cycle or an event, as `fly --log` writes)")
    return cycles, events


def _is_cycle(rec: Any) -> bool:
    """A cycle record as :meth:`FlightLog.cycle` writes it: the numbers the summary and plot read."""
    if not isinstance(rec, dict):
        return False
    numbers = [rec.get(k) for k in ("t_s", "thrust", "latency_ms")]
    action = rec.get("action")
    return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in numbers) and \
        isinstance(action, list) and len(action) == 4 and \
        all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in action)  # fmt: skip


def summarize_log(path: str | Path) -> dict[str, Any]:
    """Cycles, flown time, latency p50/p99 (ms), the p50/p99 of each part of it (``stages``: name
    -> (p50, p99) ms, over the cycles that record their parts) and the events of a flight log."""
    cycles, events = read_log(path)
    lat = np.array([c["latency_ms"] for c in cycles], dtype=np.float64)
    t = [c["t_s"] for c in cycles]
    parts: dict[str, list[float]] = {}
    for c in cycles:
        stages = c.get("stages_ms")
        if isinstance(stages, dict):
            for name, ms in stages.items():
                if isinstance(ms, (int, float)) and not isinstance(ms, bool):
                    parts.setdefault(str(name), []).append(float(ms))
    return {
        "cycles": len(cycles), "duration_s": (t[-1] - t[0]) if t else 0.0,
        "latency_p50_ms": float(np.percentile(lat, 50)) if len(lat) else None,
        "latency_p99_ms": float(np.percentile(lat, 99)) if len(lat) else None,
        "stages": {name: tuple(float(x) for x in np.percentile(v, [50, 99])) for name, v in parts.items()},
        "events": events,
    }  # fmt: skip


def plot_log(path: str | Path, png: str | Path) -> None:
    """Actions, thrust and latency over time of a flight log, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cycles, _ = read_log(path)
    if not cycles:
        raise StableTrackerError(f"{path}: no control cycles to plot")
    t = np.array([c["t_s"] for c in cycles])
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(t, np.array([c["action"] for c in cycles]), label=["u thrust", "u roll", "u pitch", "u yaw"])
    axes[0].set_ylabel("action")
    axes[0].legend(fontsize=7, ncol=4)
    axes[1].plot(t, [c["thrust"] for c in cycles])
    axes[1].set_ylabel("thrust (normalised)")
    axes[2].plot(t, [c["latency_ms"] for c in cycles], ".", ms=2)
    axes[2].set_ylabel("latency (ms)")
    axes[2].set_xlabel("vehicle time (s)")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
