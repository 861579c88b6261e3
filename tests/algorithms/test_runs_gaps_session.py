"""The session's records by hand values (stabletracker/algorithms/session.py): the commit a run
records (a real git repository in a temporary folder, the package's location pointed at it), the
run's metadata keys, the wall time and rates on a fake clock, the summary, and the progress line
(the bar's log-file form, printed at once by setting its interval to 0)."""

from __future__ import annotations

import json
import platform
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

import stabletracker.algorithms.session as session_module
from stabletracker import progress as progress_module
from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.algorithms.session import Session, git_commit, run_metadata


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, check=True).stdout.strip()


@pytest.fixture
def package_in_repo(tmp_path: Path, monkeypatch) -> Path:
    """A git repository holding a committed ``stabletracker/`` package, the session module's file
    pointed into it, and the process working elsewhere (outside any repository), as when a run
    is started from the user's own folder."""
    repo = tmp_path / "repo"
    (repo / "stabletracker" / "algorithms").mkdir(parents=True)
    (repo / "stabletracker" / "algorithms" / "session.py").write_text("# the module\n")
    (repo / "README").write_text("top\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false", "commit", "-qm", "first")
    monkeypatch.setattr(session_module, "__file__", str(repo / "stabletracker" / "algorithms" / "session.py"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    return repo


def test_the_commit_is_the_short_head_and_dirty_only_for_edited_package_files(package_in_repo: Path) -> None:
    repo = package_in_repo
    head = _git(repo, "rev-parse", "--short", "HEAD")
    assert len(head) >= 7 and git_commit() == head
    (repo / "README").write_text("edited\n")  # outside the package: not what ran
    (repo / "stabletracker" / "new.py").write_text("x\n")  # untracked: not part of the package's record
    assert git_commit() == head
    (repo / "stabletracker" / "algorithms" / "session.py").write_text("# edited\n")
    assert git_commit() == head + "-dirty"


def test_a_package_outside_a_repository_is_an_unknown_commit(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "stabletracker" / "algorithms").mkdir(parents=True)
    monkeypatch.setattr(session_module, "__file__", str(tmp_path / "stabletracker" / "algorithms" / "session.py"))
    monkeypatch.chdir(tmp_path)
    assert git_commit() == "unknown"


def test_no_git_on_the_path_is_an_unknown_commit(package_in_repo: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path / "elsewhere"))  # an empty folder: no git to run
    assert git_commit() == "unknown"


def test_git_is_given_five_seconds_and_a_hung_git_is_an_unknown_commit(monkeypatch) -> None:
    """A git that hangs (a stale lock, a slow network disk) costs a run's start at most 5 s a call."""
    calls = []

    def fake_run(argv, **kw):
        calls.append((argv[:2], kw["timeout"], kw["cwd"]))
        if argv[1] == "status":
            raise subprocess.TimeoutExpired(argv, kw["timeout"])
        return SimpleNamespace(stdout="abc1234\n")

    monkeypatch.setattr(session_module, "subprocess", SimpleNamespace(
        run=fake_run, SubprocessError=subprocess.SubprocessError))  # fmt: skip
    assert git_commit() == "unknown"
    here = Path(session_module.__file__).resolve().parent
    assert calls == [(["git", "rev-parse"], 5, here), (["git", "status"], 5, here)]


def test_the_run_metadata_has_its_keys_and_the_machines_values() -> None:
    meta = run_metadata("stabletracker train", 3, world_size=2)
    assert list(meta) == ["command", "seed", "git_commit", "machine", "cpu", "torch", "threads", "python",
                          "world_size"]  # fmt: skip
    assert meta["machine"] == platform.node() and meta["torch"] == torch.__version__
    assert meta["threads"] == torch.get_num_threads() and meta["world_size"] == 2
    assert meta["python"] == platform.python_version() == sys.version.split()[0]
    assert meta["cpu"] == (platform.processor() or platform.machine()) and meta["git_commit"] == git_commit()


# ---------------------------------------------------------------------- clock, rates, summary


def _cfg(**kw: int) -> SimpleNamespace:
    return SimpleNamespace(total_steps=5000, test_every_steps=300, checkpoint_every_steps=500, **kw)


@pytest.fixture
def clock(monkeypatch) -> list[float]:
    """The session's clock, set by hand: ``clock[0]`` is what ``time.perf_counter`` returns."""
    now = [100.0]
    monkeypatch.setattr(session_module, "time", SimpleNamespace(perf_counter=lambda: now[0]))
    return now


def test_elapsed_time_and_rate_count_from_the_start_step(tmp_path: Path, clock: list[float]) -> None:
    session = Session(RunFolder(tmp_path), _cfg(), {}, start_steps=1000, progress=False, lead=False)
    clock[0] = 104.0
    assert session.elapsed_s() == 4.0
    assert session.steps_per_s(1200) == 50.0  # 200 steps since the resume, in 4 s
    clock[0] = 100.25
    assert session.steps_per_s(1500) == 2000.0  # under a second: no floor of 1 s


def test_the_summary_of_a_session_without_records(tmp_path: Path, clock: list[float]) -> None:
    session = Session(RunFolder(tmp_path), _cfg(), {}, start_steps=1000, progress=False)
    session.close()
    clock[0] = 100.25
    summary = session.finish(1500)
    assert summary == {"global_steps": 1500, "wall_time_s": 0.25, "agent_steps_per_s": 2000.0}
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_the_summary_holds_the_last_scalars_after_the_rate(tmp_path: Path, clock: list[float]) -> None:
    session = Session(RunFolder(tmp_path), _cfg(), {}, start_steps=0, progress=False)
    session.record(400, {"reward/mean_per_step": 0.5})
    session.close()
    clock[0] = 102.0
    summary = session.finish(400)
    assert list(summary) == ["global_steps", "wall_time_s", "agent_steps_per_s", "reward/mean_per_step"]
    assert list(summary.values()) == [400, 2.0, 200.0, 0.5]


# ---------------------------------------------------------------------- the progress line


@pytest.fixture
def lines(monkeypatch, capsys):
    """The progress lines printed so far (stderr is no terminal under pytest: the log form)."""
    monkeypatch.setattr(progress_module, "LOG_EVERY_S", 0.0)

    def read() -> list[str]:
        out = []
        for ln in capsys.readouterr().err.splitlines():
            m = re.fullmatch(r"(train: \d+/\d+ steps), \d+ s, ETA (?:-?\d+ s|\?)(.*)", ln)
            out.append(m[1] + m[2] if m else ln)  # the elapsed time and ETA dropped
        return out

    return read


def test_the_progress_line_shows_the_steps_reward_and_last_test(tmp_path: Path, lines) -> None:
    session = Session(RunFolder(tmp_path), _cfg(), {}, start_steps=1000, progress=True)
    session.record(1200, {"reward/mean_per_step": 0.25})
    session.advance(1200)
    assert lines() == ["train: 1200/5000 steps, reward 0.2500, test nan"]
    session.record(1500, {"reward/mean_per_step": 0.5, "eval/reward_per_step": 0.125})
    session.advance(1500)
    session.record(1800, {"reward/mean_per_step": -1.0})
    session.advance(1800)
    assert lines() == ["train: 1500/5000 steps, reward 0.5000, test 0.1250",
                       "train: 1800/5000 steps, reward -1.0000, test 0.1250"]  # fmt: skip
    session.close()


def test_a_record_without_a_reward_leaves_the_notes_alone(tmp_path: Path, lines) -> None:
    session = Session(RunFolder(tmp_path), _cfg(), {}, start_steps=0, progress=True)
    session.record(100, {"loss/critic": 2.0})
    session.advance(100)
    assert lines() == ["train: 100/5000 steps"]
    session.close()


def test_no_progress_line_without_progress_or_off_the_lead(tmp_path: Path, lines) -> None:
    for progress, lead in ((False, True), (True, False)):
        folder = RunFolder(tmp_path / f"{progress}{lead}")
        folder.create()
        session = Session(folder, _cfg(), {}, start_steps=0, progress=progress, lead=lead)
        session.record(100, {"reward/mean_per_step": 0.25})
        session.advance(100)
        session.close()
    assert lines() == []
