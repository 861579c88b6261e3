"""One training session's schedule and outputs, for every algorithm: when to log, test and
checkpoint, the progress bar, the scalars logger, the run's metadata and its summary. SHAC's loop
(:func:`stabletracker.algorithms.runner.train`) and the SB3 callback both drive it, so the two
cannot drift apart (they did: the SB3 copy had no CPU field in its metadata)."""

from __future__ import annotations

import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from stabletracker.algorithms.common.logger import ScalarLogger
from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.progress import Progress


def git_commit() -> str:
    """Short HEAD hash, with "-dirty" when tracked package files differ from it (then the run's
    config.yaml, not the commit's presets, is the record of what ran)."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=here, timeout=5
        )
        head = out.stdout.strip()
        if not head:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", str(here.parent)],
            capture_output=True, text=True, cwd=here, timeout=5,
        )
        return head + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def run_metadata(command: str, seed: int, **extra: Any) -> dict[str, Any]:
    """What every checkpoint and model card records about the run and the machine: command,
    seed, commit, machine, CPU, versions, threads."""
    return {
        "command": command,
        "seed": seed,
        "git_commit": git_commit(),
        "machine": platform.node(),
        "cpu": platform.processor() or platform.machine(),
        "torch": str(torch.__version__),
        "threads": torch.get_num_threads(),
        "python": sys.version.split()[0],
        **extra,
    }


@dataclass
class Every:
    """A step schedule: due at the first multiple of ``every_steps`` after the last time it was
    done (a resume starts from its step count)."""

    every_steps: int
    next_steps: int = 0

    @classmethod
    def after(cls, every_steps: int, steps: int) -> Every:
        return cls(every_steps, (steps // every_steps + 1) * every_steps)

    def due(self, steps: int) -> bool:
        return steps >= self.next_steps

    def done(self, steps: int) -> None:
        self.next_steps = (steps // self.every_steps + 1) * self.every_steps


class Session:
    """Schedules from ``cfg`` (``test_every_steps``, ``checkpoint_every_steps``, and
    ``log_every_steps`` if the config has one: else every update is logged) counted from
    ``start_steps``; the logger, the progress bar and the summary only where ``lead`` (rank 0)."""

    def __init__(
        self, folder: RunFolder, cfg: Any, meta: dict[str, Any], start_steps: int, progress: bool, lead: bool = True
    ) -> None:
        self.folder, self.meta, self.lead = folder, meta, lead
        self.t_start, self.start_steps = time.perf_counter(), start_steps
        self.log = Every.after(getattr(cfg, "log_every_steps", 1), start_steps)
        self.test = Every.after(cfg.test_every_steps, start_steps)
        self.checkpoint = Every.after(cfg.checkpoint_every_steps, start_steps)
        self.logger = ScalarLogger(folder.path) if lead else None
        self.bar = None
        if progress and lead:
            self.bar = Progress("train", cfg.total_steps, initial=start_steps)
        self._bar_steps = start_steps
        self.scalars: dict[str, float] = {}
        self._last_test = float("nan")  # shown until the next test

    def elapsed_s(self) -> float:
        return time.perf_counter() - self.t_start

    def steps_per_s(self, steps: int) -> float:
        return (steps - self.start_steps) / max(self.elapsed_s(), 1e-9)

    def meta_now(self) -> dict[str, Any]:
        """The metadata a checkpoint written now records."""
        return {**self.meta, "wall_time_s": self.elapsed_s()}

    def advance(self, steps: int) -> None:
        """Move the progress bar to ``steps``."""
        if self.bar is not None:
            self.bar.update(steps - self._bar_steps)
        self._bar_steps = steps

    def record(self, steps: int, scalars: dict[str, float]) -> None:
        """Log ``scalars`` at ``steps`` (test scalars included: marks the test done) and show
        the reward and the last test reward on the bar."""
        if "eval/reward_per_step" in scalars:
            self._last_test = scalars["eval/reward_per_step"]
            self.test.done(steps)
        if self.logger is not None:
            self.logger.log(steps, scalars)
        self.log.done(steps)
        self.scalars = scalars
        if self.bar is not None and "reward/mean_per_step" in scalars:
            self.bar.note(reward=f"{scalars['reward/mean_per_step']:.4f}", test=f"{self._last_test:.4f}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.logger is not None:
            self.logger.close()

    def finish(self, steps: int) -> dict[str, Any]:
        """The run's summary (also ``summary.json``, from the lead): steps, wall time, rate and
        the last scalars."""
        wall = self.elapsed_s()
        summary = {"global_steps": steps, "wall_time_s": wall,
                   "agent_steps_per_s": (steps - self.start_steps) / max(wall, 1e-9), **self.scalars}  # fmt: skip
        if self.lead:
            self.folder.write_summary(summary)
        return summary


__all__ = ["Every", "Session", "git_commit", "run_metadata"]
