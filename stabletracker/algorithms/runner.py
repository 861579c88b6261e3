"""The training loop around an algorithm: run folder, logging, test-mode evaluation, checkpoints,
resume, progress output. Algorithm-agnostic: an algorithm provides ``window() -> scalars``,
``global_steps``, ``actor``, ``save(run_dir, meta)``, ``state_dict()``/``load_state_dict()``."""

from __future__ import annotations

import dataclasses
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Protocol

import torch
import yaml

from stabletracker.algorithms.common.checkpoint import load_checkpoint, snapshot_policy
from stabletracker.algorithms.common.logger import ScalarLogger
from stabletracker.atomic import write_atomic
from stabletracker.config import to_dict
from stabletracker.dynamics import Airframe
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.task import TaskConfig, TrackingTask

HELDOUT_SEED = 987_654_321  # test-mode paths: random loops never used for training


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


@torch.no_grad()
def test_mode(
    actor: torch.nn.Module, task_cfg: TaskConfig, steps: int, device: torch.device
) -> dict[str, float]:
    """Deterministic policy on held-out random loops (same loops and starts every time), from
    level starts whatever the training task's ``start_tilt_max_deg``: this is the tracking
    proxy of the bar (which starts level); recovery from a bank has its own evaluation suite."""
    cfg = dataclasses.replace(
        task_cfg, num_scenes=8, agents_per_scene=2, redraw_every_steps=0, episode_steps=steps + 1,
        start_tilt_max_deg=0.0,
    )
    task = TrackingTask(
        cfg, generator=torch.Generator(device=device).manual_seed(HELDOUT_SEED), device=device
    )
    state, obs = task.reset()
    rew, eh, ev, ed, lost = [], [], [], [], []
    for _ in range(steps):
        res = task.step(state, actor(obs))
        state, obs = res.state, res.obs
        e_h, e_v, e_d, lo = task.metrics(state)
        rew.append(res.reward), eh.append(e_h.abs()), ev.append(e_v.abs()), ed.append(e_d.abs())
        lost.append(lo.float())
    mean = lambda xs: float(torch.stack(xs).mean())  # noqa: E731
    return {
        "eval/reward_per_step": mean(rew),
        "eval/abs_e_h": mean(eh),
        "eval/abs_e_v": mean(ev),
        "eval/abs_e_d": mean(ed),
        "eval/lost_fraction": mean(lost),
    }


def run_metadata(command: str, seed: int, **extra: Any) -> dict[str, Any]:
    """What every checkpoint and model card records about the run and the machine (one place
    for SHAC and the SB3 baselines): command, seed, commit, machine, CPU, versions, threads."""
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


def write_run_config(run_dir: Path, cfg: Any, seed: int, command: str, algo: str | None = None) -> None:
    """``config.yaml``: (algo,) seed, command, the resolved airframe and the resolved config. The
    airframe's parameters and fingerprint are there so that a resume notices an edited airframe
    file instead of continuing on a different vehicle (:func:`resumed_config`)."""
    head = {"algo": algo} if algo else {}
    vehicle = Airframe.builtin(cfg.task.airframe).record()
    record = {**head, "seed": seed, "command": command, "airframe_record": vehicle, **to_dict(cfg)}
    write_atomic(run_dir / "config.yaml", lambda tmp: tmp.write_text(yaml.safe_dump(record, sort_keys=False)))


def progress_bar(total_steps: int, done_steps: int) -> Any:
    """The training progress bar (agent-steps) on stderr, for SHAC's loop and SB3's callback."""
    from tqdm import tqdm

    return tqdm(total=total_steps, initial=done_steps, unit="step", unit_scale=True, dynamic_ncols=True,
                file=sys.stderr, mininterval=2.0)  # fmt: skip


class RunConfig(Protocol):
    """The part of an algorithm's config the runner reads."""

    task: TaskConfig
    total_steps: int
    test_every_steps: int
    test_steps: int
    checkpoint_every_steps: int


class Trainer(Protocol):
    """What :func:`train` drives (SHAC's trainer; a new algorithm implements the same)."""

    global_steps: int  # agent-steps so far, over all ranks
    actor: torch.nn.Module  # the policy test mode evaluates
    device: torch.device

    def window(self) -> dict[str, float]:
        """One update; returns the scalars to log."""
        ...

    def save(self, run_dir: Path, meta: dict[str, Any]) -> None:
        """``checkpoint.pt`` (everything to resume) and ``policy.pt``, atomically."""
        ...

    def load_state_dict(self, data: dict[str, Any]) -> None:
        """Restore from a loaded ``checkpoint.pt``."""
        ...


def train(
    algo: Trainer,
    cfg: RunConfig,
    run_dir: Path,
    seed: int,
    command: str,
    resume: bool = False,
    progress: bool = True,
    stop_at_steps: int | None = None,
) -> dict[str, Any]:
    """Run ``algo`` to ``cfg.total_steps`` agent-steps (or stop early, checkpointed, at
    ``stop_at_steps``: what an interruption leaves); returns the final scalars."""
    end_steps = min(cfg.total_steps, stop_at_steps or cfg.total_steps)
    from stabletracker.algorithms.common.distributed import rank

    lead = rank() == 0  # logs, progress, config and summary from rank 0 only
    progress = progress and lead
    run_dir.mkdir(parents=True, exist_ok=True)
    if resume:
        algo.load_state_dict(load_checkpoint(run_dir / "checkpoint.pt", expect_kind="training"))
        if lead:  # drop rows logged after the checkpoint by the interrupted process
            truncate_metrics(run_dir, algo.global_steps)
    if lead:
        write_run_config(run_dir, cfg, seed, command)
    logger = ScalarLogger(run_dir) if lead else None
    meta = run_metadata(command, seed)
    t_start, steps_start = time.perf_counter(), algo.global_steps
    next_test = (algo.global_steps // cfg.test_every_steps + 1) * cfg.test_every_steps
    next_ckpt = (algo.global_steps // cfg.checkpoint_every_steps + 1) * cfg.checkpoint_every_steps
    bar = progress_bar(cfg.total_steps, algo.global_steps) if progress else None
    scalars: dict[str, float] = {}
    last_test = float("nan")  # shown until the next test-mode evaluation
    try:
        while algo.global_steps < end_steps:
            before = algo.global_steps
            scalars = algo.window()
            sps = (algo.global_steps - steps_start) / max(time.perf_counter() - t_start, 1e-9)
            scalars["charts/agent_steps_per_s"] = sps
            if lead and (algo.global_steps >= next_test or algo.global_steps >= end_steps):
                scalars.update(test_mode(algo.actor, cfg.task, cfg.test_steps, algo.device))
                last_test = scalars["eval/reward_per_step"]
                next_test += cfg.test_every_steps
            if logger is not None:
                logger.log(algo.global_steps, scalars)
            if bar is not None:
                bar.update(algo.global_steps - before)
                bar.set_postfix(
                    reward=f"{scalars['reward/mean_per_step']:.4f}",
                    test=f"{last_test:.4f}",
                )
            if algo.global_steps >= next_ckpt:
                algo.save(run_dir, {**meta, "wall_time_s": time.perf_counter() - t_start})
                if lead:
                    snapshot_policy(run_dir, algo.global_steps)
                next_ckpt += cfg.checkpoint_every_steps
    finally:
        if bar is not None:
            bar.close()
        if logger is not None:
            logger.close()
    wall = time.perf_counter() - t_start
    algo.save(run_dir, {**meta, "wall_time_s": wall})
    if lead:
        snapshot_policy(run_dir, algo.global_steps)
    summary = {
        "global_steps": algo.global_steps,
        "wall_time_s": wall,
        "agent_steps_per_s": (algo.global_steps - steps_start) / max(wall, 1e-9),
        **scalars,
    }
    if lead:
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def truncate_metrics(run_dir: Path, max_step: int) -> None:
    """Drop the rows of ``metrics.csv`` logged after ``max_step`` (by the interrupted process)."""
    path = run_dir / "metrics.csv"
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    kept = lines[:1] + [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= max_step]
    path.write_text("".join(kept))


# What a resume may change, for every algorithm: the budget and the logging/test/checkpoint
# schedule. Anything else (the task, the networks, the learning rates) would make the run's record
# describe something other than what trained.
RESUME_KEYS = ("total_steps", "log_every_steps", "test_every_steps", "test_steps", "checkpoint_every_steps")


def resumed_config(
    run_dir: Path, config_cls: type, overrides: dict[str, Any] | None, algo: str | None = None
) -> tuple[Any, int, str]:
    """(config, seed, first command) of the run in ``run_dir`` (its ``config.yaml``), with
    ``overrides`` applied: only :data:`RESUME_KEYS` that ``config_cls`` has; any other key is a
    one-line error naming it. ``algo``: the run must record this algorithm (SB3 runs do)."""
    from stabletracker.config import from_dict, load_yaml, replace_nested

    saved = load_yaml(run_dir / "config.yaml")
    recorded = saved.pop("algo", None)
    if algo is not None and recorded != algo:
        raise StableTrackerError(f"{run_dir} is not a '{algo}' run")
    seed = int(saved.pop("seed"))
    first_command = str(saved.pop("command", "?")).split(" [resumed: ")[0]
    vehicle = saved.pop("airframe_record", None)  # absent in runs written before 2026-12-15
    cfg = from_dict(config_cls, saved)
    changed = vehicle and Airframe.builtin(cfg.task.airframe).changes_since(vehicle)
    if changed:
        raise ConfigError(
            f"{run_dir}: airframe '{cfg.task.airframe}' has changed since the run started ({changed}); "
            "restore it to resume"
        )
    if overrides:
        allowed = [k for k in RESUME_KEYS if k in {f.name for f in dataclasses.fields(config_cls)}]
        bad = sorted(k for k in overrides if k not in allowed)
        if bad:
            raise ConfigError(f"'{bad[0]}' cannot change on resume (only {', '.join(allowed)})")
        cfg = replace_nested(cfg, overrides)
    return cfg, seed, first_command


def check_run_dir(run_dir: Path, resume: bool) -> None:
    if resume and not (run_dir / "checkpoint.pt").is_file():
        raise StableTrackerError(f"--resume: no checkpoint in {run_dir}")
    if not resume and (run_dir / "checkpoint.pt").exists():
        raise StableTrackerError(f"{run_dir} already holds a run; use --resume or another --out")
