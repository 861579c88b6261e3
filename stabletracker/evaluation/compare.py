"""Evaluate several policies on the same runs: identical targets, starts and noise for each.

Every policy runs the whole list of runs as one batch with the same seed (see
:func:`stabletracker.evaluation.rollout.evaluate`). The result document is the ``eval.json`` of
:mod:`stabletracker.evaluation.output`.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from stabletracker.config import check_unique_keys
from stabletracker.dynamics import Airframe
from stabletracker.dynamics.rotorpy_sim import parse_sim
from stabletracker.errors import ConfigError
from stabletracker.evaluation.output import EvalResult, aggregate, camera_block, save_evaluation
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.evaluation.policies import labels_for, load_policy, task_config_for
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.evaluation.suites import suite_sensor
from stabletracker.task.perception import PerceptionConfig


def evaluate_policies(
    names: list[str],
    specs: list[RunSpec],
    suite: str = "custom",
    seed: int = 0,
    out_dir: Path | None = None,
    progress: bool = False,
    allow_airframe_change: bool = False,
    sensor: str | None = None,
    sim: str | None = None,
    perturb: list[str] | Perturbation | None = None,
    workers: int = 1,
    airframe: str | None = None,
) -> dict[str, Any]:
    """Evaluate every policy in ``names`` on ``specs``; write ``out_dir`` if given; return the doc.
    ``allow_airframe_change``: fly a policy whose airframe file changed since training (a warning
    instead of an error). ``sensor``: "ideal", or "realistic[,key=value...]" for the camera
    detector and estimators (:meth:`PerceptionConfig.from_spec`), recorded in the doc; None: the
    suite's own (``suites.SUITE_SENSORS``: realistic for "perception", else ideal), so every command
    that runs a suite runs it the same way. ``sim``: None or "ours" for our simulator, else
    "rotorpy[,aero=on|off][,rates=ours|rotorpy]" (:func:`~stabletracker.dynamics.rotorpy_sim.parse_sim`),
    recorded in the doc only then (as its full spec). ``perturb``: a :class:`Perturbation` or its
    ``key=value`` items (``eval --perturb``): the simulated vehicle and world differ from what the
    policies were told (evaluation/perturb.py); recorded in the doc as the changed keys; our
    simulator only. ``workers``: with ``sim`` RotorPy, its runs are split over this many processes
    (RotorPy flies one vehicle at a time in numpy; our simulator batches all runs and ignores it).
    ``airframe``: fly every run on this airframe (a built-in name or YAML path) instead of the one
    the policies were trained on, with its own flight controller (CTBR thrust map and rate limits,
    as PX4 set up for that vehicle would have); recorded in the doc. None: the policies' own.

    All policies are loaded (and checked for a compatible task) before any simulation starts, so a
    bad name fails in a second, not after an hour of evaluation.
    """
    if not names:
        raise ConfigError("no policy given")
    sensor = sensor or suite_sensor(suite)
    # KIND,key=value,...: their parsers (task/perception.py, dynamics/rotorpy_sim.py) would keep the last
    for flag, spec in (("--sensor", sensor), ("--sim", sim)):
        check_unique_keys((spec or "").split(",")[1:], flag)
    perception = PerceptionConfig.from_spec(sensor)  # a bad spec fails before any loading
    sim_cfg = parse_sim(sim)
    perturbation = perturb if isinstance(perturb, Perturbation) else Perturbation.from_items(perturb)
    if sim_cfg is not None and perturbation.changes():
        raise ConfigError("--perturb changes our simulator's vehicle and world; it cannot go with --sim rotorpy")
    policies = [load_policy(n, allow_airframe_change) for n in names]
    labels = labels_for(names, policies)
    task_cfg = task_config_for(names, policies)
    if airframe is not None:
        Airframe.builtin(airframe)  # an unknown name or a bad file: a one-line error before any run
        task_cfg = dataclasses.replace(task_cfg, airframe=airframe)
    doc: dict[str, Any] = {
        "suite": suite,
        "seed": seed,
        "dt_s": task_cfg.sim.ctrl_dt_s,
        "duration_s": specs[0].duration_s if specs else 0.0,
        "camera": camera_block(task_cfg.camera),
        "sensor": sensor,
        **({"sim": sim_cfg.spec} if sim_cfg is not None else {}),
        "perturbation": perturbation.changes(),
        **({"airframe": airframe} if airframe is not None else {}),
        "policies": [],
    }
    results: dict[str, EvalResult] = {}
    for name, label, policy in zip(names, labels, policies, strict=True):
        t0 = time.perf_counter()
        # RotorPy's runs over processes; the planner's statistics live in its one object: one process.
        spread = sim_cfg is not None and workers > 1 and len(specs) > 1 and not hasattr(policy, "stats")
        if spread:
            result = _evaluate_in_processes(name, allow_airframe_change, specs, task_cfg, seed, perception, sim_cfg,
                                            workers)  # fmt: skip
        else:
            result = evaluate(policy, specs, task_cfg=task_cfg, seed=seed, progress=progress, perception=perception,
                              sim=sim_cfg, perturbation=perturbation)  # fmt: skip
        runs = result.summary()
        entry: dict[str, Any] = {
            "label": label,
            "policy": getattr(policy, "name", name),
            "source": name,
            "suite": suite,
            "series": f"{label}.npz",
            "wall_time_s": time.perf_counter() - t0,
            "runs": runs,
            "aggregate": aggregate(runs),
        }
        if hasattr(policy, "stats"):  # the planner's replanning latency and failures
            entry["planner_stats"] = policy.stats()
        if sim_cfg is not None:
            entry["workers"] = min(workers, len(specs)) if spread else 1
        doc["policies"].append(entry)
        results[label] = result
        if progress:
            print(f"  {label}: {len(specs)} runs in {entry['wall_time_s']:.1f} s", file=sys.stderr)
    if out_dir is not None:
        save_evaluation(Path(out_dir), doc, results)
    return doc


def _evaluate_chunk(name: str, allow_airframe_change: bool, specs: list[RunSpec], task_cfg, seed: int,
                    perception: PerceptionConfig, sim_cfg) -> EvalResult:  # fmt: skip
    """One worker's share of a RotorPy evaluation (a spawned process: it loads the policy itself)."""
    import torch

    torch.set_num_threads(1)  # one core per worker: the workers are the parallelism
    return evaluate(load_policy(name, allow_airframe_change), specs, task_cfg=task_cfg, seed=seed,
                    perception=perception, sim=sim_cfg)  # fmt: skip


def _evaluate_in_processes(name: str, allow_airframe_change: bool, specs: list[RunSpec], task_cfg, seed: int,
                           perception: PerceptionConfig, sim_cfg, workers: int) -> EvalResult:  # fmt: skip
    """The runs split into ``workers`` contiguous chunks, one process each, joined in order. Each
    run's noise is keyed by (seed, its spec) and RotorPy's runs are not padded, so the result is
    the one-process result to float round-off (tests/evaluation/test_sim_eval.py)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    k = min(workers, len(specs))
    size = -(-len(specs) // k)
    chunks = [specs[i : i + size] for i in range(0, len(specs), size)]
    with ProcessPoolExecutor(max_workers=len(chunks), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_evaluate_chunk, name, allow_airframe_change, c, task_cfg, seed, perception, sim_cfg)
                   for c in chunks]  # fmt: skip
        return EvalResult.concatenate([f.result() for f in futures])
