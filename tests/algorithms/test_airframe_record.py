"""Policies and runs store the resolved airframe (parameters + fingerprint), so that an edited
airframe file is noticed instead of silently "matching" a different vehicle."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.algorithms.shac import SHACConfig, preset
from stabletracker.algorithms.shac.run import train_shac
from stabletracker.dynamics import Airframe
from stabletracker.dynamics.params import AIRFRAME_DIR
from stabletracker.errors import ConfigError
from stabletracker.task import ACT_DIM, TaskConfig


def _airframe_file(tmp_path: Path) -> Path:
    path = tmp_path / "mine.yaml"
    shutil.copy(AIRFRAME_DIR / "visfly.yaml", path)
    return path


def _edit_mass(path: Path, mass_kg: float) -> None:
    text = path.read_text().replace("mass_kg: 0.46", f"mass_kg: {mass_kg}")
    assert f"mass_kg: {mass_kg}" in text
    path.write_text(text)


def test_fingerprint_is_the_parameters_not_the_name() -> None:
    a = Airframe()
    assert a.fingerprint() == dataclasses.replace(a, name="renamed").fingerprint()
    assert a.fingerprint() != dataclasses.replace(a, mass_kg=0.47).fingerprint()
    assert a.fingerprint() == Airframe.builtin("visfly").fingerprint()  # the shipped YAML is the default
    assert dataclasses.replace(a, mass_kg=0.5).differences(a.parameters()) == ["mass_kg: 0.46 -> 0.5"]


def test_a_policy_for_a_changed_airframe_is_refused_or_flagged(tmp_path: Path, capsys) -> None:
    frame = _airframe_file(tmp_path)
    task = TaskConfig(airframe=str(frame))
    torch.manual_seed(0)
    save_policy(tmp_path / "policy.pt", GaussianActor(task.obs_dim, ACT_DIM, (8,)), "shac", (8,), True, task)
    assert LearnedPolicy.load(tmp_path / "policy.pt").same_airframe
    _edit_mass(frame, 0.55)
    with pytest.raises(ConfigError, match=r"airframe .* has changed .*mass_kg: 0.46 -> 0.55"):
        LearnedPolicy.load(tmp_path / "policy.pt")
    with pytest.warns(UserWarning, match="mass_kg: 0.46 -> 0.55"):
        policy = LearnedPolicy.load(tmp_path / "policy.pt", allow_airframe_change=True)
    assert policy.same_airframe is False
    # The command: one line and exit 2, or with the flag a warning and the evaluation.
    from stabletracker.cli import main

    args = ["eval", "--policy", str(tmp_path / "policy.pt"), "--duration", "1.0", "--json"]
    assert main(args) == 2
    assert "has changed since this policy was trained" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="flying it on the new one"):
        assert main([*args, "--allow-airframe-change"]) == 0
    frame.unlink()
    with pytest.raises(ConfigError, match="does not resolve here"):
        LearnedPolicy.load(tmp_path / "policy.pt")


def test_resume_refuses_a_run_whose_airframe_changed(tmp_path: Path) -> None:
    frame = _airframe_file(tmp_path)
    cfg = preset("tiny")
    cfg = dataclasses.replace(cfg, task=dataclasses.replace(cfg.task, airframe=str(frame)))
    run = tmp_path / "run"
    train_shac(cfg, seed=0, run_dir=run, command="test", progress=False)
    assert RunFolder(run).resumed_config(SHACConfig, None)[1] == 0
    _edit_mass(frame, 0.55)
    with pytest.raises(ConfigError, match="has changed since the run started.*mass_kg"):
        RunFolder(run).resumed_config(SHACConfig, None)
