"""`sweep --engine ray` end to end on a local Ray instance (marker ``ray``: `make test-ray`, and
`make test-all`, install the pinned `sweep` extra of requirements-sweep.lock first; the default
run has no Ray). Two tiny trials as Ray tasks, the table, a rerun that reuses them, a trial that
fails reported by name after the others finished, and an unreachable cluster as a one-line error."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from stabletracker.errors import ConfigError
from stabletracker.sweep import Trial, _map_ray, run_sweep

pytestmark = pytest.mark.ray  # deselected by default; selected, a missing Ray is a failure, not a skip


@pytest.fixture(scope="module")
def local_ray():
    import ray  # the sweep extra: make test-ray / make test-all install it

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()




def test_two_seeds_train_as_ray_tasks_and_a_rerun_reuses_them(tmp_path: Path, local_ray) -> None:
    out = tmp_path / "sweep"
    doc = run_sweep("tiny", [0, 1], out, {"total_steps": 64}, threads=1, engine="ray", bar_duration_s=0.6)
    assert [Path(r["run"]).name for r in doc["trials"]] == ["s0", "s1"] and doc["engine"] == "ray"
    for r in doc["trials"]:
        assert r["agent_steps"] == 64 and (Path(r["run"]) / "policy.pt").exists()
        assert len(json.loads((Path(r["run"]) / "bar.json").read_text())["runs"]) == 168
    table = (out / "SWEEP.md").read_text()
    assert "| s0 |" in table and "| s1 |" in table
    again = run_sweep("tiny", [0, 1], out, {"total_steps": 64}, threads=1, engine="ray", bar_duration_s=0.6)
    assert [r["wall_time_s"] for r in again["trials"]] == [r["wall_time_s"] for r in doc["trials"]]


def test_a_failing_trial_is_reported_by_name_after_the_others(tmp_path: Path, local_ray, capsys) -> None:
    def trial_or_error(trial: Trial, out: str) -> dict:  # nested: Ray ships it by value to the workers
        if trial.seed == 1:
            raise ValueError("seed 1 broke\nsecond line")
        return {"run": f"{out}/{trial.name}", "pass": True, "wall_time_s": 0.0}

    trials = [Trial(seed=0), Trial(seed=1)]
    with pytest.raises(ConfigError, match=r"^1 of 2 sweep trials failed \(s1: ValueError: seed 1 broke\); run the"):
        _map_ray(trial_or_error, trials, 1, None, (str(tmp_path),))
    assert "[sweep 1/2] s0: bar PASS" in capsys.readouterr().err  # the healthy trial was reported


def test_an_unreachable_cluster_is_a_one_line_error() -> None:
    exe = [sys.executable, "-m", "stabletracker", "sweep", "--preset", "tiny", "--seeds", "0", "--engine", "ray",
           "--address", "127.0.0.1:9", "--out", "/tmp/never-written"]  # fmt: skip
    res = subprocess.run(exe, capture_output=True, text=True, timeout=180)
    assert res.returncode == 2 and res.stderr.startswith("error: --engine ray: cannot reach"), res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
