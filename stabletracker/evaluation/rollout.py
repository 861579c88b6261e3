"""Batched closed-loop evaluation: every run is one agent in its own scene, all in one batch.

A run is (trajectory, speed, distance, start perspective, duration). Runs go through the
simulator together; given the seed, results are deterministic. A run whose drone terminates
(crash, too far, non-finite) counts as lost from then on, with the worst image errors, and its
drone record and distance error stay at the terminal state.

Sensing: by default (and with ``PerceptionConfig`` kind "ideal") the policy observes the task's
privileged observation. With the realistic sensor the target part and the own state of the
observation come from the detector and the estimators (task/perception.py), built by the same
:func:`~stabletracker.task.observation.observation`, so the layout is the training one; the
perception series (detections, estimate) are recorded too. Policies that read the true state
rather than the observation (the follower, the planner) are not affected by it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from stabletracker.dynamics.rotorpy_sim import RotorPyConfig, RotorPyQuadrotor
from stabletracker.errors import ConfigError
from stabletracker.evaluation.output import EvalResult
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.evaluation.spec import RunSpec, build_target
from stabletracker.progress import Progress
from stabletracker.targets import SampledTrajectory
from stabletracker.task import StepResult, TaskConfig, TaskState, TrackingTask, target_in_camera
from stabletracker.task.noise import key_of
from stabletracker.task.perception import Perceived, PerceptionConfig
from stabletracker.task.randomisation import RandomisationConfig


class Policy(Protocol):
    """What the evaluator drives: the learned policies and the classical baselines alike.

    ``obs_keys``: the TaskConfig observation keys the policy was trained with (``{}``: the task's
    own, for policies that read the true state); ``batch_block`` (runs): pad the batch to whole
    blocks (see :func:`evaluate`; 1: no padding)."""

    name: str
    obs_keys: Mapping[str, Any]
    batch_block: int

    def reset(self, task: TrackingTask, state: TaskState) -> None: ...

    def act(self, task: TrackingTask, state: TaskState, obs: Tensor) -> Tensor: ...


def _desired_distances(specs: list[RunSpec], steps: int, dt_s: float) -> Tensor:
    """(T, B) desired distance of each run in force during control step k (from time k dt)."""
    t_s = dt_s * np.arange(steps)
    cols = []
    for s in specs:  # per run, not per step: a schedule has a handful of entries
        times = np.array([t for t, _ in s.distance_schedule], dtype=np.float64)
        values = np.array([s.distance_m] + [d for _, d in s.distance_schedule], dtype=np.float64)
        cols.append(values[np.searchsorted(times, t_s, side="right")])
    return torch.from_numpy(np.stack(cols, axis=1))


def _eval_task(
    policy: Policy, batch: list[RunSpec], base: TaskConfig, steps: int, seed: int, device: str,
    perturbation: Perturbation | None = None, perception: PerceptionConfig | None = None,
    sim: RotorPyConfig | None = None,
) -> tuple[TrackingTask, TaskState, Tensor]:
    """The evaluation task of ``batch`` (one run per scene) and its start state and observation,
    with ``perception`` (default ideal) between the world and the policy, whatever the policy was
    trained with."""
    # The observation the policy was trained on (a distance-conditioned actor takes 18 numbers);
    # the noise draws do not depend on it, so every policy still sees identical conditions.
    cfg = dataclasses.replace(
        base, num_scenes=len(batch), agents_per_scene=1, episode_steps=steps + 1, redraw_every_steps=0,
        **policy.obs_keys, distance_range_m=None, distance_changes_per_s=0.0,
        perception=perception or PerceptionConfig(), perception_fraction=1.0,
        # Evaluation flies the runs' own conditions: no training randomisation, no drawn paths.
        randomisation=RandomisationConfig(), agile_fraction=0.0,
    )  # fmt: skip
    target = SampledTrajectory.stack([build_target(s) for s in batch])
    gen = torch.Generator(device=device).manual_seed(seed)
    # The true vehicle and world; the policy keeps what it was told (evaluation/perturb.py). The
    # default perturbation changes nothing: the nominal plant, still air, the configured camera.
    p = perturbation or Perturbation()
    task = TrackingTask(p.task_config(cfg), target=target, generator=gen, device=device, plant=p.plant(),
                        wind=p.wind(), believed_camera=cfg.camera,
                        simulator=None if sim is None else lambda quad: RotorPyQuadrotor(quad, sim))  # fmt: skip
    dist = torch.tensor([s.distance_m for s in batch], dtype=task.dtype)
    persp = torch.tensor([s.perspective_deg for s in batch], dtype=task.dtype)
    tilt = torch.tensor([s.start_tilt_deg for s in batch], dtype=task.dtype)
    # Each run's noise stream is keyed by (seed, run): identical alone or in any batch, and for
    # every policy evaluated on the same runs.
    keys = torch.tensor([key_of("eval", seed, s) for s in batch], dtype=torch.long)
    state, obs = task.reset_at(persp, dist, tilt_deg=tilt if bool((tilt > 0).any()) else None, noise_key=keys)
    return task, state, obs


class _Recorder:
    """Collects the per-step series of :class:`EvalResult`. A terminated run ended at its
    terminal state: its drone record (and e_d) stays there, and its image errors count as the
    worst (|e| = 1) and lost from then on. (The simulator keeps stepping it, which would add e.g.
    a free fall through the floor.)"""

    def __init__(self, num_runs: int, device: torch.device) -> None:
        self.dead = torch.zeros(num_runs, dtype=torch.bool, device=device)
        self.frozen: tuple[Tensor, Tensor, Tensor, Tensor] | None = None
        self.series: dict[str, list[Tensor]] = {
            f.name: [] for f in dataclasses.fields(EvalResult) if f.name not in ("specs", "dt_s", "perception")
        }

    def add(self, task: TrackingTask, res: StepResult, action: Tensor) -> None:
        state, was_dead = res.state, self.dead
        self.dead = dead = was_dead | res.terminated
        e_h, e_v, e_d, lost = task.metrics(state)
        worst = torch.ones_like(e_h)
        tgt = task.target_state(state.time_s)
        q = state.quad
        frozen = self.frozen or (q.pos_w, q.vel_w, q.quat_wxyz, e_d)
        keep = was_dead.unsqueeze(-1)
        self.frozen = pos_w, vel_w, quat_wxyz, e_d = (
            torch.where(keep, frozen[0], q.pos_w),
            torch.where(keep, frozen[1], q.vel_w),
            torch.where(keep, frozen[2], q.quat_wxyz),
            torch.where(was_dead, frozen[3], e_d),
        )
        rec = self.series
        rec["e_h"].append(torch.where(dead, worst * e_h.sign().where(e_h != 0, worst), e_h))
        rec["e_v"].append(torch.where(dead, worst * e_v.sign().where(e_v != 0, worst), e_v))
        rec["e_d"].append(e_d)
        rec["lost"].append(lost | dead)
        rec["drone_pos_w"].append(pos_w)
        rec["drone_vel_w"].append(vel_w)
        rec["drone_quat_wxyz"].append(quat_wxyz)
        rec["target_pos_w"].append(tgt.pos_w)
        rec["target_vel_w"].append(tgt.vel_w)
        rec["target_cam"].append(target_in_camera(task.cfg.camera, pos_w, quat_wxyz, tgt.pos_w))
        rec["actions"].append(action)
        rec["curvature_inv_m"].append(task.target.curvature(state.time_s))
        rec["desired_distance_m"].append(state.distance_m)

    def arrays(self, num_runs: int) -> dict[str, np.ndarray]:
        """(runs, T, ...) numpy series of the first ``num_runs`` runs (float64; ``lost`` bool)."""
        return _stacked(self.series, num_runs)


class _PerceptionRecorder:
    """The perception series: delivered detections, the estimate and its uncertainty."""

    def __init__(self) -> None:
        self.series: dict[str, list[Tensor]] = {
            k: []
            for k in (
                "detected", "detection_pos_w", "est_target_pos_w", "est_target_vel_w", "est_pos_std_m",
                "since_detection_s",
            )
        }  # fmt: skip

    def add(self, seen: Perceived, since_detection_s: Tensor) -> None:
        rec = self.series
        rec["detected"].append(seen.detection.valid)
        rec["detection_pos_w"].append(seen.detection_pos_w)  # the frame's exposure: latency_steps earlier
        rec["est_target_pos_w"].append(seen.tgt_pos_w)
        rec["est_target_vel_w"].append(seen.tgt_vel_w)
        rec["est_pos_std_m"].append(torch.diagonal(seen.tgt_cov[:, :3, :3], dim1=-2, dim2=-1).sum(-1).sqrt())
        rec["since_detection_s"].append(since_detection_s)

    def arrays(self, num_runs: int) -> dict[str, np.ndarray]:
        """(runs, T, ...) numpy series of the first ``num_runs`` runs (float64; ``detected`` bool)."""
        return _stacked(self.series, num_runs)


def _stacked(series: dict[str, list[Tensor]], num_runs: int) -> dict[str, np.ndarray]:
    """Per-step lists of (B, ...) tensors -> (runs, T, ...) numpy arrays of the first ``num_runs``
    runs; boolean series stay boolean, the others become float64."""
    out = {}
    for k, v in series.items():
        x = torch.stack(v, dim=1)[:num_runs]
        out[k] = (x if x.dtype == torch.bool else x.double()).cpu().numpy()
    return out


def evaluate(
    policy: Policy,
    specs: list[RunSpec],
    task_cfg: TaskConfig | None = None,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = False,
    perception: PerceptionConfig | None = None,
    sim: RotorPyConfig | None = None,
    perturbation: Perturbation | None = None,
) -> EvalResult:
    """Run ``policy`` on every spec in one batch and return the time series.

    Starts are the specs' (deterministic); observation noise comes from one counter-based stream
    per run keyed by (``seed``, spec), so a run's result is the same alone or in any batch, and
    different policies evaluated on the same specs and seed see identical conditions.
    ``perception``: a realistic sensor and estimator between the simulator and the policy (module
    docstring); None or kind "ideal": the privileged observation. The sensor draws from the same
    per-run streams, so this too is the same alone or in any batch.
    ``sim``: None for our simulator, else the runs fly in RotorPy (dynamics/rotorpy_sim.py), a
    per-run numpy loop; its batch is not padded (its runs agree alone and batched to round-off).
    ``perturbation``: the simulated vehicle and world differ from the task configuration
    (evaluation/perturb.py; our simulator only).
    """
    if not specs:
        raise ConfigError("no evaluation runs given")
    base = task_cfg or TaskConfig()
    durations = {s.duration_s for s in specs}
    if len(durations) != 1:
        raise ConfigError("all runs of one evaluation batch need the same duration")
    # Elementwise kernels run a vectorised body and a scalar tail whose transcendental functions
    # round differently, and which elements fall in the tail depends on the batch size. For a
    # policy that asks for it (``batch_block``: learned policies, 32 runs) the batch is
    # padded to whole blocks (copies of the first run, dropped at the end): every element takes the
    # vectorised path and a run's result is bit-identical alone or in any batch. The baselines do
    # not pad (the planner's cost and statistics grow with the batch); their runs agree alone and
    # batched to float round-off.
    block = policy.batch_block if sim is None else 1  # RotorPy: padded runs would cost seconds
    batch = specs + [specs[0]] * (-len(specs) % block)
    steps = round(specs[0].duration_s / base.sim.ctrl_dt_s)
    # With ``sim`` the same task (targets, metrics, termination) around the other simulator.
    task, state, obs = _eval_task(policy, batch, base, steps, seed, device, perturbation, perception, sim)
    desired = _desired_distances(batch, steps, task.dt_s).to(task.device, task.dtype)  # (T, B)
    prec = _PerceptionRecorder() if task.perception is not None else None
    policy.reset(task, state)
    rec = _Recorder(len(batch), task.device)
    bar = Progress(f"eval {policy.name} ({len(specs)} runs)", steps) if progress else None
    with torch.no_grad():
        for k in range(steps):
            # A scheduled change (at t = 0 too: a step from the start distance) is in force from
            # its step and observed at the next, as a change of d in flight would be.
            if not torch.equal(desired[k], desired[k - 1] if k else state.distance_m):
                state = state._replace(distance_m=desired[k])
            action = policy.act(task, state, obs)
            res = task.step(state, action, auto_reset=False)
            state, obs = res.state, res.obs
            if prec is not None and res.perceived is not None and state.perception is not None:
                prec.add(res.perceived, state.perception.kalman.since_detection_steps * task.dt_s)
            rec.add(task, res, action)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    perception_series = prec.arrays(len(specs)) if prec is not None else None
    return EvalResult(specs=specs, dt_s=task.dt_s, **rec.arrays(len(specs)), perception=perception_series)
