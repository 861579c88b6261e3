"""One training run of any algorithm (SHAC, PPO, SAC): what ``stabletracker train`` and
``stabletracker reproduce`` both call, so a reproduction trains exactly as ``train`` does.

:func:`plan_training` checks what the run needs before any work (the algorithm, the run folder,
the YAML and key=value overrides, a resume) and returns a :class:`TrainingPlan`; the caller sets
the process flags (:func:`stabletracker.runtime.configure_process` with ``plan.flush_denormal``)
and calls :meth:`TrainingPlan.run`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stabletracker.errors import ConfigError, StableTrackerError

ALGOS = ("shac", "ppo", "sac")


# The largest seed torch.Generator.manual_seed takes as a signed 64-bit number; the trainer adds
# 1000 x rank + 2 to it, which its unsigned 64-bit range still holds.
MAX_SEED = 2**63 - 1


def check_seed(seed: int, what: str = "--seed") -> None:
    """A seed in 0..MAX_SEED, or a one-line ConfigError (``what``: how the message names it)."""
    if not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{what} is outside 0 to 2**63-1 = {MAX_SEED}, the range torch's generator is seeded with")


def default_run_dir(algo: str, preset: str, seed: int) -> Path:
    return Path(f"runs/{algo}_{preset}_s{seed}")


@dataclass(frozen=True)
class TrainingPlan:
    """A checked training run. ``cfg`` is SHAC's resolved config (PPO and SAC resolve theirs in
    :func:`~stabletracker.algorithms.sb3.train_sb3`); ``command`` is what the run records."""

    algo: str
    preset: str
    run_dir: Path
    seed: int
    command: str
    resume: bool
    overrides: dict[str, Any] = field(default_factory=dict)
    cfg: Any = None

    @property
    def flush_denormal(self) -> bool:
        """SHAC's BPTT gradients decay into subnormal floats (runtime.py); SB3 trains as it always has."""
        return self.algo == "shac"

    def banner(self) -> str:
        """One line: what is trained where (SHAC: its budget, agents, scenes and seed); a second
        on a machine where torch has compiled nothing yet, so that a first window's long wait
        is expected."""
        from stabletracker.dynamics.warmup import caches_built

        head = f"training {self.algo} ({self.preset if not self.resume else 'resumed'}) -> {self.run_dir}"
        if self.cfg is None:
            return head
        task = self.cfg.task
        line = (f"{head}: {self.cfg.total_steps:,} agent-steps, {task.num_agents} agents in {task.num_scenes} scenes, "
                f"seed {self.seed}")  # fmt: skip
        if self.cfg.compile_dynamics and not caches_built():
            line += ("\n(a first compilation on this machine: the first window also builds torch's compile caches, "
                     "tens of seconds more; later trainings reuse them)")  # fmt: skip
        return line

    def run(self, device: str = "cpu", progress: bool = True) -> dict[str, Any]:
        """Train (or resume); returns the run's summary (``summary.json``)."""
        if self.algo == "shac":
            return train_shac_recipe(self.cfg, self.run_dir, self.seed, self.command, device, resume=self.resume,
                                     progress=progress)  # fmt: skip
        from stabletracker.algorithms.sb3 import train_sb3

        return train_sb3(self.algo, self.preset, self.run_dir, self.seed, self.command, self.overrides,
                         resume=self.resume, device=device, progress=progress)  # fmt: skip


def train_shac_recipe(cfg: Any, run_dir: Path, seed: int, command: str, device: str = "cpu", resume: bool = False,
                      progress: bool = True) -> dict[str, Any]:  # fmt: skip
    """SHAC's whole recipe: the trainer, then what follows it (:func:`finish_recipe`); returns the
    run's summary."""
    from stabletracker.algorithms.shac.run import train_shac

    summary = train_shac(cfg, run_dir, seed, command, device, resume=resume, progress=progress)
    return finish_recipe(cfg, run_dir, summary, progress)


def finish_recipe(cfg: Any, run_dir: Path, summary: dict[str, Any], progress: bool = False) -> dict[str, Any]:
    """After SHAC's trainer: with ``cfg.trim`` the vertical trim of the final policy
    (evaluation/trim.py), once per trained policy, on rank 0. The summary gains ``trim_wall_time_s``
    and ``recipe_wall_time_s`` (training plus trim: what the recipe costs) and is written again."""
    from stabletracker.algorithms.common.distributed import rank
    from stabletracker.algorithms.run_folder import RunFolder

    if not cfg.trim or "recipe_wall_time_s" in summary or rank() != 0:
        return summary
    from stabletracker.evaluation.trim import print_record, trim_run

    record = trim_run(run_dir, range_trim=cfg.trim_range)
    if progress:
        print_record(record)
    summary = {**summary, "trim_wall_time_s": record["wall_time_s"],
               "recipe_wall_time_s": summary["wall_time_s"] + record["wall_time_s"]}  # fmt: skip
    RunFolder(run_dir).write_summary(summary)
    return summary


def plan_training(
    algo: str,
    preset: str,
    run_dir: Path,
    seed: int,
    command: str,
    config_yaml: str | None = None,
    overrides: Sequence[str] = (),
    resume: bool = False,
) -> TrainingPlan:
    """Check a run before any work: ``algo`` in :data:`ALGOS`, the run folder (a fresh run must
    not hold one, a resume must), the overrides (YAML file, then ``key=value`` items, strict keys)
    and, for SHAC, the resolved config; a resume keeps the run's config, seed and first command."""
    from stabletracker.config import apply_overrides, load_yaml

    if algo not in ALGOS:
        raise StableTrackerError(f"unknown algorithm '{algo}' (available: {', '.join(ALGOS)})")
    check_seed(seed, f"--seed {seed}")
    if algo != "shac":  # train_sb3 checks the folder and resolves the config itself
        tree = apply_overrides(load_yaml(config_yaml) if config_yaml else {}, list(overrides))
        return TrainingPlan(algo, preset, run_dir, seed, command, resume, tree)
    from stabletracker.algorithms.run_folder import RunFolder
    from stabletracker.algorithms.shac.run import resolve_config, resumed

    RunFolder(run_dir).check(resume)  # before any work
    tree = apply_overrides(load_yaml(config_yaml) if config_yaml else {}, list(overrides))
    if resume:
        cfg, seed, first_command = resumed(run_dir, tree)
        command = f"{first_command} [resumed: {command}]"  # keep the command that started the run
    else:
        cfg = resolve_config(preset, tree)
    return TrainingPlan(algo, preset, run_dir, seed, command, resume, tree, cfg)


__all__ = [
    "ALGOS", "MAX_SEED", "TrainingPlan", "check_seed", "default_run_dir", "finish_recipe", "plan_training",
    "train_shac_recipe",
]
