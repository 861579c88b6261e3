"""One training's folder, for every algorithm: what it holds and the only ways it is written.

``RUN/config.yaml`` (seed, command, resolved airframe, resolved config), ``metrics.csv`` and
``tb/`` (the logger's), ``checkpoint.pt`` (everything to resume), ``policy.pt`` (what evaluation
loads), ``snapshots/policy_<steps>.pt`` and ``summary.json``; after a recipe's vertical trim
(evaluation/trim.py) also ``policy_untrimmed.pt`` and ``trim.json``. Every file goes through the one
atomic writer (:mod:`stabletracker.atomic`) except the logger's append-only rows, which a
resume truncates to the checkpoint (:meth:`RunFolder.truncate_metrics`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
from collections.abc import Iterator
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
# Files that only a training writes: a fresh run into a folder holding one would mix two runs.
RUN_FILES = ("checkpoint.pt", "config.yaml", "metrics.csv", "policy.pt")
LOCK_NAME = ".lock"  # held (fcntl.flock) by the process writing the folder, with its pid inside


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

    def stage(self) -> str:
        """How far the run in this folder got, the one reading of a folder that every command
        decides on (train, sweep, reproduce): "trained" (``summary.json``: the training ended; a
        recipe's trim may still be due), "interrupted" (a checkpoint to resume from) or "new"
        (no checkpoint: a fresh run may start if :meth:`check` allows it)."""
        if (self.path / "summary.json").is_file():
            return "trained"
        return "interrupted" if self.checkpoint.is_file() else "new"

    def check(self, resume: bool) -> None:
        """A resume needs a checkpoint; a new run must not write into a folder holding another
        run's files (one-line errors)."""
        if resume and not self.checkpoint.is_file():
            raise StableTrackerError(f"--resume: no checkpoint in {self.path}")
        held = [name for name in RUN_FILES if (self.path / name).exists()]
        if not resume and held:
            how = f"resume it with `stabletracker train --resume {self.path}`" if self.checkpoint.exists() else \
                "remove them"  # fmt: skip
            raise StableTrackerError(f"{self.path} already holds a run ({', '.join(held)}); {how} or choose "
                                     "another --out")  # fmt: skip

    def create(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)

    @contextlib.contextmanager
    def writing(self) -> Iterator[None]:
        """Hold ``RUN/.lock`` while this process writes the folder: a second writer (a second
        train or resume of the same folder) is a one-line error naming the holder's pid, instead
        of two processes interleaving checkpoints. The kernel drops the lock with the process,
        however it ends, so a killed training never leaves the folder locked."""
        self.create()
        handle = (self.path / LOCK_NAME).open("a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "?"
            handle.close()
            raise StableTrackerError(f"{self.path} is being written by process {holder}; wait for it to end or "
                                     "choose another --out") from None  # fmt: skip
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        try:
            yield
        finally:
            handle.close()  # releases the lock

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
        if algo is None and recorded is not None:  # SHAC records none; an SB3 run was read as SHAC's config
            raise StableTrackerError(f"{self.path} is a '{recorded}' run: resume it with --algo {recorded}")
        if not isinstance(saved.get("seed"), int):
            raise ConfigError(f"{self.path / 'config.yaml'}: lacks the run's seed (key 'seed', a whole number)")
        trained = self.load_checkpoint().get("config")
        if trained is not None:  # files written before the checkpoint kept its config: nothing to compare
            _check_as_trained(self.path / "config.yaml", saved, trained)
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


def _check_as_trained(path: Path, saved: dict[str, Any], trained: dict[str, Any], prefix: str = "") -> None:
    """``config.yaml`` says what the checkpoint trained with, budget keys aside: a key missing or
    edited by hand would resume a run its record no longer describes (one line naming the key)."""
    for key, value in trained.items():
        name = prefix + key
        if not prefix and key in RESUME_KEYS:
            continue  # the budget: a resume may change it (with KEY=VALUE)
        if key not in saved:
            raise ConfigError(f"{path}: lacks key '{name}' that the run trained with; restore it to resume")
        if isinstance(value, dict) and isinstance(saved[key], dict):
            _check_as_trained(path, saved[key], value, f"{name}.")
        elif saved[key] != value:
            raise ConfigError(f"{path}: '{name}' is {saved[key]!r}, the run trained with {value!r}; restore it to "
                              f"resume (only {', '.join(RESUME_KEYS)} may change, as KEY=VALUE)")  # fmt: skip


__all__ = ["LOCK_NAME", "RESUME_KEYS", "RUN_FILES", "RunFolder"]
