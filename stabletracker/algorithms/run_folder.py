"""One training's folder, for every algorithm: what it holds and the only ways it is written.

``RUN/config.yaml`` (seed, command, resolved airframe, resolved config), ``metrics.csv`` and
``tb/`` (the logger's), ``checkpoint.pt`` (everything to resume), ``policy.pt`` (what evaluation
loads), ``snapshots/policy_<steps>.pt`` and ``summary.json``; after a recipe's vertical trim
(evaluation/trim.py) also ``policy_untrimmed.pt`` and ``trim.json``. Every file goes through the one
atomic writer (:mod:`stabletracker.atomic`) except the logger's append-only rows, which a
resume truncates to the checkpoint (:meth:`RunFolder.truncate_metrics`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import yaml

from stabletracker.algorithms.common.checkpoint import copy_atomic, load_checkpoint
from stabletracker.atomic import write_atomic
from stabletracker.config import to_dict
from stabletracker.dynamics import Airframe
from stabletracker.errors import ConfigError, StableTrackerError

# What a resume may change, for every algorithm: the budget and the logging/test/checkpoint
# schedule. Anything else (the task, the networks, the learning rates) would make the run's record
# describe something other than what trained.
RESUME_KEYS = ("total_steps", "log_every_steps", "test_every_steps", "test_steps", "checkpoint_every_steps")


@dataclasses.dataclass(frozen=True)
class RunFolder:
    path: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))

    @property
    def checkpoint(self) -> Path:
        return self.path / "checkpoint.pt"

    @property
    def policy(self) -> Path:
        return self.path / "policy.pt"

    def check(self, resume: bool) -> None:
        """A resume needs a checkpoint; a new run must not overwrite one (one-line errors)."""
        if resume and not self.checkpoint.is_file():
            raise StableTrackerError(f"--resume: no checkpoint in {self.path}")
        if not resume and self.checkpoint.exists():
            raise StableTrackerError(f"{self.path} already holds a run; use --resume or another --out")

    def create(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)

    def write_config(self, cfg: Any, seed: int, command: str, algo: str | None = None) -> None:
        """``config.yaml``: (algo,) seed, command, the resolved airframe and the resolved config.
        The airframe's parameters and fingerprint are there so that a resume notices an edited
        airframe file instead of continuing on a different vehicle (:meth:`resumed_config`)."""
        head = {"algo": algo} if algo else {}
        vehicle = Airframe.builtin(cfg.task.airframe).record()
        record = {**head, "seed": seed, "command": command, "airframe_record": vehicle, **to_dict(cfg)}
        write_atomic(self.path / "config.yaml", lambda tmp: tmp.write_text(yaml.safe_dump(record, sort_keys=False)))

    def resumed_config(
        self, config_cls: type, overrides: dict[str, Any] | None, algo: str | None = None
    ) -> tuple[Any, int, str]:
        """(config, seed, first command) of the run (its ``config.yaml``), with ``overrides``
        applied: only :data:`RESUME_KEYS` that ``config_cls`` has; any other key is a one-line
        error naming it. ``algo``: the run must record this algorithm (SB3 runs do)."""
        from stabletracker.config import from_dict, load_yaml, replace_nested

        saved = load_yaml(self.path / "config.yaml")
        recorded = saved.pop("algo", None)
        if algo is not None and recorded != algo:
            raise StableTrackerError(f"{self.path} is not a '{algo}' run")
        seed = int(saved.pop("seed"))
        first_command = str(saved.pop("command", "?")).split(" [resumed: ")[0]
        vehicle = saved.pop("airframe_record", None)  # absent in runs of older versions
        cfg = from_dict(config_cls, saved)
        changed = vehicle and Airframe.builtin(cfg.task.airframe).changes_since(vehicle)
        if changed:
            raise ConfigError(
                f"{self.path}: airframe '{cfg.task.airframe}' has changed since the run started ({changed}); "
                "restore it to resume"
            )
        if overrides:
            allowed = [k for k in RESUME_KEYS if k in {f.name for f in dataclasses.fields(config_cls)}]
            bad = sorted(k for k in overrides if k not in allowed)
            if bad:
                raise ConfigError(f"'{bad[0]}' cannot change on resume (only {', '.join(allowed)})")
            cfg = replace_nested(cfg, overrides)
        return cfg, seed, first_command

    def load_checkpoint(self) -> dict[str, Any]:
        return load_checkpoint(self.checkpoint, expect_kind="training")

    def truncate_metrics(self, max_step: int) -> None:
        """Drop the rows of ``metrics.csv`` logged after ``max_step`` (by an interrupted process)."""
        path = self.path / "metrics.csv"
        if not path.is_file():
            return
        lines = path.read_text().splitlines(keepends=True)
        kept = lines[:1] + [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= max_step]
        write_atomic(path, lambda tmp: tmp.write_text("".join(kept)))

    def snapshot(self, global_steps: int) -> Path:
        """Copy the current ``policy.pt`` to ``snapshots/policy_<steps>.pt``, so that a policy from
        any point of training can be evaluated and chosen later (``stabletracker select``)."""
        return copy_atomic(self.policy, self.path / "snapshots" / f"policy_{global_steps:010d}.pt")

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_atomic(self.path / "summary.json", lambda tmp: tmp.write_text(json.dumps(summary, indent=2)))


__all__ = ["RESUME_KEYS", "RunFolder"]
