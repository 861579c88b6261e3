"""The training loop around an algorithm: test-mode evaluation, checkpoints, resume, over the run
folder (:mod:`~stabletracker.algorithms.run_folder`) and the session's schedule, logger and
progress bar (:mod:`~stabletracker.algorithms.session`), which the SB3 callback drives too.
Algorithm-agnostic: an algorithm provides ``window() -> scalars``, ``global_steps``, ``actor``,
``save(run_dir, meta)``, ``state_dict()``/``load_state_dict()`` (:class:`Trainer`)."""

from __future__ import annotations

import contextlib
import dataclasses
import shlex
import signal
import sys
import threading
from pathlib import Path
from typing import Any, Protocol

import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.algorithms.session import Session, run_metadata
from stabletracker.task import TaskConfig, TrackingTask

HELDOUT_SEED = 987_654_321  # test-mode paths: random loops never used for training


@torch.no_grad()
def test_mode(
    actor: GaussianActor, task_cfg: TaskConfig, steps: int, device: torch.device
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
    memory = actor.initial_memory(task.num_agents)  # a recurrent actor's hidden state
    rew, eh, ev, ed, lost = [], [], [], [], []
    for _ in range(steps):
        action, memory = actor.act(obs, memory)
        res = task.step(state, action)
        state, obs = res.state, res.obs
        memory = actor.restart_memory(memory, res.terminated | res.truncated)  # a crashed agent restarts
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

    lead = rank() == 0  # logs, progress, config, snapshots and summary from rank 0 only
    folder = RunFolder(run_dir)
    with folder.writing() if lead else contextlib.nullcontext():  # one writer per folder
        return _train(algo, cfg, folder, seed, command, resume, progress, end_steps, lead)


def _train(algo: Trainer, cfg: RunConfig, folder: RunFolder, seed: int, command: str, resume: bool, progress: bool,
           end_steps: int, lead: bool) -> dict[str, Any]:  # fmt: skip
    if resume:
        algo.load_state_dict(folder.load_checkpoint())
        if lead:  # drop rows logged after the checkpoint by the interrupted process
            folder.truncate_metrics(algo.global_steps)
    if lead:
        folder.write_config(cfg, seed, command)
    session = Session(folder, cfg, run_metadata(command, seed), algo.global_steps, progress, lead)
    stop = _StopAtWindowEnd()
    try:
        with stop:
            while algo.global_steps < end_steps and not stop.asked:
                _window(algo, cfg, folder, session, end_steps, lead)
    finally:
        session.close()
    _save(algo, folder, session)
    if stop.asked:  # checkpointed at the end of the window Ctrl-C fell in; nothing after it (no trim)
        print(f"interrupted: checkpoint at {algo.global_steps:,} agent-steps in {folder.path}; resume with: "
              f"stabletracker train --resume {shlex.quote(str(folder.path))}", file=sys.stderr, flush=True)  # fmt: skip
        raise KeyboardInterrupt
    return session.finish(algo.global_steps)


class _StopAtWindowEnd:
    """While entered (in the main thread of a single-process run), the first Ctrl-C (SIGINT) only
    sets ``asked``: the window under way ends and is checkpointed, so an interrupted training
    resumes from where it stopped, never from a half-applied update. A second Ctrl-C interrupts
    at once (the default handler is back)."""

    def __init__(self) -> None:
        self.asked = False
        self._previous = None

    def _handler(self, signum, frame) -> None:  # noqa: ARG002 - signal's signature
        self.asked = True
        signal.signal(signal.SIGINT, self._previous)
        print("Ctrl-C: stopping at the end of this window (again to stop at once)", file=sys.stderr, flush=True)

    def __enter__(self) -> _StopAtWindowEnd:
        from stabletracker.algorithms.common.distributed import is_distributed

        if threading.current_thread() is threading.main_thread() and not is_distributed():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _window(algo: Trainer, cfg: RunConfig, folder: RunFolder, session: Session, end_steps: int, lead: bool) -> None:
    """One update, its logging, its test and its scheduled checkpoint."""
    scalars = algo.window()
    steps = algo.global_steps
    scalars["charts/agent_steps_per_s"] = session.steps_per_s(steps)
    if lead and (session.test.due(steps) or steps >= end_steps):
        scalars.update(test_mode(algo.actor, cfg.task, cfg.test_steps, algo.device))
    session.record(steps, scalars)
    session.advance(steps)
    if session.checkpoint.due(steps):
        _save(algo, folder, session)
        session.checkpoint.done(steps)


def _save(algo: Trainer, folder: RunFolder, session: Session) -> None:
    algo.save(folder.path, session.meta_now())
    if session.lead:
        folder.snapshot(algo.global_steps)
