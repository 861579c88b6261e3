"""The line `train` prints first: what is trained, and on a machine where torch has compiled
nothing yet, that the first window will take longer (its progress shows nothing until then)."""

import dataclasses
from pathlib import Path

import pytest

import stabletracker.dynamics.warmup as warmup
from stabletracker.algorithms.shac import preset
from stabletracker.training import TrainingPlan


def _plan(compile_dynamics: bool) -> TrainingPlan:
    cfg = dataclasses.replace(preset("quick"), compile_dynamics=compile_dynamics)
    return TrainingPlan("shac", "quick", Path("runs/x"), 3, "stabletracker train", False, cfg=cfg)


@pytest.mark.parametrize("built", [False, True])
def test_a_first_compilation_is_announced_only_where_it_happens(monkeypatch, built: bool) -> None:
    monkeypatch.setattr(warmup, "caches_built", lambda: built)
    lines = _plan(compile_dynamics=True).banner().splitlines()
    assert lines[0].startswith("training shac (quick) -> runs/x: ") and lines[0].endswith(", seed 3")
    assert lines[1:] == ([] if built else [
        "(a first compilation on this machine: the first window also builds torch's compile caches, tens of seconds "
        "more; later trainings reuse them)"])  # fmt: skip


def test_an_eager_training_announces_no_compilation(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "caches_built", lambda: False)
    assert len(_plan(compile_dynamics=False).banner().splitlines()) == 1
