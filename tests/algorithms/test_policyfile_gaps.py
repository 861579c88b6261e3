"""The policy file (algorithms/common/policy.py) read and written field by field: what
save_policy stores, how LearnedPolicy.load and actor_from_policy_file read it back (the output
map, the layer norm, the trim's fade, the name, the observation keys of older files), the exact
one-line errors of a bad file, and the airframe check (check_airframe) on built-in and YAML
airframes, with and without a record. Hand values throughout; each test well under a second."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from stabletracker.algorithms.common import policy as policy_module
from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import (
    ClippedMeanActor,
    LearnedPolicy,
    actor_from_policy_file,
    check_airframe,
    save_policy,
)
from stabletracker.dynamics import Airframe
from stabletracker.dynamics.params import AIRFRAME_DIR
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.task import ACT_DIM, OBS_DESIRED_DISTANCE, OBS_VEL, TaskConfig

# Pre-tanh means that straddle every bound a clip could get wrong: below -2, in (-2, -1), inside,
# and in (1, 2).
MEANS = [-3.0, -1.5, 0.4, 1.7]
CLIPPED = [-1.0, -1.0, 0.4, 1.0]


def _constant(cls: type[GaussianActor] = GaussianActor, obs_dim: int = 16, layer_norm: bool = True) -> GaussianActor:
    """An actor whose mean before the output map is MEANS for every observation (last layer's
    weights zero, its bias MEANS, no action bias)."""
    torch.manual_seed(0)
    actor = cls(obs_dim, ACT_DIM, (8,), layer_norm=layer_norm)
    with torch.no_grad():
        actor.net[-1].weight.zero_()
        actor.net[-1].bias.copy_(torch.tensor(MEANS))
    return actor


def _resave(data: dict, path: Path, **changes) -> Path:
    """``data`` (a loaded policy file) written again with ``changes``; a value None drops the key."""
    out = {k: v for k, v in data.items() if k != "format_version"}
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    save_atomic(out, path)
    return path


def _frame(tmp_path: Path) -> Path:
    """A user's airframe file: a copy of the shipped visfly.yaml (its record's name is "visfly")."""
    path = tmp_path / "mine.yaml"
    shutil.copy(AIRFRAME_DIR / "visfly.yaml", path)
    return path


def _edit_mass(path: Path) -> None:
    text = path.read_text().replace("mass_kg: 0.46", "mass_kg: 0.55")
    assert "mass_kg: 0.55" in text
    path.write_text(text)


CHANGED = "has changed since this policy was trained (mass_kg: 0.46 -> 0.55)"


# --- the clipped output map --------------------------------------------------------------------


def test_the_clipped_actor_outputs_the_mean_clipped_to_the_unit_box() -> None:
    """ClippedMeanActor: mean clamped to [-1, 1] on both sides (values inside pass unchanged);
    the tanh actor with the same weights squashes instead."""
    obs = torch.randn(3, 16)
    torch.testing.assert_close(_constant(ClippedMeanActor)(obs), torch.tensor([CLIPPED] * 3), rtol=0, atol=0)
    torch.testing.assert_close(_constant(GaussianActor)(obs), torch.tanh(torch.tensor([MEANS] * 3)))


# --- what save_policy writes -----------------------------------------------------------------------


def test_the_policy_file_stores_algo_squash_airframe_and_meta(tmp_path: Path) -> None:
    """The keys later readers use: the algorithm (the policy's name and label), the output map,
    the airframe record (its name and fingerprint) and the meta dict as given."""
    actor = _constant(ClippedMeanActor, layer_norm=False)
    save_policy(tmp_path / "p.pt", actor, "ppo", (8,), False, TaskConfig(), {"global_steps": 1234}, squash="clip")
    data = load_checkpoint(tmp_path / "p.pt")
    assert data["algo"] == "ppo" and data["squash"] == "clip" and data["layer_norm"] is False
    assert data["meta"] == {"global_steps": 1234}
    assert data["airframe"]["name"] == "visfly"
    assert data["airframe"]["sha256"] == Airframe.builtin("visfly").fingerprint()
    save_policy(tmp_path / "q.pt", _constant(), "shac", (8,), True, TaskConfig())  # no meta: an empty dict
    assert load_checkpoint(tmp_path / "q.pt")["meta"] == {}


# --- what LearnedPolicy.load / actor_from_policy_file read back ---------------------------------


def test_a_clipped_policy_without_layer_norm_loads_as_written(tmp_path: Path) -> None:
    """squash "clip" and layer_norm False come back: the same class, the same clipped actions,
    and the name "<algo>:<file stem>"."""
    save_policy(tmp_path / "ppo_run.pt", _constant(ClippedMeanActor, layer_norm=False), "ppo", (8,), False,
                TaskConfig(), squash="clip")  # fmt: skip
    policy = LearnedPolicy.load(tmp_path / "ppo_run.pt")
    assert type(policy.actor) is ClippedMeanActor
    assert policy.name == "ppo:ppo_run"
    torch.testing.assert_close(policy.actor(torch.randn(2, 16)), torch.tensor([CLIPPED] * 2), rtol=0, atol=0)


def test_a_file_without_squash_or_algo_is_a_tanh_policy_named_policy(tmp_path: Path) -> None:
    """Files written before the keys existed: the tanh actor, and the name "policy:<stem>"."""
    save_policy(tmp_path / "p.pt", _constant(), "shac", (8,), True, TaskConfig())
    old = _resave(load_checkpoint(tmp_path / "p.pt"), tmp_path / "old.pt", squash=None, algo=None)
    policy = LearnedPolicy.load(old)
    assert type(policy.actor) is GaussianActor
    assert policy.name == "policy:old"
    torch.testing.assert_close(policy.actor(torch.zeros(1, 16)), torch.tanh(torch.tensor([MEANS])))


def test_an_unknown_output_map_and_mismatched_weights_are_one_exact_line(tmp_path: Path) -> None:
    """The errors name the problem: the unknown squash with the known ones; the first line of
    torch's state-dict error, or the missing key."""
    save_policy(tmp_path / "p.pt", _constant(), "shac", (8,), True, TaskConfig())
    data = load_checkpoint(tmp_path / "p.pt")
    with pytest.raises(StableTrackerError) as info:
        actor_from_policy_file({**data, "squash": "sigmoid"})
    assert str(info.value) == "unknown policy output 'sigmoid' (known: tanh, clip)"
    with pytest.raises(StableTrackerError) as info:
        actor_from_policy_file({**data, "hidden": [16]})
    first_line = "Error(s) in loading state_dict for GaussianActor:"  # torch's, of several
    assert str(info.value) == f"policy weights do not match the network: {first_line}"
    del data["state_dict"]
    with pytest.raises(StableTrackerError) as info:
        actor_from_policy_file(data)
    assert str(info.value) == "policy weights do not match the network: 'state_dict'"


def test_the_trim_fade_comes_back_from_the_file(tmp_path: Path) -> None:
    """A trim with a fade (full 1.5 m/s, none from 2.5 m/s) loads with that fade: a target seen
    moving at 2 m/s gets half the 0.2 m shift."""
    actor = _constant(obs_dim=18)
    actor.set_trim([3.0], [0.2], [1.5, 2.5])
    save_policy(tmp_path / "p.pt", actor, "shac", (8,), True, TaskConfig(obs_distance=True, obs_attitude="heading"))
    loaded = LearnedPolicy.load(tmp_path / "p.pt").actor
    assert loaded.trim_fade_mps.tolist() == [1.5, 2.5]
    obs = torch.zeros(1, 18)
    obs[0, OBS_DESIRED_DISTANCE] = 3.0
    obs[0, OBS_VEL] = 2.0  # own velocity 2 m/s, relative velocity 0: the target moves at 2 m/s
    torch.testing.assert_close(loaded.trim_shift(obs), torch.tensor([0.1]))


def test_a_file_whose_task_gives_other_dims_is_refused_with_both_dims(tmp_path: Path) -> None:
    """An 18-input actor whose stored task gives 16 inputs (same action size): refused, the line
    naming the file, the file's dims and the task's."""
    save_policy(tmp_path / "p.pt", _constant(obs_dim=18), "shac", (8,), True, TaskConfig(obs_distance=True))
    data = load_checkpoint(tmp_path / "p.pt")
    bad = _resave(data, tmp_path / "bad.pt", task={**data["task"], "obs_distance": False})
    with pytest.raises(StableTrackerError) as info:
        LearnedPolicy.load(bad)
    assert str(info.value) == f"{bad}: trained for obs/act dims 18/{ACT_DIM}, its task gives 16/{ACT_DIM}"


def test_the_policy_keeps_name_task_and_observation_keys(tmp_path: Path) -> None:
    """A LearnedPolicy made by hand: its name, an empty task, the paper's observation and no
    airframe match (nothing was loaded); a file whose task predates the observation keys loads
    with the paper's observation too."""
    policy = LearnedPolicy(_constant(), "mine")
    assert policy.name == "mine" and policy.task == {}
    assert policy.obs_keys == {"obs_distance": False, "obs_attitude": "world", "obs_history_steps": 0}
    assert policy.same_airframe is False
    save_policy(tmp_path / "p.pt", _constant(), "shac", (8,), True, TaskConfig())
    data = load_checkpoint(tmp_path / "p.pt")
    task = {k: v for k, v in data["task"].items() if not k.startswith("obs_")}
    old = LearnedPolicy.load(_resave(data, tmp_path / "old.pt", task=task))
    assert old.obs_keys == {"obs_distance": False, "obs_attitude": "world", "obs_history_steps": 0}


# --- the airframe check ------------------------------------------------------------------------------


def test_a_matching_airframe_is_true_and_a_file_without_a_record_false(tmp_path: Path) -> None:
    """check_airframe: True for the vehicle the record describes (also for a record whose task
    does not name the airframe: the record's name is used); False for files without a record."""
    record = Airframe.builtin("visfly").record()
    assert check_airframe("p.pt", {"airframe": record, "task": {"airframe": "visfly"}}) is True
    assert check_airframe("p.pt", {"airframe": record}) is True
    assert check_airframe("p.pt", {"airframe": record, "task": {}}) is True
    assert check_airframe("p.pt", {"task": {"airframe": "visfly"}}) is False
    save_policy(tmp_path / "p.pt", _constant(), "shac", (8,), True, TaskConfig())
    assert LearnedPolicy.load(tmp_path / "p.pt").same_airframe is True
    data = load_checkpoint(tmp_path / "p.pt")
    assert LearnedPolicy.load(_resave(data, tmp_path / "old.pt", airframe=None)).same_airframe is False
    assert LearnedPolicy.load(_resave(data, tmp_path / "bare.pt", task=None)).same_airframe is True


def test_an_edited_airframe_file_is_refused_by_default_with_the_exact_line(tmp_path: Path) -> None:
    """A YAML airframe edited after training: the task's path is what is resolved (not the
    record's name "visfly", which is unchanged); refused by default, by load and by
    check_airframe itself, the line naming the file, the airframe and the change."""
    frame = _frame(tmp_path)
    path = tmp_path / "p.pt"
    save_policy(path, _constant(), "shac", (8,), True, TaskConfig(airframe=str(frame)))
    assert LearnedPolicy.load(path).same_airframe is True
    _edit_mass(frame)
    expected = (f"{path}: airframe '{frame}' {CHANGED}; restore it, or pass allow_airframe_change to fly it "
                "on the new one")  # fmt: skip
    with pytest.raises(ConfigError) as info:
        LearnedPolicy.load(path)
    assert str(info.value) == expected
    with pytest.raises(ConfigError) as info:
        check_airframe(path, load_checkpoint(path))
    assert str(info.value) == expected


def test_an_edited_airframe_is_flown_with_a_warning_when_allowed(tmp_path: Path) -> None:
    """allow_airframe_change: one UserWarning with the exact line, attributed to the caller (not
    to the line inside check_airframe that warns), and no match recorded."""
    frame = _frame(tmp_path)
    path = tmp_path / "p.pt"
    save_policy(path, _constant(), "shac", (8,), True, TaskConfig(airframe=str(frame)))
    _edit_mass(frame)
    expected = f"{path}: airframe '{frame}' {CHANGED}; flying it on the new one as asked"
    with pytest.warns(UserWarning) as record:
        policy = LearnedPolicy.load(path, allow_airframe_change=True)
    assert [str(w.message) for w in record] == [expected]
    assert Path(record[0].filename) == Path(__file__)  # the line that called load, not load's own
    assert policy.same_airframe is False
    with pytest.warns(UserWarning) as record:
        assert check_airframe(path, load_checkpoint(path), allow_change=True) is False
    assert [str(w.message) for w in record] == [expected]
    assert Path(record[0].filename) != Path(policy_module.__file__)


def test_an_airframe_file_that_is_gone_is_the_exact_line(tmp_path: Path) -> None:
    """The task's airframe no longer resolves: a ConfigError naming the file, the airframe and
    why it does not resolve."""
    frame = _frame(tmp_path)
    path = tmp_path / "p.pt"
    save_policy(path, _constant(), "shac", (8,), True, TaskConfig(airframe=str(frame)))
    frame.unlink()
    with pytest.raises(ConfigError) as why:
        Airframe.builtin(str(frame))
    with pytest.raises(ConfigError) as info:
        LearnedPolicy.load(path)
    assert str(info.value) == f"{path}: trained on airframe '{frame}', which does not resolve here ({why.value})"
