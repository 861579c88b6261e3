"""A second, independent simulator: our airframe flown in RotorPy (``pip install rotorpy``).

RotorPy (github.com/spencerfolk/rotorpy) integrates its own rigid-body model with scipy's RK45
and adds an aerodynamic model ours lacks: rotor drag (the H force, linear in each rotor's airspeed
and scaled by its speed), induced inflow (the vertical counterpart), translational lift and blade
flapping, on top of parasitic frame drag; its motors lag in rotor *speed*, ours in thrust. It
is numpy and per vehicle, not batched and not differentiable: evaluation in RotorPy is a Python
loop over the runs, fine outside training (a 30 s run takes seconds).

What stays ours: the policy, the CTBR action mapping (:meth:`Quadrotor.ctbr_command`) and, by
default, our body-rate controller and mixer, run at every physics sub-step (``physics_dt_s``, as a
flight controller's rate loop would) on RotorPy's state; their rotor thrusts go to RotorPy as
``cmd_motor_speeds``. Then the gap measured is that of the physics alone. With
``rates=rotorpy`` RotorPy's own ``cmd_ctbr`` P rate loop (gain ``k_w`` = our Kp per axis, no
gyroscopic or D term) and its mixer run instead, at the same sub-step rate.

Frames: RotorPy's world is z up (gravity -z) and its body z is the thrust axis, as our world ENU
and body FLU; its quaternion is scipy's (x, y, z, w), body -> world, ours (w, x, y, z); body
rates are body-frame in both. Rotors are placed in our order (front-left, rear-left,
rear-right, front-right; spin +, -, +, -), so the rotor thrusts need no reordering.

Parameters (:func:`rotorpy_params`): mass, inertia, arm, motor time constant, max rotor thrust
and the yaw torque per unit thrust are our airframe's. The thrust coefficient ``k_eta`` and
the rotor aerodynamic coefficients (``k_d``, ``k_z``, ``k_h``, ``k_flap``) are RotorPy's for its
0.5 kg AscTec Hummingbird, whose hover rotor speed (469 rad/s) is close to ours with that
``k_eta`` (450 rad/s), so the rotor-speed-scaled terms keep their size. The frame (parasitic)
drag ``c_D`` is our quadratic drag; our linear drag has no RotorPy counterpart (rotor drag is
RotorPy's linear term). ``aero=off`` turns every aerodynamic term off (the equivalence test
against our simulator with zero drag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from stabletracker.config import apply_overrides, from_dict, parse_spec
from stabletracker.dynamics.params import Airframe
from stabletracker.dynamics.quadrotor import Quadrotor
from stabletracker.dynamics.state import AgentPlant, QuadState
from stabletracker.errors import ConfigError

SIM_NAMES = ("ours", "rotorpy")
RATE_CONTROLLERS = ("ours", "rotorpy")
# RotorPy's own state vector: x (3), v (3), q xyzw (4), w (3), wind (3), rotor speeds (4).
STATE_DIM = 20


@dataclass(frozen=True)
class RotorPyConfig:
    """How our airframe is flown in RotorPy (module docstring)."""

    aero: bool = True  # RotorPy's aerodynamics (frame drag, rotor drag, inflow, lift, flapping)
    rates: str = "ours"  # body-rate controller + mixer: ours, or RotorPy's cmd_ctbr

    def __post_init__(self) -> None:
        if self.rates not in RATE_CONTROLLERS:
            raise ConfigError(f"rotorpy rates must be one of {', '.join(RATE_CONTROLLERS)}, got '{self.rates}'")

    @property
    def spec(self) -> str:
        """The ``--sim`` text that gives this config."""
        return f"rotorpy,aero={'on' if self.aero else 'off'},rates={self.rates}"


def parse_sim(text: str | None) -> RotorPyConfig | None:
    """``--sim`` text -> None for our simulator ("ours" or None), else the RotorPy config.
    ``rotorpy[,aero=on|off][,rates=ours|rotorpy]``; one-line errors."""
    if text is None:
        return None
    name, items = parse_spec(text, "--sim", SIM_NAMES, optionless=("ours",))
    if name == "ours":
        return None
    _rotorpy()  # not installed: fail now, before any policy is loaded
    # aero=on/off reads as a YAML boolean; rates=ours/rotorpy as a string
    return from_dict(RotorPyConfig, apply_overrides({}, items))


def _rotorpy() -> Any:
    """(RotorPy's vehicle module, its Hummingbird params), or a one-line error saying how to install it."""
    try:
        from rotorpy.vehicles import hummingbird_params, multirotor
    except ImportError:
        raise ConfigError("--sim rotorpy needs the rotorpy package: pip install 'stabletracker[rotorpy]'") from None
    return multirotor, hummingbird_params.quad_params


# ----------------------------------------------------------------- conversions (numpy, float64)
def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Quaternion (..., 4) from our (w, x, y, z) to RotorPy's / scipy's (x, y, z, w); same rotation."""
    return np.concatenate((q[..., 1:], q[..., :1]), axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Quaternion (..., 4) from RotorPy's (x, y, z, w) to our (w, x, y, z)."""
    return np.concatenate((q[..., 3:], q[..., :3]), axis=-1)


def to_rotorpy(state: QuadState, k_eta: float) -> np.ndarray:
    """(N, 20) RotorPy state vectors of our states: world ENU = RotorPy's z-up world, body FLU =
    its body; rotor speed sqrt(T / k_eta) rad/s of each rotor thrust T (the motor-lag state); no wind."""
    s = np.zeros((state.num_agents, STATE_DIM))
    s[:, 0:3] = state.pos_w.double().cpu().numpy()
    s[:, 3:6] = state.vel_w.double().cpu().numpy()
    s[:, 6:10] = wxyz_to_xyzw(state.quat_wxyz.double().cpu().numpy())
    s[:, 10:13] = state.omega_b.double().cpu().numpy()
    s[:, 16:20] = np.sqrt(np.clip(state.motor_thrust_n.double().cpu().numpy(), 0.0, None) / k_eta)
    return s


def from_rotorpy(s: np.ndarray, like: QuadState, k_eta: float) -> QuadState:
    """Our state of (N, 20) RotorPy state vectors; drag, queue, dtype and device from ``like``."""

    def t(x: np.ndarray) -> Tensor:
        return torch.from_numpy(np.ascontiguousarray(x)).to(like.pos_w.device, like.pos_w.dtype)

    return like._replace(
        pos_w=t(s[:, 0:3]),
        vel_w=t(s[:, 3:6]),
        quat_wxyz=t(xyzw_to_wxyz(s[:, 6:10])),
        omega_b=t(s[:, 10:13]),
        motor_thrust_n=t(k_eta * s[:, 16:20] ** 2),
    )


def _as_dict(s: np.ndarray) -> dict[str, np.ndarray]:
    return {"x": s[0:3], "v": s[3:6], "q": s[6:10], "w": s[10:13], "wind": s[13:16], "rotor_speeds": s[16:20]}


def _as_vector(d: dict[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([d[k] for k in ("x", "v", "q", "w", "wind", "rotor_speeds")])


# ----------------------------------------------------------------- parameters
def rotorpy_params(airframe: Airframe, aero: bool = True) -> dict[str, Any]:
    """RotorPy's ``quad_params`` for our airframe (module docstring). Rotors in our order."""
    if airframe.motor_time_constant_s <= 0:
        raise ConfigError(f"airframe '{airframe.name}': RotorPy needs a motor time constant > 0 s")
    _, ref = _rotorpy()
    k_eta = ref["k_eta"]  # N/(rad/s)^2
    a = airframe.arm_length_m / math.sqrt(2.0)
    jx, jy, jz = airframe.inertia_kgm2
    cd = airframe.drag_quad_ns2pm2 if aero else (0.0, 0.0, 0.0)
    rotor_aero = {k: ref.get(k, 0.0) if aero else 0.0 for k in ("k_d", "k_z", "k_h", "k_flap")}
    return {
        "mass": airframe.mass_kg, "Ixx": jx, "Iyy": jy, "Izz": jz, "Ixy": 0.0, "Iyz": 0.0, "Ixz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {
            "r1": np.array([a, a, 0.0]), "r2": np.array([-a, a, 0.0]),
            "r3": np.array([-a, -a, 0.0]), "r4": np.array([a, -a, 0.0]),
        },
        "rotor_directions": np.array([1, -1, 1, -1]),
        "rI": np.zeros(3),
        "c_Dx": cd[0], "c_Dy": cd[1], "c_Dz": cd[2],
        "k_eta": k_eta,
        "k_m": airframe.yaw_torque_coeff_m * k_eta,  # k_m / k_eta = our reaction torque per unit thrust
        **rotor_aero,
        "tau_m": airframe.motor_time_constant_s,
        "rotor_speed_min": 0.0,
        "rotor_speed_max": math.sqrt(airframe.max_thrust_per_rotor_n / k_eta),  # max thrust is ours
        "motor_noise_std": 0.0,
        "k_w": np.array(airframe.rate_kp_per_s),  # RotorPy's cmd_ctbr P gain, per axis (rates=rotorpy)
    }  # fmt: skip


class RotorPyQuadrotor:
    """Our :class:`Quadrotor`'s CTBR step flown in RotorPy; every other attribute (hover action,
    initial state, airframe constants the baselines read) is the wrapped quadrotor's."""

    def __init__(
        self, base: Quadrotor, cfg: RotorPyConfig | None = None, integrator_kwargs: dict[str, Any] | None = None
    ) -> None:
        """``integrator_kwargs``: for ``scipy.integrate.solve_ivp``; default RotorPy's own (RK45,
        rtol 1e-3). Over 5 ms sub-steps that is already tight: rtol 1e-10 left the equivalence
        test's differences unchanged to three digits."""
        self.base, self.cfg = base, cfg or RotorPyConfig()
        multirotor, _ = _rotorpy()
        params = rotorpy_params(base.airframe, self.cfg.aero)
        self.k_eta = params["k_eta"]
        abstraction = "cmd_motor_speeds" if self.cfg.rates == "ours" else "cmd_ctbr"
        self.vehicle = multirotor.Multirotor(params, control_abstraction=abstraction, aero=self.cfg.aero,
                                              integrator_kwargs=integrator_kwargs)
        # RotorPy fixes g = 9.81; ours is a SimConfig value.
        self.vehicle.g = base.gravity_mps2
        self.vehicle.weight = np.array([0.0, 0.0, -base.airframe.mass_kg * base.gravity_mps2])

    def __getattr__(self, name: str) -> Any:
        if name == "base":  # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.base, name)

    def step_ctbr(
        self, state: QuadState, action: Tensor, wind_w: Tensor | None = None, plant: AgentPlant | None = None
    ) -> QuadState:
        """One control step of CTBR actions (N, 4) in [-1, 1]: ``substeps`` RotorPy steps of
        ``physics_dt_s``, the rate loop re-run before each. A non-finite agent is not stepped.
        Our wind and per-agent vehicles are not carried over (``--perturb`` is refused with
        ``--sim rotorpy``, and evaluation never randomises)."""
        if wind_w is not None or plant is not None:
            raise ConfigError("RotorPy runs take no wind or per-agent vehicles from our task (--perturb is for ours)")
        thrust_n, omega_des, queue = self.base.ctbr_command(state, action.to(state.pos_w.dtype))
        s = to_rotorpy(state, self.k_eta)
        thrust_np, omega_np = thrust_n.double().cpu().numpy(), omega_des.double().cpu().numpy()
        alive = np.isfinite(s).all(axis=1) & np.isfinite(thrust_np) & np.isfinite(omega_np).all(axis=1)
        # Our rate controller reads the float64 RotorPy state (the constants adopt its dtype).
        like = state.to(device="cpu", dtype=torch.float64)
        thrust_64, omega_64 = torch.from_numpy(thrust_np), torch.from_numpy(omega_np)
        for _ in range(self.base.substeps):
            if self.cfg.rates == "ours":
                rotor_n = self.base.rate_controller(from_rotorpy(s, like, self.k_eta), thrust_64, omega_64).numpy()
                controls = [{"cmd_motor_speeds": np.sqrt(r / self.k_eta)} for r in rotor_n]
            else:
                controls = [{"cmd_thrust": f, "cmd_w": w} for f, w in zip(thrust_np, omega_np, strict=True)]
            for i in np.flatnonzero(alive):
                s[i] = _as_vector(self.vehicle.step(_as_dict(s[i].copy()), controls[i], self.base.dt_s))
        return from_rotorpy(s, state, self.k_eta)._replace(cmd_queue=queue)
