"""Airframe / SimConfig: VisFly defaults (docs/sources.md), YAML loading, validation errors."""

import math
from pathlib import Path

import pytest
import torch

from stabletracker.dynamics import Airframe, Quadrotor, SimConfig, builtin_airframes
from stabletracker.errors import ConfigError


def test_defaults_are_the_visfly_airframe() -> None:
    af = Airframe()
    assert af.name == "visfly"
    assert af.mass_kg == 0.46
    assert af.inertia_kgm2 == (1.01e-3, 1.53e-3, 2.03e-3)
    assert af.arm_length_m == 0.075
    assert af.yaw_torque_coeff_m == 0.016
    assert af.max_thrust_per_rotor_n == 5.0
    assert af.motor_time_constant_s == 0.033
    assert af.drag_lin_nspm == (0.005, 0.005, 0.00575)
    assert af.drag_quad_ns2pm2 == (0.0031, 0.0031, 0.0092)
    assert af.rate_kp_per_s == (60.0, 50.0, 55.0)
    assert 2.0 <= af.ctbr_max_acc_g <= 3.0  # VisFly: max_acc 2-3 g (docs/sources.md)
    assert all(2.0 <= r <= 3.0 for r in af.ctbr_max_rate_radps)  # max_rate 2-3 rad/s
    # thrust-to-weight 4 * 5.0 / (0.46 * 9.81) = 20 / 4.5126 = 4.432 ("about 4.45")
    assert af.thrust_to_weight() == pytest.approx(20.0 / 4.5126, rel=1e-12)
    assert af.thrust_to_weight(gravity_mps2=1.62) == pytest.approx(20.0 / (0.46 * 1.62), rel=1e-12)  # the Moon


def test_sim_defaults() -> None:
    sim = SimConfig()
    assert (sim.ctrl_dt_s, sim.physics_dt_s, sim.gravity_mps2) == (0.03, 0.005, 9.81)
    assert sim.substeps == 6  # 30 ms / 5 ms
    assert SimConfig(physics_dt_s=0.0025).substeps == 12
    assert sim.command_delay_steps == 0
    assert sim.saturation == "hard"  # default chosen from the training measurement (params.py)


def test_builtin_yamls_load() -> None:
    assert set(builtin_airframes()) >= {"visfly", "tracker1kg"}
    # The shipped visfly.yaml must equal the dataclass defaults field for field.
    assert Airframe.builtin("visfly") == Airframe()
    big = Airframe.builtin("tracker1kg")
    assert big.name == "tracker1kg"
    assert big.mass_kg == 0.98
    assert big.inertia_kgm2 == (4.9e-3, 4.9e-3, 8.8e-3)
    assert big.max_thrust_per_rotor_n == 8.0
    # thrust-to-weight 32 / (0.98 * 9.81) = 3.329 ("about 3.3")
    assert big.thrust_to_weight() == pytest.approx(32.0 / 9.6138, rel=1e-12)
    for name in builtin_airframes():  # every shipped airframe builds a simulator that hovers
        af = Airframe.builtin(name)
        quad = Quadrotor(af, dtype=torch.float64)
        # hover: u0 = 2 g / (acc_g g) - 1 gives collective (u0 + 1)/2 * acc_g * g * m = m g
        assert quad.hover_thrust_n == pytest.approx(af.mass_kg * 9.81, rel=1e-15), name
        assert quad.hover_action[0].item() == pytest.approx(2.0 / af.ctbr_max_acc_g - 1.0, rel=1e-15), name
        s = quad.initial_state(1, pos_w=torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64))
        for _ in range(34):  # 1.02 s at the equilibrium command: float64 drift ~1e-13 m
            s = quad.step_ctbr(s, quad.hover_action[None])
        assert (s.pos_w[0] - torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)).abs().max().item() < 1e-9, name
        assert s.vel_w.abs().max().item() < 1e-9 and s.omega_b.abs().max().item() < 1e-9, name
        assert torch.allclose(s.motor_thrust_n, torch.full((1, 4), af.mass_kg * 9.81 / 4, dtype=torch.float64)), name


def test_builtin_accepts_a_yaml_path(tmp_path: Path) -> None:
    path = tmp_path / "light.yaml"
    path.write_text("name: light\nmass_kg: 0.3\n")
    af = Airframe.builtin(str(path))
    assert (af.name, af.mass_kg, af.inertia_kgm2) == ("light", 0.3, Airframe().inertia_kgm2)


def test_unknown_airframe_name() -> None:
    with pytest.raises(ConfigError, match=r"unknown airframe 'nosuch'.*visfly"):
        Airframe.builtin("nosuch")


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("mass_kgg: 0.5\n", r"unknown key 'mass_kgg'"),
        ("mass_kg: heavy\n", r"mass_kg: expected a number"),
        ("mass_kg: true\n", r"mass_kg: expected a number"),
        ("inertia_kgm2: [1.0e-3, 1.0e-3]\n", r"inertia_kgm2: expected 3 values"),
        ("drag_lin_nspm: 0.1\n", r"drag_lin_nspm: expected a list"),
        ("name: 7\n", r"name: expected a string"),
        ("mass_kg: -0.5\n", r"mass_kg must be positive"),
        ("- 1\n- 2\n", r"expected a mapping"),
        ("mass_kg: [\n", r"not valid YAML \(line"),
    ],
)
def test_bad_yaml_raises_config_error_naming_it(tmp_path: Path, text: str, pattern: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=pattern) as info:
        Airframe.from_yaml(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert "bad.yaml" in msg  # the file is named


def test_missing_yaml_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="config file not found"):
        Airframe.from_yaml(tmp_path / "none.yaml")


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"mass_kg": -0.46}, r"mass_kg must be positive"),
        ({"mass_kg": 0.0}, r"mass_kg must be positive"),
        ({"mass_kg": math.nan}, r"mass_kg must be positive and finite"),
        ({"inertia_kgm2": (1e-3, 0.0, 2e-3)}, r"inertia_kgm2 must be positive"),
        ({"inertia_kgm2": (1e-3, -1e-3, 2e-3)}, r"inertia_kgm2 must be positive"),
        ({"max_thrust_per_rotor_n": 0.0}, r"max_thrust_per_rotor_n must be positive"),
        ({"motor_time_constant_s": -0.01}, r"motor_time_constant_s must be non-negative"),
        ({"drag_lin_nspm": (0.0, -1.0, 0.0)}, r"drag_lin_nspm must be non-negative"),
        ({"yaw_torque_coeff_m": 0.0}, r"yaw_torque_coeff_m must be positive"),
        ({"ctbr_max_rate_radps": (3.0, 0.0, 3.0)}, r"ctbr_max_rate_radps must be positive"),
    ],
)
def test_invalid_airframe_values(kwargs: dict, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        Airframe(**kwargs)


def test_zero_drag_and_zero_motor_lag_are_allowed() -> None:
    af = Airframe(drag_lin_nspm=(0, 0, 0), drag_quad_ns2pm2=(0, 0, 0), motor_time_constant_s=0.0)
    assert Quadrotor(af).motor_alpha == 1.0  # tau = 0: the rotor follows its command at once


def test_max_thrust_below_hover() -> None:
    # 4 * 1.0 N = 4 N < hover 0.46 * 9.81 = 4.5126 N
    with pytest.raises(ConfigError, match=r"total max thrust 4.000 N is not above hover thrust 4.513 N"):
        Quadrotor(Airframe(max_thrust_per_rotor_n=1.0))
    # The check uses the simulator's gravity: on a 1.6 m/s^2 moon the same rotors hover.
    Quadrotor(Airframe(max_thrust_per_rotor_n=1.0), SimConfig(gravity_mps2=1.6))


@pytest.mark.parametrize("acc_g", [1.0, 0.5])
def test_ctbr_range_must_allow_hover(acc_g: float) -> None:
    with pytest.raises(ConfigError, match=r"ctbr_max_acc_g = .* cannot command hover"):
        Quadrotor(Airframe(ctbr_max_acc_g=acc_g))


def test_ctrl_dt_must_be_a_multiple_of_physics_dt() -> None:
    # 0.03 / 0.007 = 4.29: not whole
    with pytest.raises(
        ConfigError, match=r"ctrl_dt_s = 0.03 is not a whole multiple of physics_dt_s = 0.007"
    ):
        SimConfig(ctrl_dt_s=0.03, physics_dt_s=0.007)
    # physics step longer than the control step: round(0.3) = 0 sub-steps
    with pytest.raises(ConfigError, match="not a whole multiple"):
        SimConfig(ctrl_dt_s=0.003, physics_dt_s=0.01)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"command_delay_steps": -1}, r"command_delay_steps must lie in 0..100 control steps"),
        ({"saturation": "soft"}, r"saturation must be 'straight_through' or 'hard', got 'soft'"),
        ({"physics_dt_s": 0.0}, r"physics_dt_s must be positive"),
        ({"gravity_mps2": -9.81}, r"gravity_mps2 must be positive"),
    ],
)
def test_invalid_sim_values(kwargs: dict, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        SimConfig(**kwargs)
