"""The run folder and the session every algorithm's loop drives (schedules, logger, summary)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.algorithms.session import Every, Session, run_metadata
from stabletracker.errors import StableTrackerError


def test_every_is_due_at_the_first_multiple_after_the_start_and_after_each_done() -> None:
    fresh, resumed = Every.after(1000, 0), Every.after(1000, 2500)
    assert (fresh.next_steps, resumed.next_steps) == (1000, 3000)
    assert not fresh.due(999) and fresh.due(1000)
    fresh.done(1700)  # a window may overshoot: the next is the next multiple, not +1000
    assert fresh.next_steps == 2000
    fresh.done(2000)
    assert fresh.next_steps == 3000


def test_run_folder_checks_resume_and_refuses_to_overwrite(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path / "run")
    with pytest.raises(StableTrackerError, match="no checkpoint"):
        folder.check(resume=True)
    folder.check(resume=False)
    folder.create()
    folder.checkpoint.write_bytes(b"x")
    with pytest.raises(StableTrackerError, match="already holds a run"):
        folder.check(resume=False)
    folder.check(resume=True)


def test_the_stage_of_a_folder_is_new_interrupted_or_trained(tmp_path: Path) -> None:
    """The one reading of a folder that train, sweep and reproduce decide on."""
    folder = RunFolder(tmp_path / "run")
    assert folder.stage() == "new"  # absent
    folder.create()
    (folder.path / "metrics.csv").write_text("step\n")  # rows but no checkpoint: nothing to resume
    assert folder.stage() == "new"
    folder.checkpoint.write_bytes(b"x")
    assert folder.stage() == "interrupted"
    (folder.path / "summary.json").write_text("{}")
    assert folder.stage() == "trained"


def test_truncate_metrics_keeps_the_header_and_the_rows_up_to_the_checkpoint(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    (tmp_path / "metrics.csv").write_text("step,tag,value\n10,a,1\n20,a,2\n30,a,3\n")
    folder.truncate_metrics(20)
    assert (tmp_path / "metrics.csv").read_text() == "step,tag,value\n10,a,1\n20,a,2\n"
    assert not list(tmp_path.glob(".metrics.*"))  # written atomically: no temporary left


def test_snapshot_copies_the_current_policy_under_its_step_count(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    folder.policy.write_bytes(b"weights-1")
    first = folder.snapshot(1_000_000)
    folder.policy.write_bytes(b"weights-2")
    folder.snapshot(2_000_000)
    assert first == tmp_path / "snapshots" / "policy_0001000000.pt"
    assert first.read_bytes() == b"weights-1"
    assert (tmp_path / "snapshots" / "policy_0002000000.pt").read_bytes() == b"weights-2"


def _cfg(**kw: int) -> SimpleNamespace:
    return SimpleNamespace(total_steps=100, test_every_steps=30, checkpoint_every_steps=50, **kw)


def test_session_schedules_logging_tests_and_writes_the_summary(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    session = Session(folder, _cfg(log_every_steps=20), run_metadata("cmd", 3), start_steps=0, progress=False)
    assert session.log.due(20) and not session.log.due(19)
    session.record(20, {"reward/mean_per_step": 1.0})
    assert session.log.next_steps == 40 and session.test.next_steps == 30  # a test is marked by its scalars
    session.record(30, {"reward/mean_per_step": 2.0, "eval/reward_per_step": 0.5})
    assert session.test.next_steps == 60
    session.close()
    summary = session.finish(30)
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert summary["global_steps"] == 30 and summary["eval/reward_per_step"] == 0.5
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert rows[0] == "step,tag,value" and "30,eval/reward_per_step,0.5" in rows
    meta = session.meta_now()
    assert meta["seed"] == 3 and meta["command"] == "cmd" and meta["cpu"] and meta["wall_time_s"] >= 0


def test_session_of_another_rank_writes_nothing(tmp_path: Path) -> None:
    session = Session(RunFolder(tmp_path), _cfg(), {}, start_steps=0, progress=True, lead=False)
    session.record(10, {"reward/mean_per_step": 1.0})
    session.close()
    session.finish(10)
    assert session.log.due(11)  # no log_every_steps: every update is logged
    assert list(tmp_path.iterdir()) == []
