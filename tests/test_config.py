"""key=value overrides into the nested config dataclasses: types, YAML quirks, clear errors."""

import pytest

from stabletracker.algorithms.shac import preset
from stabletracker.config import apply_overrides, replace_nested
from stabletracker.errors import ConfigError


def _override(*items: str):
    return replace_nested(preset("tiny"), apply_overrides({}, list(items)))


def test_numbers_in_every_spelling_and_nested_keys():
    # PyYAML reads 2e-4 (no dot) as a string; it must still set the float field.
    cfg = _override("actor_lr=2e-4", "critic_lr=1.5E-3", "gamma=1", "task.paths.stretch_max=2.5", "horizon=16")
    assert cfg.actor_lr == 2e-4 and cfg.critic_lr == 1.5e-3 and cfg.gamma == 1.0
    assert cfg.task.paths.stretch_max == 2.5 and cfg.horizon == 16 and isinstance(cfg.gamma, float)


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("actor_lr=fast", "actor_lr: expected a number, got 'fast'"),
        ("actor_lr=inf", "actor_lr: expected a finite number"),
        ("horizon=2e1", "horizon: expected an integer"),
        ("task.paths.nope=1", "unknown config key 'task.paths.nope'"),
        ("actor_lr", "is not of the form key=value"),
    ],
)
def test_bad_overrides_name_the_key(item, message):
    with pytest.raises(ConfigError, match=message):
        _override(item)


def test_optional_tuple_fields_are_coerced_or_cleared():
    # `X | None` fields (the desired-distance range) get the tuple type, or None from YAML null.
    cfg = _override("task.distance_range_m=[2,4]")
    assert cfg.task.distance_range_m == (2.0, 4.0) and isinstance(cfg.task.distance_range_m, tuple)
    assert _override("task.distance_range_m=null").task.distance_range_m is None
    with pytest.raises(ConfigError, match="task.distance_range_m: expected a number"):
        _override("task.distance_range_m=[2,x]")


def test_a_key_given_twice_is_an_error_naming_it():
    with pytest.raises(ConfigError, match=r"key 'task.paths.stretch_max' is given twice \(task.paths.stretch_max=2 and "
                       r"task.paths.stretch_max=3\); give it once"):  # fmt: skip
        _override("task.paths.stretch_max=2", "actor_lr=1e-3", " task.paths.stretch_max=3")
    # A key of the YAML file given again as an override is what overrides are for.
    assert apply_overrides({"actor_lr": 0.001}, ["actor_lr=0.0005"]) == {"actor_lr": 0.0005}
