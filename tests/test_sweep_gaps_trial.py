"""One sweep trial in this process (``run_trial``), each stage of its folder: a new trial trains
with the sweep's config and records the train command it equals; a trained one is finished (its
trim) and not trained again; an interrupted one resumes. The training, the trim and the bar are
replaced by recorders here (tests/test_sweep_gaps.py runs one real trial end to end), so every
argument handed to them and every use of what they return is checked with hand values. Also
``bar_of_policy``'s calls into the evaluation layer."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import stabletracker.algorithms.shac.run as shac_run
import stabletracker.evaluation.bar as bar_module
import stabletracker.evaluation.compare as compare
import stabletracker.evaluation.suites as suites
import stabletracker.evaluation.trim as trim_module
import stabletracker.training as training
from stabletracker import sweep
from stabletracker.algorithms.common.checkpoint import save_atomic
from stabletracker.errors import StableTrackerError
from stabletracker.sweep import Trial, bar_of_policy, run_trial

SNAP32, SNAP64 = "policy_0000000032.pt", "policy_0000000064.pt"


class Recorder:
    """The stand-ins for the expensive calls; each records its arguments."""

    def __init__(self, monkeypatch, summary: dict | None = None, resumed: tuple | None = None) -> None:
        self.trained: list[dict] = []
        self.finished: list[tuple] = []
        self.resumed: list[Path] = []
        self.trims: list[tuple] = []
        self.bars: list[tuple] = []
        self.summary, self.resumed_as = summary, resumed
        monkeypatch.setattr(training, "train_shac_recipe", self.train)
        monkeypatch.setattr(training, "finish_recipe", self.finish)
        monkeypatch.setattr(shac_run, "resumed", self.resume)
        monkeypatch.setattr(trim_module, "trim_policy", self.trim)
        monkeypatch.setattr(sweep, "bar_of_policy", self.bar)

    def train(self, cfg, run_dir, seed, command, device="cpu", resume=False, progress=True) -> dict:
        self.trained.append({"cfg": cfg, "run_dir": run_dir, "seed": seed, "command": command, "device": device,
                             "resume": resume, "progress": progress})  # fmt: skip
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        return dict(self.summary)

    def finish(self, cfg, run_dir, summary, progress=False) -> dict:
        self.finished.append((cfg, run_dir, summary, progress))
        return {**summary, "recipe_wall_time_s": 2.75}

    def resume(self, run_dir, overrides=None) -> tuple:
        self.resumed.append(run_dir)
        return self.resumed_as

    def trim(self, src, dst, seed=0, range_trim=False) -> dict:
        self.trims.append((src, dst, seed, range_trim))
        return {"wall_time_s": 0.25}

    def bar(self, policy_path, duration_s=None, seed=0) -> dict:
        """Snapshot 64 (and the final policy) pass, snapshot 32 fails."""
        self.bars.append((policy_path, duration_s, seed))
        good = Path(policy_path).name != SNAP32
        return {"runs": [{"policy": Path(policy_path).name}], "pass": good,
                "checks": {"c": {"value": 0.01 if good else 0.5, "limit": 0.1, "pass": good}}}  # fmt: skip


def _policy_file(path: Path, steps: int, wall_s: float, kind: str = "policy") -> Path:
    save_atomic({"kind": kind, "meta": {"global_steps": steps, "wall_time_s": wall_s}}, path)
    return path


def _snapshots(run: Path) -> tuple[Path, Path]:
    return _policy_file(run / "snapshots" / SNAP32, 32, 1.0), _policy_file(run / "snapshots" / SNAP64, 64, 2.0)


def _check(good: bool) -> dict:
    return {"c": {"value": 0.01 if good else 0.5, "limit": 0.1, "pass": good}}


def test_a_new_trial_trains_the_sweeps_config_and_records_the_train_command_it_equals(tmp_path, monkeypatch) -> None:
    rec = Recorder(monkeypatch, summary={"global_steps": 64, "wall_time_s": 2.5})
    base = {"total_steps": 64, "actor_hidden": [16, 16], "layer_norm": False, "task": {"airframe": "visfly"}}
    row = run_trial(Trial(3, {"task.num_scenes": "1"}), "tiny", base, str(tmp_path), 2, False, "sweep-cmd", 0.52)
    run = tmp_path / "s3_num_scenes1"
    (trained,) = rec.trained
    assert trained == {
        "cfg": shac_run.resolve_config("tiny", {**base, "task": {"airframe": "visfly", "num_scenes": 1}}),
        "run_dir": run, "seed": 3, "device": "cpu", "resume": False, "progress": False,
        # lists as JSON without spaces, everything else as written: a command a shell takes as it is
        "command": f"stabletracker train --preset tiny --seed 3 --out {run} total_steps=64 actor_hidden=[16,16] "
                   "layer_norm=False task.airframe=visfly task.num_scenes=1 [in: sweep-cmd]",
    }  # fmt: skip
    assert rec.resumed == [] and rec.finished == [] and rec.trims == []
    assert rec.bars == [(run / "policy.pt", 0.52, 0)]  # no snapshots asked for: the final policy only
    assert row == {"seed": 3, "grid": {"task.num_scenes": "1"}, "run": str(run), "agent_steps": 64,
                   "wall_time_s": 2.5, "threads": 2, "checks": _check(True), "pass": True}  # fmt: skip
    assert torch.get_num_threads() == 2  # the worker's thread count was set
    assert json.loads((run / "bar.json").read_text()) == {**row, "runs": [{"policy": "policy.pt"}]}


def test_a_new_trial_without_overrides_records_the_bare_train_command(tmp_path, monkeypatch) -> None:
    rec = Recorder(monkeypatch, summary={"global_steps": 64, "wall_time_s": 2.5})
    run_trial(Trial(0), "tiny", {}, str(tmp_path), 1, False, "stabletracker sweep", None)
    run = tmp_path / "s0"
    assert (
        rec.trained[0]["command"] == f"stabletracker train --preset tiny --seed 0 --out {run} [in: stabletracker sweep]"
    )
    assert rec.trained[0]["cfg"] == shac_run.resolve_config("tiny", {})
    assert rec.bars == [(run / "policy.pt", None, 0)]  # no duration given: the bar's own 30 s runs


def test_a_trained_trial_is_finished_not_retrained_and_its_last_snapshot_is_its_bar(tmp_path, monkeypatch) -> None:
    cfg = shac_run.resolve_config("tiny", {})
    rec = Recorder(monkeypatch, resumed=(cfg, 0, "stabletracker train --preset tiny"))
    run = tmp_path / "s0"
    snap32, snap64 = _snapshots(run)
    (run / "summary.json").write_text(json.dumps({"global_steps": 64, "wall_time_s": 2.0}))
    row = run_trial(Trial(0), "tiny", {}, str(tmp_path), 1, True, "sweep-cmd", 0.52)
    assert rec.trained == [] and rec.resumed == [run] and rec.trims == []
    assert rec.finished == [(cfg, run, {"global_steps": 64, "wall_time_s": 2.0}, False)]
    assert rec.bars == [(snap32, 0.52, 0), (snap64, 0.52, 0)]  # the final policy is the last snapshot: checked once
    first = {"snapshot": SNAP32, "agent_steps": 32, "wall_time_s": 1.0, "pass": False}
    last = {"snapshot": SNAP64, "agent_steps": 64, "wall_time_s": 2.0, "pass": True}
    assert row == {"seed": 0, "grid": {}, "run": str(run), "agent_steps": 64, "wall_time_s": 2.75, "threads": 1,
                   "checks": _check(True), "pass": True, "snapshots": [first, last], "first_pass": last}  # fmt: skip
    assert json.loads((run / "bar.json").read_text()) == {**row, "runs": [{"policy": SNAP64}]}


def test_an_interrupted_trimming_trial_resumes_and_checks_each_snapshot_trimmed(tmp_path, monkeypatch) -> None:
    # (a range trim needs a policy that observes d over a trained range of it)
    cfg = shac_run.resolve_config("tiny", {"trim": True, "trim_range": True,
                                           "task": {"obs_distance": True, "distance_range_m": [1.0, 6.0]}})
    first = "stabletracker train --preset tiny --seed 7 --out x trim=true trim_range=true"
    rec = Recorder(monkeypatch, {"global_steps": 96, "wall_time_s": 3.0, "recipe_wall_time_s": 3.5}, (cfg, 7, first))
    run = tmp_path / "s7"
    snap32, snap64 = _snapshots(run)
    (run / "checkpoint.pt").write_bytes(b"a checkpoint")  # no summary.json: interrupted
    row = run_trial(Trial(7), "tiny", {}, str(tmp_path), 1, True, "sweep-cmd", 0.52)
    assert rec.resumed == [run] and rec.finished == []
    assert rec.trained == [{"cfg": cfg, "run_dir": run, "seed": 7, "command": f"{first} [resumed: sweep-cmd]",
                            "device": "cpu", "resume": True, "progress": False}]  # fmt: skip
    trimmed = run / "snapshots_trimmed"
    assert rec.trims == [(snap32, trimmed / SNAP32, 0, True), (snap64, trimmed / SNAP64, 0, True)]
    # No snapshot is at the final step (96): the final policy is checked on its own, after them.
    assert rec.bars == [(trimmed / SNAP32, 0.52, 0), (trimmed / SNAP64, 0.52, 0), (run / "policy.pt", 0.52, 0)]
    assert row["snapshots"] == [{"snapshot": SNAP32, "agent_steps": 32, "wall_time_s": 1.25, "pass": False},
                                {"snapshot": SNAP64, "agent_steps": 64, "wall_time_s": 2.25, "pass": True}]  # fmt: skip
    assert (row["agent_steps"], row["wall_time_s"], row["pass"]) == (96, 3.5, True)  # the recipe's wall time
    assert row["first_pass"] == row["snapshots"][1]


def test_no_passing_snapshot_is_recorded_as_none(tmp_path, monkeypatch) -> None:
    cfg = shac_run.resolve_config("tiny", {})
    rec = Recorder(monkeypatch, resumed=(cfg, 0, "cmd"))
    run = tmp_path / "s0"
    snap32 = _policy_file(run / "snapshots" / SNAP32, 32, 1.0)
    (run / "summary.json").write_text(json.dumps({"global_steps": 32, "wall_time_s": 1.0}))
    row = run_trial(Trial(0), "tiny", {}, str(tmp_path), 1, True, "sweep-cmd", 0.52)
    assert rec.bars == [(snap32, 0.52, 0)]
    assert row["snapshots"] == [{"snapshot": SNAP32, "agent_steps": 32, "wall_time_s": 1.0, "pass": False}]
    assert row["first_pass"] is None and row["pass"] is False and row["wall_time_s"] == 2.75


def test_a_snapshot_that_is_not_a_policy_file_is_a_one_line_error(tmp_path, monkeypatch) -> None:
    rec = Recorder(monkeypatch, resumed=(shac_run.resolve_config("tiny", {}), 0, "cmd"))
    run = tmp_path / "s0"
    snap = _policy_file(run / "snapshots" / SNAP32, 32, 1.0, kind="training")  # a checkpoint.pt under that name
    (run / "summary.json").write_text(json.dumps({"global_steps": 32, "wall_time_s": 1.0}))
    with pytest.raises(StableTrackerError) as info:
        run_trial(Trial(0), "tiny", {}, str(tmp_path), 1, True, "sweep-cmd", 0.52)
    assert str(info.value) == f"{snap}: is a training checkpoint (checkpoint.pt); this needs a policy file (policy.pt)"
    assert rec.bars == []


def test_the_bar_of_a_policy_is_the_bar_suite_at_the_given_duration_and_seed_with_centring(monkeypatch) -> None:
    calls: dict[str, tuple] = {}
    runs = [{"trajectory": "8", "speed": 0.5}]

    def suite_runs(suite, max_runs=None, duration_s=None):
        calls["suite_runs"] = (suite, max_runs, duration_s)
        return ["spec-1", "spec-2"]

    def evaluate_policies(names, specs, suite="custom", seed=0, **rest):
        calls["evaluate"] = (names, specs, suite, seed, rest)
        return {"policies": [{"runs": runs}]}

    def check(runs_given, centring=False):
        calls["check_bar"] = (runs_given, centring)
        return {"checks": {"c": 1}, "pass": True}

    monkeypatch.setattr(suites, "suite_runs", suite_runs)
    monkeypatch.setattr(compare, "evaluate_policies", evaluate_policies)
    monkeypatch.setattr(bar_module, "check_bar", check)
    assert bar_of_policy(Path("/r/policy.pt"), 0.52, seed=3) == {"runs": runs, "checks": {"c": 1}, "pass": True}
    assert calls == {"suite_runs": ("bar", None, 0.52), "check_bar": (runs, True),
                     "evaluate": (["/r/policy.pt"], ["spec-1", "spec-2"], "bar", 3, {})}  # fmt: skip
    bar_of_policy(Path("/r/policy.pt"))  # the defaults: the whole 30 s runs, seed 0 (as `eval --suite bar`)
    assert calls["suite_runs"] == ("bar", None, None) and calls["evaluate"][3] == 0
