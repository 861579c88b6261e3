"""The policy's CTBR action <-> PX4's SET_ATTITUDE_TARGET (normalised thrust, body rates).

The policy's collective command u0 in [-1, 1] means a thrust of ``(u0 + 1) / 2 * m * a_max`` N
with a_max = ``ctbr_max_acc_g * g`` (dynamics/actuation.py, the simulator's own map); u1..3 mean body rates (FLU)
``u * ctbr_max_rate_radps``. PX4 takes thrust normalised to [0, 1] of its full throttle, which
on a real vehicle is not known in newtons. We calibrate the map at one point, hover, and assume
it linear through zero (PX4 linearises its own thrust curve with THR_MDL_FAC):

    thrust_norm = hover_throttle * thrust_n / (m g)

``hover_throttle`` is what the vehicle needs to hover: PX4's MPC_THR_HOVER (or the hover-thrust
estimator's value after a flight). Its default here is the airframe's own, 1 / thrust-to-weight
(the VisFly airframe: 4.51 N / 20 N = 0.226), which is exact for our simulator. Rates are sent
FRD, clipped to the airframe's ``ctbr_max_rate_radps``; thrust clipped to [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stabletracker.deploy.frames import frd_flu
from stabletracker.dynamics import Airframe
from stabletracker.dynamics.actuation import collective_command, collective_thrust_n
from stabletracker.errors import ConfigError


@dataclass(frozen=True)
class ThrustMap:
    """Maps between the policy's action and PX4's normalised thrust + FRD body rates."""

    mass_kg: float
    gravity_mps2: float
    max_acc_mps2: float  # collective acceleration at u0 = +1
    max_rate_radps: tuple[float, float, float]  # |body rate| at |u| = 1, per FLU axis
    hover_throttle: float  # normalised thrust that hovers (0, 1]

    def __post_init__(self) -> None:
        if not 0 < self.hover_throttle <= 1:
            raise ConfigError(f"hover throttle must lie in (0, 1], got {self.hover_throttle}")

    @classmethod
    def for_airframe(cls, airframe: Airframe, gravity_mps2: float, hover_throttle: float | None = None) -> ThrustMap:
        """The map of ``airframe``; ``hover_throttle`` None: 1 / its thrust-to-weight."""
        hover = 1.0 / airframe.thrust_to_weight(gravity_mps2) if hover_throttle is None else hover_throttle
        return cls(airframe.mass_kg, gravity_mps2, airframe.ctbr_max_acc_g * gravity_mps2,
                   tuple(airframe.ctbr_max_rate_radps), float(hover))  # fmt: skip

    def setpoint(self, action: np.ndarray) -> tuple[float, np.ndarray]:
        """CTBR action (4,) -> (normalised thrust in [0, 1], FRD body rates (3,) rad/s)."""
        u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        thrust_n = collective_thrust_n(u[0], self.mass_kg, self.max_acc_mps2)
        thrust = min(max(self.hover_throttle * thrust_n / (self.mass_kg * self.gravity_mps2), 0.0), 1.0)
        return thrust, frd_flu(u[1:] * np.asarray(self.max_rate_radps))

    def action(self, thrust: float, rates_frd_radps: np.ndarray) -> np.ndarray:
        """The inverse (what our stand-in vehicle flies): (normalised thrust, FRD rates) -> (4,)
        CTBR action, clipped to [-1, 1] (NaN stays NaN)."""
        thrust_n = thrust / self.hover_throttle * self.mass_kg * self.gravity_mps2
        u0 = collective_command(thrust_n, self.mass_kg, self.max_acc_mps2)
        rates = frd_flu(np.asarray(rates_frd_radps, dtype=np.float64)) / np.asarray(self.max_rate_radps)
        return np.clip(np.concatenate(([u0], rates)), -1.0, 1.0)

