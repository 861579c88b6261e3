"""Airframe and simulation parameters: typed, validated, with units in every name.

An :class:`Airframe` describes the vehicle (mass, inertia, rotors, drag, motor lag, the CTBR
command ranges and the body-rate controller gains); a :class:`SimConfig` describes the time
discretisation. Both load from YAML with strict keys (see :mod:`stabletracker.config`).
Built-in airframes live in ``stabletracker/configs/airframes/*.yaml``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stabletracker.config import from_dict, load_yaml
from stabletracker.errors import ConfigError

AIRFRAME_DIR = Path(__file__).resolve().parent.parent / "configs" / "airframes"

Vec3 = tuple[float, float, float]


def _positive(name: str, values: float | tuple[float, ...]) -> None:
    vals = values if isinstance(values, tuple) else (values,)
    if not all(math.isfinite(v) and v > 0 for v in vals):
        raise ConfigError(f"{name} must be positive and finite, got {values}")


def _non_negative(name: str, values: float | tuple[float, ...]) -> None:
    vals = values if isinstance(values, tuple) else (values,)
    if not all(math.isfinite(v) and v >= 0 for v in vals):
        raise ConfigError(f"{name} must be non-negative and finite, got {values}")


@dataclass(frozen=True)
class Airframe:
    """A quadrotor in X layout. Defaults: the VisFly airframe (docs/sources.md, VisFly).

    Rotor order (body FLU): 0 front-left, 1 rear-left, 2 rear-right, 3 front-right; rotors 0 and 2
    spin so that their reaction torque is +z, rotors 1 and 3 give -z.
    """

    name: str = "visfly"
    mass_kg: float = 0.46
    inertia_kgm2: Vec3 = (1.01e-3, 1.53e-3, 2.03e-3)  # diagonal of J, body axes
    arm_length_m: float = 0.075  # centre to rotor axis
    yaw_torque_coeff_m: float = 0.016  # reaction torque per unit rotor thrust (N m / N)
    max_thrust_per_rotor_n: float = 5.0
    motor_time_constant_s: float = 0.033  # first-order lag of rotor thrust; 0 disables the lag
    # Body-frame drag D = -(k_lin * v_b + k_quad * v_b * |v_b|), per axis.
    drag_lin_nspm: Vec3 = (0.005, 0.005, 0.00575)  # N s/m
    drag_quad_ns2pm2: Vec3 = (0.0031, 0.0031, 0.0092)  # N s^2/m^2
    # CTBR action mapping: u0 in [-1, 1] -> collective acceleration (u0 + 1)/2 * ctbr_max_acc_g * g,
    # u_{1..3} in [-1, 1] -> body-rate setpoint u * ctbr_max_rate_radps.
    ctbr_max_acc_g: float = 3.0
    ctbr_max_rate_radps: Vec3 = (3.0, 3.0, 3.0)
    # Rate controller: tau = J Kp (w_d - w) + w x J w - J Kd dw/dt.
    rate_kp_per_s: Vec3 = (60.0, 50.0, 55.0)
    rate_kd_s: Vec3 = (0.001, 0.001, 0.001)

    def __post_init__(self) -> None:
        _positive("mass_kg", self.mass_kg)
        _positive("inertia_kgm2", self.inertia_kgm2)
        _positive("arm_length_m", self.arm_length_m)
        _positive("yaw_torque_coeff_m", self.yaw_torque_coeff_m)  # > 0: the mixer inverts it
        _positive("max_thrust_per_rotor_n", self.max_thrust_per_rotor_n)
        _non_negative("motor_time_constant_s", self.motor_time_constant_s)
        _non_negative("drag_lin_nspm", self.drag_lin_nspm)
        _non_negative("drag_quad_ns2pm2", self.drag_quad_ns2pm2)
        _positive("ctbr_max_acc_g", self.ctbr_max_acc_g)
        _positive("ctbr_max_rate_radps", self.ctbr_max_rate_radps)
        _positive("rate_kp_per_s", self.rate_kp_per_s)
        _non_negative("rate_kd_s", self.rate_kd_s)

    def validate_against(self, gravity_mps2: float) -> None:
        """Checks that need gravity: the vehicle must be able to hover, by rotors and by CTBR range."""
        hover_n = self.mass_kg * gravity_mps2
        if 4 * self.max_thrust_per_rotor_n <= hover_n:
            raise ConfigError(
                f"airframe '{self.name}': total max thrust {4 * self.max_thrust_per_rotor_n:.3f} N "
                f"is not above hover thrust {hover_n:.3f} N"
            )
        if self.ctbr_max_acc_g <= 1.0:
            raise ConfigError(
                f"airframe '{self.name}': ctbr_max_acc_g = {self.ctbr_max_acc_g} cannot command hover (> 1 needed)"
            )

    def thrust_to_weight(self, gravity_mps2: float = 9.81) -> float:
        """Total rotor thrust over weight at ``gravity_mps2`` (pass SimConfig.gravity_mps2)."""
        return 4 * self.max_thrust_per_rotor_n / (self.mass_kg * gravity_mps2)

    def parameters(self) -> dict[str, Any]:
        """Every physical parameter (all fields but the name), JSON-ready."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "name"}

    def fingerprint(self) -> str:
        """SHA-256 of the parameters (canonical JSON): two airframes with the same fingerprint
        are the same vehicle, whatever their names or files."""
        text = json.dumps(self.parameters(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def record(self) -> dict[str, Any]:
        """What checkpoints store about the vehicle: name, parameters and fingerprint."""
        return {"name": self.name, "parameters": self.parameters(), "sha256": self.fingerprint()}

    def changes_since(self, record: dict[str, Any]) -> str | None:
        """None if this is the vehicle ``record`` (a :meth:`record`) describes, else the changed
        parameters as ``"key: then -> now; ..."``: what checkpoints and runs compare on load."""
        if self.fingerprint() == record["sha256"]:
            return None
        return "; ".join(self.differences(record["parameters"]))

    def differences(self, parameters: dict[str, Any]) -> list[str]:
        """``"key: stored -> now"`` for each parameter that differs from ``parameters``."""
        now = self.parameters()
        out = []
        for key in sorted(set(now) | set(parameters)):
            old, new = parameters.get(key), now.get(key)
            if json.dumps(old) != json.dumps(new):  # tuples and lists compare alike
                out.append(f"{key}: {old} -> {new}")
        return out

    @classmethod
    def from_yaml(cls, path: str | Path) -> Airframe:
        data = load_yaml(path)
        try:
            return from_dict(cls, data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    @classmethod
    def builtin(cls, name: str) -> Airframe:
        """A shipped airframe by name (see :func:`builtin_airframes`) or a path to a YAML file."""
        path = AIRFRAME_DIR / f"{name}.yaml"
        if path.is_file():
            return cls.from_yaml(path)
        if Path(name).suffix in (".yaml", ".yml"):
            return cls.from_yaml(name)
        raise ConfigError(f"unknown airframe '{name}' (built-in: {', '.join(builtin_airframes())})")


@dataclass(frozen=True)
class Plant:
    """How the vehicle that flies differs from the airframe its flight controller is set up for.

    The flight controller (the CTBR thrust map, the rate controller's inertia, the mixer) and
    every controller that reads :class:`~stabletracker.dynamics.quadrotor.Quadrotor` (the SO(3)
    baselines) keep the nominal airframe; only the rigid body and the rotors change. That is
    what makes a mass or inertia error felt: with the true mass in the thrust map as well, a
    collective-acceleration command would hide it. Defaults: no change (bit-identical physics).
    """

    mass_scale: float = 1.0  # true mass / airframe mass
    inertia_scale: float = 1.0  # true inertia / airframe inertia, every axis
    # Rotor thrust per unit of commanded thrust (battery sag, worn props): the thrust-to-weight
    # ratio and every command's effect scale by it, the thrust the controller asks for does not.
    thrust_scale: float = 1.0
    motor_time_constant_s: float | None = None  # the rotors' true lag; None: the airframe's

    def __post_init__(self) -> None:
        _positive("mass_scale", self.mass_scale)
        _positive("inertia_scale", self.inertia_scale)
        _positive("thrust_scale", self.thrust_scale)
        if self.motor_time_constant_s is not None:
            _non_negative("motor_time_constant_s", self.motor_time_constant_s)

    def validate_against(self, airframe: Airframe, gravity_mps2: float) -> None:
        """The true vehicle must still be able to hover on its rotors."""
        max_n = 4 * airframe.max_thrust_per_rotor_n * self.thrust_scale
        hover_n = airframe.mass_kg * self.mass_scale * gravity_mps2
        if max_n <= hover_n:
            raise ConfigError(
                f"perturbed vehicle cannot hover: max thrust {max_n:.3f} N (thrust_scale {self.thrust_scale:g}) "
                f"is not above its weight {hover_n:.3f} N (mass_scale {self.mass_scale:g})"
            )


def builtin_airframes() -> list[str]:
    return sorted(p.stem for p in AIRFRAME_DIR.glob("*.yaml"))


# The command queue holds this many steps at most: it is one tensor per step, so a typo (1e6) would
# take all memory; 100 steps (3 s at 33 Hz) is far past any link a drone flies on.
MAX_COMMAND_DELAY_STEPS = 100


@dataclass(frozen=True)
class SimConfig:
    """Time discretisation and world constants."""

    ctrl_dt_s: float = 0.03  # control period (the paper's onboard rate, 33 Hz)
    physics_dt_s: float = 0.005  # integrator sub-step
    gravity_mps2: float = 9.81
    command_delay_steps: int = 0  # FIFO delay of the command, in control steps
    # How saturations (action to [-1, 1], rotor thrust to [0, T_max]) pass gradients.
    # "hard" (default): plain clamp, zero gradient through a saturated rotor, so the gradient is
    # that of the physics the drone really flies. "straight_through": forward clamps, backward is
    # the identity. We measured straight-through to wreck BPTT training: policies learned to
    # push ever harder into saturated rotors (mean |Omega| doubled, the policy crashed), while
    # the hard clamp trained to tracking in the same 330 k steps (see docs/dynamics.md).
    saturation: str = "hard"

    def __post_init__(self) -> None:
        _positive("ctrl_dt_s", self.ctrl_dt_s)
        _positive("physics_dt_s", self.physics_dt_s)
        _positive("gravity_mps2", self.gravity_mps2)
        if not 0 <= self.command_delay_steps <= MAX_COMMAND_DELAY_STEPS:
            raise ConfigError(f"command_delay_steps must lie in 0..{MAX_COMMAND_DELAY_STEPS} control steps, "
                              f"got {self.command_delay_steps}")  # fmt: skip
        n = round(self.ctrl_dt_s / self.physics_dt_s)
        if n < 1 or abs(n * self.physics_dt_s - self.ctrl_dt_s) > 1e-9:
            raise ConfigError(
                f"ctrl_dt_s = {self.ctrl_dt_s} is not a whole multiple of physics_dt_s = {self.physics_dt_s}"
            )
        if self.saturation not in ("straight_through", "hard"):
            raise ConfigError(f"saturation must be 'straight_through' or 'hard', got '{self.saturation}'")

    @property
    def substeps(self) -> int:
        return round(self.ctrl_dt_s / self.physics_dt_s)
