"""A run folder is written by one process at a time, a fresh run never lands in another run's
folder, and a resume continues exactly what the checkpoint trained (config.yaml not hand-edited)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from stabletracker.algorithms.run_folder import LOCK_NAME, RunFolder
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.training import plan_training


def test_a_second_writer_is_refused_naming_the_holders_pid(tmp_path: Path) -> None:
    holder = subprocess.Popen(  # another process holding the folder, as a running training does
        [sys.executable, "-c", "import sys, time; from stabletracker.algorithms.run_folder import RunFolder\n"
         "with RunFolder(sys.argv[1]).writing():\n print('held', flush=True); time.sleep(60)", str(tmp_path)],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])},
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(StableTrackerError) as info:
            with RunFolder(tmp_path).writing():
                pass
        assert str(info.value) == (f"{tmp_path} is being written by process {holder.pid}; wait for it to end or "
                                   "choose another --out")  # fmt: skip
    finally:
        holder.kill()
        holder.wait()
    with RunFolder(tmp_path).writing():  # the kernel dropped the lock with the process
        assert (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"


@pytest.mark.parametrize("name", ["config.yaml", "metrics.csv", "policy.pt", "checkpoint.pt"])
def test_a_fresh_run_is_refused_in_a_folder_holding_another_runs_files(tmp_path: Path, name: str) -> None:
    (tmp_path / name).write_text("x")
    with pytest.raises(StableTrackerError, match=rf"already holds a run \({name}\); .* or choose another --out"):
        RunFolder(tmp_path).check(resume=False)
    if name == "checkpoint.pt":
        with pytest.raises(StableTrackerError, match=f"resume it with `stabletracker train --resume {tmp_path}`"):
            RunFolder(tmp_path).check(resume=False)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("run") / "tiny"
    plan = plan_training("shac", "tiny", run, 0, "stabletracker train --preset tiny", None, ["total_steps=32"])
    plan.run(progress=False)
    return run


def _edited(tiny_run: Path, tmp_path: Path, edit) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    for f in ("checkpoint.pt", "config.yaml"):
        (run / f).write_bytes((tiny_run / f).read_bytes())
    data = yaml.safe_load((run / "config.yaml").read_text())
    edit(data)
    (run / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return run


EDITS = {  # what a hand edit did: the one line names it
    "horizon": (lambda d: d.update(horizon=4), "'horizon' is 4, the run trained with 8; restore it to resume"),
    "actor_lr": (lambda d: d.update(actor_lr=0.1), "'actor_lr' is 0.1, the run trained with 0.0005"),
    "nested": (lambda d: d["task"]["reward"].update(alive=1.0), "'task.reward.alive' is 1.0, the run trained with 0.1"),
    "missing": (lambda d: d.pop("critic_lr"), "lacks key 'critic_lr' that the run trained with"),
    "no_seed": (lambda d: d.pop("seed"), "lacks the run's seed (key 'seed', a whole number)"),
}


@pytest.mark.parametrize("case", sorted(EDITS))
def test_a_resume_of_a_hand_edited_config_is_one_line_naming_the_key(tiny_run, tmp_path, case) -> None:
    edit, message = EDITS[case]
    run = _edited(tiny_run, tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        plan_training("shac", "tiny", run, 0, "x", None, [], resume=True)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_the_budget_may_change_by_hand_and_an_untouched_config_resumes(tiny_run, tmp_path) -> None:
    run = _edited(tiny_run, tmp_path, lambda d: d.update(total_steps=64, test_every_steps=64))
    assert plan_training("shac", "tiny", run, 0, "x", None, [], resume=True).cfg.total_steps == 64
    assert plan_training("shac", "tiny", tiny_run, 0, "x", None, ["total_steps=64"], resume=True).cfg.horizon == 8
