"""The run folder's records and refusals, by exact hand values (stabletracker/algorithms/run_folder.py):
what ``config.yaml`` and ``summary.json`` hold and in what order, the one-line refusals of a fresh
run into a used folder, and what a resume reads back (algorithm, seed, first command, airframe,
allowed overrides) or refuses. No training: the checkpoint is written by hand with only what the
resume reads (its kind and its config)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from stabletracker.algorithms.common.checkpoint import save_atomic
from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.algorithms.shac.config import SHACConfig, preset
from stabletracker.config import to_dict
from stabletracker.dynamics import Airframe
from stabletracker.dynamics.params import AIRFRAME_DIR
from stabletracker.errors import ConfigError, StableTrackerError

# What a SHAC config allows on resume: RESUME_KEYS less log_every_steps (SHAC logs every window).
SHAC_ALLOWED = "total_steps, test_every_steps, test_steps, checkpoint_every_steps"
ALL_RESUME_KEYS = "total_steps, log_every_steps, test_every_steps, test_steps, checkpoint_every_steps"


@pytest.fixture(scope="module")
def tiny() -> SHACConfig:
    return preset("tiny")


def _run(tmp_path: Path, cfg: SHACConfig, command: str = "stabletracker train --preset tiny", algo: str | None = None,
         edit=None) -> RunFolder:  # fmt: skip
    """A run folder as a training leaves it: config.yaml (written by the folder) and a training
    checkpoint holding the config it trained with; ``edit`` changes config.yaml by hand."""
    folder = RunFolder(tmp_path / "run")
    folder.create()
    folder.write_config(cfg, 7, command, algo=algo)
    save_atomic({"kind": "training", "config": to_dict(cfg)}, folder.checkpoint)
    if edit is not None:
        data = yaml.safe_load((folder.path / "config.yaml").read_text())
        edit(data)
        (folder.path / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return folder


# ---------------------------------------------------------------------- check


def test_a_fresh_run_into_a_folder_without_a_checkpoint_says_remove_them(tmp_path: Path) -> None:
    """Without a checkpoint there is nothing to resume: the line says to remove the files."""
    (tmp_path / "config.yaml").write_text("x")
    with pytest.raises(StableTrackerError) as info:
        RunFolder(tmp_path).check(resume=False)
    assert str(info.value) == f"{tmp_path} already holds a run (config.yaml); remove them or choose another --out"


def test_the_refusal_names_every_held_file_in_order(tmp_path: Path) -> None:
    for name in ("policy.pt", "metrics.csv", "checkpoint.pt"):
        (tmp_path / name).write_text("x")
    with pytest.raises(StableTrackerError) as info:
        RunFolder(tmp_path).check(resume=False)
    assert str(info.value) == (f"{tmp_path} already holds a run (checkpoint.pt, metrics.csv, policy.pt); resume it "
                               f"with `stabletracker train --resume {tmp_path}` or choose another --out")  # fmt: skip


# ---------------------------------------------------------------------- write_config / write_summary


def test_config_yaml_holds_algo_seed_command_airframe_and_config_in_that_order(tmp_path: Path, tiny) -> None:
    folder = RunFolder(tmp_path)
    folder.write_config(tiny, 7, "stabletracker train --algo ppo", algo="ppo")
    data = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert list(data) == ["algo", "seed", "command", "airframe_record", *(f.name for f in dataclasses.fields(tiny))]
    assert (data["algo"], data["seed"], data["command"]) == ("ppo", 7, "stabletracker train --algo ppo")
    assert list(data["task"])[:3] == [f.name for f in dataclasses.fields(tiny.task)][:3]  # nested: not sorted
    vehicle = data["airframe_record"]
    assert vehicle["name"] == "visfly" and vehicle["parameters"]["mass_kg"] == 0.46
    assert vehicle["sha256"] == Airframe.builtin("visfly").fingerprint()
    assert Airframe.builtin("visfly").changes_since(vehicle) is None  # the record read back is the vehicle


def test_config_yaml_of_a_run_without_algo_starts_with_the_seed(tmp_path: Path, tiny) -> None:
    """SHAC's runner writes no algorithm: no ``algo`` key at all (not ``algo: null``)."""
    RunFolder(tmp_path).write_config(tiny, 3, "cmd")
    text = (tmp_path / "config.yaml").read_text()
    assert text.startswith("seed: 3\ncommand: cmd\nairframe_record:\n  name: visfly\n") and "algo" not in text


def test_summary_json_is_indented_by_two(tmp_path: Path) -> None:
    RunFolder(tmp_path).write_summary({"global_steps": 30, "eval/reward_per_step": 0.5})
    assert (tmp_path / "summary.json").read_text() == '{\n  "global_steps": 30,\n  "eval/reward_per_step": 0.5\n}'


# ---------------------------------------------------------------------- load_checkpoint


def test_a_policy_file_where_the_checkpoint_belongs_is_refused(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    save_atomic({"kind": "policy"}, folder.checkpoint)
    with pytest.raises(StableTrackerError) as info:
        folder.load_checkpoint()
    assert str(info.value) == (f"{folder.checkpoint}: is a policy file (policy.pt); this needs a training "
                               "checkpoint (checkpoint.pt)")  # fmt: skip


# ---------------------------------------------------------------------- resumed_config


def test_a_resume_reads_back_the_config_the_seed_and_the_first_command(tmp_path: Path, tiny) -> None:
    folder = _run(tmp_path, tiny, "stabletracker train --preset tiny [resumed: stabletracker train --resume r]")
    cfg, seed, first = folder.resumed_config(SHACConfig, None)
    assert (cfg, seed, first) == (tiny, 7, "stabletracker train --preset tiny")


def test_a_config_without_a_command_or_an_airframe_record_resumes(tmp_path: Path, tiny) -> None:
    """Runs of older versions: no ``airframe_record`` (nothing to compare); no command: "?"."""
    folder = _run(tmp_path, tiny, edit=lambda d: (d.pop("command"), d.pop("airframe_record")))
    assert folder.resumed_config(SHACConfig, None) == (tiny, 7, "?")


def test_the_recorded_algorithm_must_match_and_is_not_part_of_the_config(tmp_path: Path, tiny) -> None:
    folder = _run(tmp_path, tiny, algo="ppo")
    assert folder.resumed_config(SHACConfig, None, algo="ppo") == (tiny, 7, "stabletracker train --preset tiny")
    # no algo asked for (a SHAC resume): an SB3 run is named as such, not read as SHAC's config (it
    # was: "unknown key 'batch_size' for SHACConfig")
    with pytest.raises(StableTrackerError) as info:
        folder.resumed_config(SHACConfig, None)
    assert str(info.value) == f"{folder.path} is a 'ppo' run: resume it with --algo ppo"
    with pytest.raises(StableTrackerError) as info:
        folder.resumed_config(SHACConfig, None, algo="sac")
    assert str(info.value) == f"{folder.path} is not a 'sac' run"


def test_a_run_without_a_recorded_algorithm_is_not_an_sb3_run(tmp_path: Path, tiny) -> None:
    folder = _run(tmp_path, tiny)
    with pytest.raises(StableTrackerError) as info:
        folder.resumed_config(SHACConfig, None, algo="ppo")
    assert str(info.value) == f"{folder.path} is not a 'ppo' run"


def test_a_config_without_its_seed_is_one_line_naming_the_file(tmp_path: Path, tiny) -> None:
    folder = _run(tmp_path, tiny, edit=lambda d: d.pop("seed"))
    with pytest.raises(ConfigError) as info:
        folder.resumed_config(SHACConfig, None)
    assert str(info.value) == f"{folder.path / 'config.yaml'}: lacks the run's seed (key 'seed', a whole number)"


def test_a_key_missing_from_the_config_is_one_line_naming_the_file(tmp_path: Path, tiny) -> None:
    folder = _run(tmp_path, tiny, edit=lambda d: d.pop("critic_lr"))
    with pytest.raises(ConfigError) as info:
        folder.resumed_config(SHACConfig, None)
    assert str(info.value) == (f"{folder.path / 'config.yaml'}: lacks key 'critic_lr' that the run trained with; "
                               "restore it to resume")  # fmt: skip


def test_a_nested_edit_is_one_line_naming_the_file_and_the_dotted_key(tmp_path: Path, tiny) -> None:
    alive = tiny.task.reward.alive
    folder = _run(tmp_path, tiny, edit=lambda d: d["task"]["reward"].update(alive=alive + 1.0))
    with pytest.raises(ConfigError) as info:
        folder.resumed_config(SHACConfig, None)
    assert str(info.value) == (f"{folder.path / 'config.yaml'}: 'task.reward.alive' is {alive + 1.0!r}, the run "
                               f"trained with {alive!r}; restore it to resume (only {ALL_RESUME_KEYS} may change, "
                               "as KEY=VALUE)")  # fmt: skip


def test_a_value_replaced_by_a_mapping_is_an_edit_not_a_crash(tmp_path: Path, tiny) -> None:
    """``horizon: {steps: 8}`` where the run trained with ``horizon: 8``: compared as a value."""
    folder = _run(tmp_path, tiny, edit=lambda d: d.update(horizon={"steps": 8}))
    with pytest.raises(ConfigError) as info:
        folder.resumed_config(SHACConfig, None)
    assert str(info.value) == (f"{folder.path / 'config.yaml'}: 'horizon' is {{'steps': 8}}, the run trained with 8; "
                               f"restore it to resume (only {ALL_RESUME_KEYS} may change, as KEY=VALUE)")  # fmt: skip


def test_an_airframe_edited_since_the_run_started_is_refused_naming_the_change(tmp_path: Path, tiny) -> None:
    vehicle = tmp_path / "quad.yaml"
    vehicle.write_text((AIRFRAME_DIR / "visfly.yaml").read_text())
    cfg = dataclasses.replace(tiny, task=dataclasses.replace(tiny.task, airframe=str(vehicle)))
    folder = _run(tmp_path, cfg)
    assert folder.resumed_config(SHACConfig, None)[0] == cfg  # unchanged: resumes
    data = yaml.safe_load(vehicle.read_text())
    data["mass_kg"] = 0.5
    vehicle.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        folder.resumed_config(SHACConfig, None)
    assert str(info.value) == (f"{folder.path}: airframe '{vehicle}' has changed since the run started "
                               "(mass_kg: 0.46 -> 0.5); restore it to resume")  # fmt: skip


def test_overrides_outside_the_resume_keys_are_one_line_naming_the_first(tmp_path: Path, tiny) -> None:
    folder = _run(tmp_path, tiny)
    with pytest.raises(ConfigError) as info:
        folder.resumed_config(SHACConfig, {"horizon": 4, "actor_lr": 0.1})
    assert str(info.value) == f"'actor_lr' cannot change on resume (only {SHAC_ALLOWED})"
    with pytest.raises(ConfigError) as info:
        folder.resumed_config(SHACConfig, {"total_steps": 128, "horizon": 4})
    assert str(info.value) == f"'horizon' cannot change on resume (only {SHAC_ALLOWED})"
    assert folder.resumed_config(SHACConfig, {"total_steps": 128})[0].total_steps == 128
