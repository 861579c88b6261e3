"""The progress line of long work in a log (no terminal): its ETA leaves out the first update,
whose time holds what happens once (a first run's compilation)."""

from types import SimpleNamespace

import pytest

import stabletracker.progress as progress_module
from stabletracker.progress import Progress


@pytest.fixture
def clock(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(progress_module, "time", SimpleNamespace(perf_counter=lambda: now[0]))
    monkeypatch.setattr(progress_module, "LOG_EVERY_S", 0.0)
    return now


def test_the_eta_is_the_rate_after_the_first_update(clock, capsys) -> None:
    bar = Progress("train", 1000)
    clock[0] = 40.0  # the first window: 40 s of compilation and one window's work
    bar.update(100)
    clock[0] = 41.0  # the next one at the compiled rate
    bar.update(100)
    clock[0] = 43.0
    bar.update(200)
    assert capsys.readouterr().err.splitlines() == [
        "train: 100/1000 steps, 40 s, ETA ?",
        "train: 200/1000 steps, 41 s, ETA 8 s",  # 1 s per 100 steps: 800 left (not 41 / 200 * 800 = 164 s)
        "train: 400/1000 steps, 43 s, ETA 6 s",
    ]


def test_a_resumed_bar_counts_from_where_it_resumed(clock, capsys) -> None:
    bar = Progress("train", 1000, initial=600)
    clock[0] = 5.0
    bar.update(100)
    clock[0] = 7.0
    bar.note(reward="0.5")
    bar.update(100)
    assert capsys.readouterr().err.splitlines() == [
        "train: 700/1000 steps, 5 s, ETA ?",
        "train: 800/1000 steps, 7 s, ETA 4 s, reward 0.5",
    ]


def test_a_finished_bar_has_nothing_left(clock, capsys) -> None:
    bar = Progress("train", 100)
    clock[0] = 30.0
    bar.update(100)  # one update that ends the work: no rate after it, and nothing left either
    assert capsys.readouterr().err.splitlines() == ["train: 100/100 steps, 30 s, ETA 0 s"]
