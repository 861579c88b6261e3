"""The sweep's own wiring, in this process and fast (the end-to-end sweep of tests/test_sweep.py
trains in a spawned pool, which mutation testing cannot see): the grid and its trials, the reuse
check's message, the progress lines, the local engine (in process and as a pool), what
``run_sweep`` hands each trial and writes, and one real tiny sweep with ``jobs=1``."""

from __future__ import annotations

import json
import multiprocessing
import types
from concurrent.futures import Future
from pathlib import Path

import pytest
import yaml

import stabletracker.algorithms.shac.run as shac_run
from stabletracker import sweep
from stabletracker.errors import ConfigError
from stabletracker.evaluation.bar import check_bar
from stabletracker.report.model_card import sweep_table
from stabletracker.sweep import Trial, _announce, _flat, _map_local, check_reuse, expand_grid, run_sweep, trials_for

TAIL = "; choose another --out, or remove the trial's folder to train it anew"


# ----------------------------------------------------------------------------- grid and trials


def test_a_grid_value_may_hold_an_equals_sign_and_the_key_is_what_precedes_the_first() -> None:
    # "KEY=V1,V2": the key ends at the first '=' (as in key=value overrides), not the last.
    assert expand_grid(["task.airframe=a=b.yaml,c"]) == [{"task.airframe": "a=b.yaml"}, {"task.airframe": "c"}]


@pytest.mark.parametrize("item", ["=8,16", "horizon=", "="])
def test_a_grid_item_without_a_key_or_without_values_is_refused(item: str) -> None:
    with pytest.raises(ConfigError) as info:
        expand_grid([item])
    assert str(info.value) == f"--grid: '{item}' is not KEY=V1,V2,..."


def test_trials_run_every_seed_at_each_grid_point_in_turn() -> None:
    points = [{"horizon": "8"}, {"horizon": "16"}]
    assert trials_for([0, 1], points) == [Trial(0, {"horizon": "8"}), Trial(1, {"horizon": "8"}),
                                          Trial(0, {"horizon": "16"}), Trial(1, {"horizon": "16"})]  # fmt: skip
    names = ["s0_horizon8", "s1_horizon8", "s0_horizon16", "s1_horizon16"]
    assert [t.name for t in trials_for([0, 1], points)] == names


def test_nested_overrides_flatten_to_dotted_keys() -> None:
    tree = {"total_steps": 64, "task": {"num_scenes": 2, "paths": {"speed_mps": 1.5}}, "actor_hidden": [16, 16]}
    flat = {"total_steps": 64, "task.num_scenes": 2, "task.paths.speed_mps": 1.5, "actor_hidden": [16, 16]}
    assert _flat(tree) == flat
    assert _flat({}) == {}


# ----------------------------------------------------------------------------- reuse check


def _recorded(monkeypatch, folder: Path, overrides: dict, seed: int) -> list[Path]:
    """``folder`` holds a finished run (summary.json) trained with the tiny preset plus
    ``overrides`` under ``seed``: what ``resumed`` would read from its config.yaml."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text("{}")
    asked: list[Path] = []

    def resumed(run_dir: Path, overrides_now=None):
        asked.append(run_dir)
        return shac_run.resolve_config("tiny", overrides), seed, "stabletracker train ..."

    monkeypatch.setattr(shac_run, "resumed", resumed)
    return asked


def test_a_trial_folder_that_does_not_exist_yet_is_nothing_to_check(tmp_path: Path) -> None:
    assert check_reuse(Trial(0), "tiny", {}, tmp_path / "s0") is None
    assert not (tmp_path / "s0").exists()


def test_a_trial_trained_under_another_seed_is_refused_naming_both_seeds(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "s0"
    asked = _recorded(monkeypatch, run, {"total_steps": 32}, seed=5)  # total_steps: a budget key, may differ
    with pytest.raises(ConfigError) as info:
        check_reuse(Trial(0), "tiny", {"total_steps": 64}, run)
    assert str(info.value) == f"sweep trial s0 ({run}) was trained with another config: seed (5 there, 0 now)" + TAIL
    assert asked == [run]


def test_three_differing_keys_are_all_named(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "s0"
    _recorded(monkeypatch, run, {"actor_lr": 0.01, "horizon": 16, "task": {"num_scenes": 3}}, seed=0)
    with pytest.raises(ConfigError) as info:
        check_reuse(Trial(0), "tiny", {}, run)
    assert str(info.value) == (
        f"sweep trial s0 ({run}) was trained with another config: actor_lr (0.01 there, "
        "0.0005 now), horizon (16 there, 8 now), task.num_scenes (3 there, 2 now)" + TAIL
    )


def test_a_fourth_differing_key_is_counted_not_shown(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "s0"
    _recorded(monkeypatch, run, {"actor_lr": 0.01, "critic_lr": 0.002, "horizon": 16, "task": {"num_scenes": 3}}, 0)
    with pytest.raises(ConfigError) as info:
        check_reuse(Trial(0), "tiny", {}, run)
    assert str(info.value) == (f"sweep trial s0 ({run}) was trained with another config: actor_lr (0.01 there, "
                               "0.0005 now), critic_lr (0.002 there, 0.0005 now), horizon (16 there, 8 now) and 1 more"
                               + TAIL)  # fmt: skip


# ----------------------------------------------------------------------------- progress lines


def test_each_finished_trial_is_one_progress_line_on_stderr(capsys) -> None:
    row = {"run": "/runs/sweep/s3_horizon8", "pass": True, "wall_time_s": 12.4}
    assert _announce(row, 2, 5) is row
    assert _announce({"run": "/runs/sweep/s4", "pass": False, "wall_time_s": 0.6}, 3, 5)["pass"] is False
    out, err = capsys.readouterr()
    assert out == ""
    assert err == ("[sweep 2/5] s3_horizon8: bar PASS (12 s of recipe: training and any trim)\n"
                   "[sweep 3/5] s4: bar FAIL (1 s of recipe: training and any trim)\n")  # fmt: skip


# ----------------------------------------------------------------------------- local engine


def _row_of(trial: Trial, out: str, *rest) -> dict:
    return {"run": f"{out}/{trial.name}", "pass": trial.seed == 0, "wall_time_s": float(trial.seed + 1), "rest": rest}


class _Pool:
    """Stands in for ProcessPoolExecutor: records how it was made and runs each task at submit."""

    made: list[dict] = []

    def __init__(self, max_workers=None, mp_context=None) -> None:
        _Pool.made.append({"max_workers": max_workers, "mp_context": mp_context})

    def __enter__(self) -> _Pool:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def submit(self, fn, *args) -> Future:
        future: Future = Future()
        future.set_result(fn(*args))
        return future


def test_one_job_runs_the_trials_here_in_order_without_a_pool(monkeypatch, capsys) -> None:
    import concurrent.futures

    _Pool.made = []
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _Pool)
    calls: list[tuple] = []

    def trial_fn(trial: Trial, *args) -> dict:
        calls.append((trial, *args))
        return _row_of(trial, *args)

    rows = _map_local(trial_fn, [Trial(0), Trial(1)], 1, ("/out", 7))
    assert calls == [(Trial(0), "/out", 7), (Trial(1), "/out", 7)] and _Pool.made == []
    assert rows == [_row_of(Trial(0), "/out", 7), _row_of(Trial(1), "/out", 7)]
    assert capsys.readouterr().err.splitlines() == [
        "[sweep 1/2] s0: bar PASS (1 s of recipe: training and any trim)",
        "[sweep 2/2] s1: bar FAIL (2 s of recipe: training and any trim)",
    ]


def test_two_jobs_hand_every_trial_to_a_spawn_pool_of_two(monkeypatch, capsys) -> None:
    import concurrent.futures

    _Pool.made = []
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _Pool)
    trials = [Trial(0), Trial(1), Trial(2)]
    rows = _map_local(_row_of, trials, 2, ("/out", 7))
    assert _Pool.made == [{"max_workers": 2, "mp_context": multiprocessing.get_context("spawn")}]
    assert sorted(rows, key=lambda r: r["run"]) == [_row_of(t, "/out", 7) for t in trials]
    lines = capsys.readouterr().err.splitlines()
    assert [line.split("]")[0] for line in lines] == ["[sweep 1/3", "[sweep 2/3", "[sweep 3/3"]  # in finishing order
    assert sorted(line.split("] ")[1].split(":")[0] for line in lines) == ["s0", "s1", "s2"]


# ----------------------------------------------------------------------------- run_sweep wiring


def _fake_trials(monkeypatch) -> list[tuple]:
    """run_trial replaced by a recorder (the trial's row from its seed); the ray engine must not run."""
    calls: list[tuple] = []

    def run_trial(trial: Trial, preset, base, out_dir, threads, snapshots, command, bar_duration_s) -> dict:
        calls.append((trial, preset, base, out_dir, threads, snapshots, command, bar_duration_s))
        return {"run": str(Path(out_dir) / trial.name), "pass": trial.seed == 0, "wall_time_s": float(trial.seed + 1),
                "checks": {}}  # fmt: skip

    def no_ray(*args):
        raise AssertionError("the local engine ran Ray")

    monkeypatch.setattr(sweep, "run_trial", run_trial)
    monkeypatch.setattr(sweep, "_map_ray", no_ray)
    clock = iter([100.0, 102.5])
    monkeypatch.setattr(sweep, "time", types.SimpleNamespace(perf_counter=lambda: next(clock)))
    return calls


def test_the_defaults_train_each_trial_here_and_write_the_sweep_files(tmp_path: Path, monkeypatch, capsys) -> None:
    calls = _fake_trials(monkeypatch)
    out = tmp_path / "not" / "yet" / "sweep"  # its parents are made too
    doc = run_sweep("tiny", [0, 1], out, {"total_steps": 32}, grid=["horizon=8,16"])
    names = ["s0_horizon8", "s1_horizon8", "s0_horizon16", "s1_horizon16"]
    trials = trials_for([0, 1], [{"horizon": "8"}, {"horizon": "16"}])
    assert calls == [(t, "tiny", {"total_steps": 32}, str(out), 1, False, "stabletracker sweep", None) for t in trials]
    rows = [{"run": str(out / n), "pass": n.startswith("s0"), "wall_time_s": 1.0 if n.startswith("s0") else 2.0,
             "checks": {}} for n in names]  # fmt: skip
    assert doc == {"command": "stabletracker sweep", "preset": "tiny", "overrides": {"total_steps": 32},
                   "engine": "local", "jobs": 1, "threads": 1, "bar_duration_s": 30.0, "wall_time_s": 2.5,
                   "trials": rows, "passed": 2, "median_wall_time_s": 1.5}  # fmt: skip
    assert json.loads((out / "sweep.json").read_text()) == doc
    assert (out / "SWEEP.md").read_text() == sweep_table(doc)
    assert sorted(p.name for p in out.iterdir()) == ["SWEEP.md", "sweep.json"]
    first = capsys.readouterr().err.splitlines()[0]
    assert first == "[sweep 1/4] s0_horizon8: bar PASS (1 s of recipe: training and any trim)"


def test_given_settings_reach_every_trial_and_the_doc(tmp_path: Path, monkeypatch) -> None:
    calls = _fake_trials(monkeypatch)
    out = tmp_path / "sweep"
    out.mkdir()  # an output folder that exists already (a second sweep into it) is fine
    doc = run_sweep("tiny", [2], out, None, jobs=1, threads=3, snapshots=True, command="cmd", bar_duration_s=0.6)
    assert calls == [(Trial(2), "tiny", {}, str(out), 3, True, "cmd", 0.6)]
    assert (doc["command"], doc["overrides"], doc["threads"], doc["bar_duration_s"]) == ("cmd", {}, 3, 0.6)
    assert doc["passed"] == 0
    assert json.loads((out / "sweep.json").read_text())["trials"] == doc["trials"]


def test_the_ray_engine_gets_the_trials_and_its_rows_come_back_in_trial_order(tmp_path: Path, monkeypatch) -> None:
    calls = _fake_trials(monkeypatch)
    handed: list[tuple] = []

    def map_ray(fn, trials, threads, address, args) -> list[dict]:
        handed.append((fn, trials, threads, address, args))
        return [fn(t, *args) for t in reversed(trials)]  # finishing in another order than submitted

    monkeypatch.setattr(sweep, "_map_ray", map_ray)
    out = tmp_path / "sweep"
    doc = run_sweep("tiny", [0, 1, 2], out, {}, jobs=4, threads=2, engine="ray", address="auto", bar_duration_s=0.6)
    assert len(handed) == 1 and handed[0][0] is sweep.run_trial
    assert handed[0][1:] == ([Trial(0), Trial(1), Trial(2)], 2, "auto", ("tiny", {}, str(out), 2, False,
                                                                          "stabletracker sweep", 0.6))  # fmt: skip
    assert [Path(r["run"]).name for r in doc["trials"]] == ["s0", "s1", "s2"] and len(calls) == 3
    assert (doc["engine"], doc["jobs"], doc["passed"], doc["median_wall_time_s"]) == ("ray", 4, 1, 2.0)


def test_an_unknown_engine_is_a_one_line_error_naming_the_engines(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        run_sweep("tiny", [0], tmp_path / "s", engine="slurm")
    assert str(info.value) == "unknown engine 'slurm' (available: local, ray)"


def test_a_bad_grid_point_stops_the_sweep_before_any_trial(tmp_path: Path, monkeypatch) -> None:
    calls = _fake_trials(monkeypatch)
    with pytest.raises(ConfigError, match="^horizon and total_steps must be >= 1$"):
        run_sweep("tiny", [0], tmp_path / "s", grid=["horizon=8,0"])  # the second point is invalid
    assert calls == [] and not (tmp_path / "s").exists()


# ----------------------------------------------------------------------------- one real sweep


def test_a_real_tiny_sweep_in_this_process_trains_checks_and_records(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sweep"
    doc = run_sweep("tiny", [0], out, {"total_steps": 32}, jobs=1, threads=1, snapshots=True, bar_duration_s=0.52)
    run = out / "s0"
    (row,) = doc["trials"]
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["seed"] == 0 and cfg["total_steps"] == 32
    train = f"stabletracker train --preset tiny --seed 0 --out {run} total_steps=32"
    assert cfg["command"] == f"{train} [in: stabletracker sweep]"  # the train command it equals, and where it ran
    bar = json.loads((run / "bar.json").read_text())
    assert len(bar["runs"]) == 168 and {r["duration_s"] for r in bar["runs"]} == {0.52}
    assert bar == {**row, "runs": bar["runs"]}
    assert row["checks"] == check_bar(bar["runs"], centring=True)["checks"]
    assert "centred: slow (<=1.5 m/s) mean |e_V|" in row["checks"]  # the centring check is part of the bar
    assert row["pass"] == all(c["pass"] for c in row["checks"].values())
    summary = json.loads((run / "summary.json").read_text())
    assert (row["seed"], row["grid"], row["run"], row["agent_steps"], row["threads"]) == (0, {}, str(run), 32, 1)
    assert row["wall_time_s"] == summary["wall_time_s"]
    (snap,) = row["snapshots"]
    assert (snap["snapshot"], snap["agent_steps"], snap["pass"]) == ("policy_0000000032.pt", 32, row["pass"])
    assert row["first_pass"] == (snap if row["pass"] else None)
    assert json.loads((out / "sweep.json").read_text()) == doc and doc["bar_duration_s"] == 0.52
    verdict = "PASS" if row["pass"] else "FAIL"
    assert f"[sweep 1/1] s0: bar {verdict} (" in capsys.readouterr().err
