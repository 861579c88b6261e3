"""``Perturbation`` beyond what test_perturb.py pins: the bounds of every range are themselves
accepted and the camera's +-90 deg is refused with its one line, the label that names a
perturbation (benchmarks/robustness.py keys its cache and its rows by it), and the wind it hands
the simulator carries every wind key."""

import pytest

from stabletracker.errors import ConfigError
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.task.wind import WindConfig


@pytest.mark.parametrize(
    "kw",
    [
        {"mass_scale": 0.25},
        {"inertia_scale": 0.25},
        {"thrust_scale": 0.25},
        {"mass_scale": 4.0, "inertia_scale": 4.0, "thrust_scale": 4.0},
        {"motor_time_constant_s": 0.0},  # an ideal rotor: no lag at all
        {"motor_time_constant_s": 0.5},
        {"camera_pitch_deg": 89.5},
        {"camera_pitch_deg": -89.5},
    ],
)
def test_the_closed_ends_of_the_vehicle_ranges_are_accepted(kw) -> None:
    # [0.25, 4] and [0, 0.5] s are closed: the ends are vehicles the project promises to fly.
    p = Perturbation(**kw)
    assert all(getattr(p, k) == v for k, v in kw.items())


@pytest.mark.parametrize("pitch", [90.0, -90.0, 90.5])
def test_a_camera_pitch_error_of_90_deg_or_more_is_refused_in_one_line(pitch: float) -> None:
    # The open interval (-90, 90): at 90 deg the camera looks straight up or down.
    with pytest.raises(ConfigError) as info:
        Perturbation(camera_pitch_deg=pitch)
    assert str(info.value) == f"camera_pitch_deg must lie in (-90, 90) deg, got {pitch}"


def test_the_label_names_each_changed_key_or_says_nominal() -> None:
    assert Perturbation().label() == "nominal"
    assert Perturbation(command_delay_steps=2).label() == "command_delay_steps=2"
    # Several keys: in field order, ", " between them, values in %g.
    assert Perturbation(mass_scale=1.2, wind_mps=3.0).label() == "mass_scale=1.2, wind_mps=3"
    assert Perturbation.from_items(["gust_mps=1.5", "thrust_scale=0.8"]).label() == "thrust_scale=0.8, gust_mps=1.5"


def test_the_wind_carries_speed_direction_and_gusts() -> None:
    p = Perturbation(wind_mps=3.0, wind_dir_deg=90.0, gust_mps=1.5)
    assert p.wind() == WindConfig(speed_mps=3.0, direction_deg=90.0, gust_mps=1.5)
    # Gusts alone, in calm mean air: still gusts (the simulator's wind is not calm).
    gusty = Perturbation(gust_mps=0.7).wind()
    assert gusty == WindConfig(0.0, 0.0, 0.7) and not gusty.calm
