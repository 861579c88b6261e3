"""Seed sweeps: one SHAC recipe under several seeds (and optional override grids), each final
policy checked against the acceptance bar, and the per-seed table.

``stabletracker sweep --preset quick --seeds 0-9 --out runs/sweep`` trains every (seed, grid
point) with :func:`~stabletracker.algorithms.shac.run.train_shac` (exactly what ``stabletracker
train`` runs), evaluates the final policy on the ``bar`` suite (the unseen shapes 8, B, D at 1.5,
3 and 4.5 m; it is a measurement, nothing is chosen on it) and writes ``sweep.json`` and
``SWEEP.md``. With ``--snapshots`` every snapshot is checked too, in training order, and the
first that passes is recorded (agent-steps and wall time): what ``benchmarks/time_to_bar.py``
reports. A recipe that trims (``trim=true``, the quick preset) trims its final policy as ``train``
does, and each snapshot is checked as the recipe would ship it, trimmed (``snapshots_trimmed/``),
with the trim's seconds in its wall time. A trial whose folder already holds a finished run is
not trained again, one with a checkpoint is resumed, so an interrupted sweep continues where it
stopped.

Engines (neither is ours; we only hand them trials):
* ``local``: the standard library's process pool, ``--jobs`` trainings at once with
  ``--threads`` torch threads each (``--jobs 1`` runs in this process);
* ``ray``: Ray tasks (``pip install 'stabletracker[sweep]'``), each reserving ``--threads`` CPUs,
  on the cluster at ``--address`` (``auto`` inside a Ray job) or on a local Ray instance. The
  output folder must be on storage every node sees.
"""

from __future__ import annotations

import itertools
import json
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stabletracker.config import apply_overrides, check_unique_keys
from stabletracker.errors import ConfigError
from stabletracker.evaluation.output import results_json
from stabletracker.report.model_card import sweep_table
from stabletracker.training import check_seed

ENGINES = ("local", "ray")
RAY_MAX_RETRIES = 1  # restarts of a trial whose worker or node died (not of one that raised)


@dataclass(frozen=True)
class Trial:
    """One training of the sweep: a seed and one point of the override grid."""

    seed: int
    grid: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        point = "_".join(f"{k.split('.')[-1]}{v}" for k, v in self.grid.items())
        return f"s{self.seed}" + (f"_{point}" if point else "")


# More trainings than this in one sweep is a slip of the keyboard (0-10000 for 0-100), not a plan.
MAX_SEEDS = 1000


def parse_seeds(text: str) -> list[int]:
    """``0-9``, ``0,3,5`` or ``0-2,7`` -> the sorted seeds. One-line ConfigErrors, naming the part:
    not a seed, a seed outside 0..:data:`stabletracker.training.MAX_SEED`, a descending range, a seed given twice, more
    than :data:`MAX_SEEDS` seeds."""
    ranges: list[tuple[int, int]] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi if sep else lo)
        except ValueError:
            raise ConfigError(f"--seeds: '{part}' (of '{text}') is not a seed or a range like 0-9") from None
        for seed in (first, last):
            check_seed(seed, f"--seeds: seed {seed} (in '{part}')")
        if last < first:
            raise ConfigError(f"--seeds: '{part}' is a descending range (write {last}-{first})")
        ranges.append((first, last))
    count = sum(last - first + 1 for first, last in ranges)  # before any list is made: 0-2**62 must not fill memory
    if count > MAX_SEEDS:
        raise ConfigError(f"--seeds: '{text}' names {count} seeds; at most {MAX_SEEDS} in one sweep")
    seeds = sorted(seed for first, last in ranges for seed in range(first, last + 1))
    twice = next((a for a, b in itertools.pairwise(seeds) if a == b), None)
    if twice is not None:
        raise ConfigError(f"--seeds: seed {twice} is given twice in '{text}'")
    return seeds


def expand_grid(items: list[str]) -> list[dict[str, Any]]:
    """``["actor_lr=1e-3,5e-4", "horizon=32,64"]`` -> the cartesian product as override dicts
    (flat dotted keys, values parsed like key=value overrides)."""
    check_unique_keys(items, "--grid")  # two axes of one key would collapse into the last
    axes = []
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not key or not values:
            raise ConfigError(f"--grid: '{item}' is not KEY=V1,V2,...")
        axes.append([(key, v) for v in values.split(",")])
    return [dict(point) for point in itertools.product(*axes)] if axes else [{}]


def trials_for(seeds: list[int], grid: list[dict[str, Any]]) -> list[Trial]:
    return [Trial(seed, point) for point in grid for seed in seeds]


def _overrides(base: dict[str, Any], point: dict[str, Any]) -> dict[str, Any]:
    return apply_overrides(base, [f"{k}={v}" for k, v in point.items()])


def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def check_reuse(trial: Trial, preset: str, base_overrides: dict[str, Any], run_dir: Path) -> None:
    """A trial folder that holds a run (trained, or interrupted) must record the config this sweep
    would train now, budget keys aside (a resume keeps its own); else a one-line ConfigError
    naming the trial and the differing keys: its row would describe another recipe."""
    from stabletracker.algorithms.run_folder import RESUME_KEYS, RunFolder
    from stabletracker.algorithms.shac.run import resolve_config, resumed
    from stabletracker.config import to_dict

    if RunFolder(run_dir).stage() == "new":
        return
    recorded, seed, _ = resumed(run_dir)
    now, was = _flat(to_dict(resolve_config(preset, _overrides(base_overrides, trial.grid)))), _flat(to_dict(recorded))
    keys = sorted(k for k in now.keys() | was.keys() if k not in RESUME_KEYS and now.get(k) != was.get(k))
    keys += ["seed"] if seed != trial.seed else []
    if keys:
        shown = ", ".join(f"{k} ({was.get(k, seed)!r} there, {now.get(k, trial.seed)!r} now)" for k in keys[:3])
        more = f" and {len(keys) - 3} more" if len(keys) > 3 else ""
        raise ConfigError(f"sweep trial {trial.name} ({run_dir}) was trained with another config: {shown}{more}; "
                          "choose another --out, or remove the trial's folder to train it anew")  # fmt: skip


def bar_of_policy(policy_path: Path, duration_s: float | None = None, seed: int = 0) -> dict[str, Any]:
    """The bar (with the centring check) of one policy file on the ``bar`` suite; ``duration_s``
    cuts every run short (smoke tests only: the bar is defined on 30 s runs)."""
    from stabletracker.evaluation.bar import check_bar
    from stabletracker.evaluation.compare import evaluate_policies
    from stabletracker.evaluation.suites import suite_runs

    specs = suite_runs("bar", duration_s=duration_s)
    doc = evaluate_policies([str(policy_path)], specs, suite="bar", seed=seed)
    runs = doc["policies"][0]["runs"]
    return {"runs": runs, **check_bar(runs, centring=True)}


def run_trial(trial: Trial, preset: str, base_overrides: dict[str, Any], out_dir: str, threads: int,
              snapshots: bool, command: str, bar_duration_s: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Train one trial (or resume / skip it), check its final policy (and snapshots) on the bar;
    returns its row. Runs in a worker process, so it sets the process settings itself."""
    import torch

    from stabletracker.algorithms.common.checkpoint import load_checkpoint
    from stabletracker.algorithms.run_folder import RunFolder
    from stabletracker.algorithms.shac.run import resolve_config, resumed
    from stabletracker.evaluation.select import list_snapshots
    from stabletracker.evaluation.trim import trim_policy
    from stabletracker.runtime import configure_process
    from stabletracker.training import finish_recipe, train_shac_recipe

    configure_process(threads)  # a worker process is an entry point: threads and flush-to-zero
    run_dir = Path(out_dir) / trial.name
    overrides = _overrides(base_overrides, trial.grid)
    stage = RunFolder(run_dir).stage()
    if stage == "trained":  # the trim may not have run yet
        cfg = resumed(run_dir)[0]
        summary = finish_recipe(cfg, run_dir, json.loads((run_dir / "summary.json").read_text()))
    elif stage == "interrupted":
        cfg, seed, first = resumed(run_dir)
        summary = train_shac_recipe(cfg, run_dir, seed, f"{first} [resumed: {command}]", resume=True,
                                    progress=False)  # fmt: skip
    else:
        cfg = resolve_config(preset, overrides)
        # Recorded as the train command it is equal to (what a model card should tell a user).
        items = " ".join(f"{k}={json.dumps(v, separators=(',', ':')) if isinstance(v, list) else v}"
                         for k, v in _flat(overrides).items())  # fmt: skip
        train_cmd = f"stabletracker train --preset {preset} --seed {trial.seed} --out {run_dir} {items}".strip()
        summary = train_shac_recipe(cfg, run_dir, trial.seed, f"{train_cmd} [in: {command}]", progress=False)
    checked: list[dict[str, Any]] = []
    bar = None
    if snapshots:
        for snap in list_snapshots(run_dir):
            meta = load_checkpoint(snap, expect_kind="policy").get("meta", {})
            wall_s = meta.get("wall_time_s")
            if cfg.trim:  # the recipe's candidate at this point is the trimmed snapshot
                trimmed = run_dir / "snapshots_trimmed" / snap.name
                trim_s = trim_policy(snap, trimmed, range_trim=cfg.trim_range)["wall_time_s"]
                snap, wall_s = trimmed, (wall_s + trim_s if wall_s is not None else None)
            check = bar_of_policy(snap, bar_duration_s)
            checked.append({"snapshot": snap.name, "agent_steps": meta.get("global_steps"),
                            "wall_time_s": wall_s, "pass": check["pass"]})  # fmt: skip
            if meta.get("global_steps") == summary["global_steps"]:
                bar = check  # the last snapshot is the final policy: checked once
    if bar is None:
        bar = bar_of_policy(run_dir / "policy.pt", bar_duration_s)
    row: dict[str, Any] = {
        "seed": trial.seed,
        "grid": trial.grid,
        "run": str(run_dir),
        "agent_steps": summary["global_steps"],
        # the whole recipe: training plus the trim where the recipe trims
        "wall_time_s": summary.get("recipe_wall_time_s", summary["wall_time_s"]),
        "threads": torch.get_num_threads(),
        "checks": bar["checks"],
        "pass": bar["pass"],
    }
    if snapshots:
        row["snapshots"] = checked
        row["first_pass"] = next((c for c in checked if c["pass"]), None)
    (run_dir / "bar.json").write_text(results_json({**row, "runs": bar["runs"]}))
    return row


def _map_local(fn: Callable[..., dict], trials: list[Trial], jobs: int, args: tuple) -> list[dict]:
    if jobs <= 1:
        return [_announce(fn(t, *args), i, len(trials)) for i, t in enumerate(trials, 1)]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(fn, t, *args) for t in trials]
        return [_announce(f.result(), i, len(trials)) for i, f in enumerate(as_completed(futures), 1)]


def _map_ray(
    fn: Callable[..., dict], trials: list[Trial], threads: int, address: str | None, args: tuple
) -> list[dict]:
    try:
        import ray
    except ImportError:
        raise ConfigError("--engine ray needs Ray: pip install 'stabletracker[sweep]'") from None
    _check_reachable(address)
    try:
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:  # no cluster at --address
        raise ConfigError(f"--engine ray: cannot reach a Ray cluster at {address or 'a new local instance'} "
                          f"({(str(exc).splitlines() or [type(exc).__name__])[0]})") from None  # fmt: skip
    # A trial lost with its node (a worker crash, a preempted machine) is started again once by
    # Ray (max_retries); it resumes from its last checkpoint in the shared output folder. A trial
    # that raises is reported after the others have finished, never retried: the same error again.
    remote = ray.remote(num_cpus=max(threads, 1), max_retries=RAY_MAX_RETRIES)(fn)
    names = {remote.remote(t, *args): t.name for t in trials}  # each trial's result ref -> its name
    pending, rows, failed = list(names), [], []
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        try:
            rows.append(_announce(ray.get(done[0]), len(rows) + 1, len(trials)))
        except Exception as exc:  # noqa: BLE001 - a trial's own error, reported below by trial
            cause = getattr(exc, "cause", None) or exc  # a RayTaskError wraps the trial's own exception
            failed.append(f"{names[done[0]]}: {type(cause).__name__}: {(str(cause).splitlines() or [''])[0]}")
            print(f"[sweep] {failed[-1]}", file=sys.stderr, flush=True)
    if failed:
        raise ConfigError(f"{len(failed)} of {len(trials)} sweep trials failed ({'; '.join(failed)}); run the same "
                          "command again: finished trials are reused, interrupted ones resume")  # fmt: skip
    return rows


def _check_reachable(address: str | None, timeout_s: float = 5.0) -> None:
    """A one-line error if ``HOST:PORT`` takes no TCP connection (Ray itself retries for minutes);
    None (a local instance) and names Ray resolves itself (``auto``, ``ray://``) pass through."""
    if address is None or address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--address {address}: expected HOST:PORT (e.g. 10.0.0.1:6379), auto, or ray://HOST:PORT")
    import socket

    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ConfigError(f"--engine ray: cannot reach a Ray cluster at {address} ({exc.strerror or exc}); "
                          "start one with `ray start --head` (docs/sweep.md)") from None  # fmt: skip


def _announce(row: dict, done: int, total: int) -> dict:
    print(f"[sweep {done}/{total}] {Path(row['run']).name}: bar {'PASS' if row['pass'] else 'FAIL'} "
          f"({row['wall_time_s']:.0f} s of recipe: training and any trim)", file=sys.stderr, flush=True)  # fmt: skip
    return row


def run_sweep(
    preset: str,
    seeds: list[int],
    out_dir: Path,
    base_overrides: dict[str, Any] | None = None,
    grid: list[str] | None = None,
    jobs: int = 1,
    threads: int = 1,
    engine: str = "local",
    address: str | None = None,
    snapshots: bool = False,
    command: str = "stabletracker sweep",
    bar_duration_s: float | None = None,
) -> dict[str, Any]:
    """Run every trial, write ``sweep.json`` and ``SWEEP.md`` in ``out_dir``; returns the doc."""
    if engine not in ENGINES:
        raise ConfigError(f"unknown engine '{engine}' (available: {', '.join(ENGINES)})")
    from stabletracker.algorithms.shac.run import resolve_config

    base = dict(base_overrides or {})
    points = expand_grid(grid or [])
    for point in points:  # every grid point must be a valid config before anything trains
        resolve_config(preset, _overrides(base, point))
    trials = trials_for(seeds, points)
    for trial in trials:  # a trial trained before is reused only if it is what this sweep trains
        check_reuse(trial, preset, base, out_dir / trial.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    args = (preset, base, str(out_dir), threads, snapshots, command, bar_duration_s)
    t0 = time.perf_counter()
    rows = _map_ray(run_trial, trials, threads, address, args) if engine == "ray" else \
        _map_local(run_trial, trials, jobs, args)  # fmt: skip
    order = {t.name: i for i, t in enumerate(trials)}
    rows.sort(key=lambda r: order[Path(r["run"]).name])
    doc = {
        "command": command, "preset": preset, "overrides": base, "engine": engine, "jobs": jobs,
        "threads": threads, "bar_duration_s": bar_duration_s or 30.0, "wall_time_s": time.perf_counter() - t0,
        "trials": rows, "passed": sum(r["pass"] for r in rows),
        "median_wall_time_s": statistics.median(r["wall_time_s"] for r in rows),
    }  # fmt: skip
    (out_dir / "sweep.json").write_text(results_json(doc))
    (out_dir / "SWEEP.md").write_text(sweep_table(doc))  # the report layer's table, as in model cards
    return doc
