"""Per-agent real-flight variation for training: each agent flies its own vehicle in its own wind.

What real flight varies and a policy is never told (the same keys as ``eval --perturb``,
evaluation/perturb.py, and through the same simulator inputs: :class:`~stabletracker.dynamics.AgentPlant`
for the vehicle, :func:`~stabletracker.task.wind.agent_wind_velocity` for the air):

* ``command_delay_steps``: commands reach the vehicle 0-2 control steps late (a companion
  computer's serial/UDP link and PX4's rate loop add tens of milliseconds);
* ``motor_time_constant_s``: the rotors' first-order lag;
* ``thrust_scale``: rotor thrust per unit commanded (battery sag, worn or different props);
* ``mass_scale``, ``inertia_scale``: the true vehicle against the airframe the flight controller
  (the CTBR thrust map, the rate loop) is set up for (a payload, a different battery);
* ``wind_mps`` towards a uniformly random heading, plus gusts of RMS ``gust_mps`` per axis.

Every range is uniform (the delay uniform over its whole steps). A draw is a pure function of
the agent's noise key and the control step of its (re)start (:mod:`stabletracker.task.noise`,
``fork(key, RANDOMISATION_FORK)``), so a run meets the same vehicle alone or in any batch and
no generator is read. The default config varies nothing (:attr:`RandomisationConfig.active` is
False) and the task then runs the nominal physics bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker import records
from stabletracker.dynamics import AgentPlant
from stabletracker.errors import ConfigError
from stabletracker.task import noise

RANDOMISATION_FORK = 11  # noise.fork branch of the per-agent draws (1, 2: estimator; 3: perception mix; 7: gusts)
# Largest values a config may ask for: beyond them the vehicle model stops being a quadrotor
# that the controller can fly (or the queue a sensible link), and a typo is caught at the door.
MAX_DELAY_STEPS = 10
MAX_MOTOR_TIME_CONSTANT_S = 0.5
SCALE_LIMITS = (0.25, 4.0)
MAX_WIND_MPS = 20.0


@dataclass(frozen=True)
class RandomisationConfig:
    """Uniform ranges ``(lo, hi)`` drawn per agent at every (re)start; see the module docstring.

    ``motor_time_constant_s`` None keeps the airframe's lag. The simulator's command queue is
    made as long as ``command_delay_steps[1]`` (SimConfig.command_delay_steps is raised to it).
    """

    command_delay_steps: tuple[int, int] = (0, 0)  # control steps (30 ms each)
    motor_time_constant_s: tuple[float, float] | None = None  # s
    thrust_scale: tuple[float, float] = (1.0, 1.0)  # -
    mass_scale: tuple[float, float] = (1.0, 1.0)  # -
    inertia_scale: tuple[float, float] = (1.0, 1.0)  # -, every axis
    wind_mps: tuple[float, float] = (0.0, 0.0)  # m/s, mean wind, horizontal, random heading
    gust_mps: tuple[float, float] = (0.0, 0.0)  # m/s, gust RMS per axis

    def __post_init__(self) -> None:
        lo, hi = self.command_delay_steps
        if not (isinstance(lo, int) and isinstance(hi, int) and 0 <= lo <= hi <= MAX_DELAY_STEPS):
            raise ConfigError(f"randomisation.command_delay_steps must be whole steps 0 <= lo <= hi <= "
                              f"{MAX_DELAY_STEPS}, got {self.command_delay_steps}")  # fmt: skip
        if self.motor_time_constant_s is not None:
            _check_range("motor_time_constant_s", self.motor_time_constant_s, 0.0, MAX_MOTOR_TIME_CONSTANT_S, "s")
        for name in ("thrust_scale", "mass_scale", "inertia_scale"):
            _check_range(name, getattr(self, name), *SCALE_LIMITS, "")
        for name in ("wind_mps", "gust_mps"):
            _check_range(name, getattr(self, name), 0.0, MAX_WIND_MPS, "m/s")

    @property
    def active(self) -> bool:
        """Whether anything varies (the default: nothing, the nominal task)."""
        return self != RandomisationConfig()

    @property
    def max_delay_steps(self) -> int:
        return self.command_delay_steps[1]


def _check_range(name: str, rng: tuple[float, float], lo_limit: float, hi_limit: float, unit: str) -> None:
    lo, hi = (float(v) for v in rng)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo_limit <= lo <= hi <= hi_limit):
        raise ConfigError(f"randomisation.{name} must be a range {lo_limit:g} <= lo <= hi <= {hi_limit:g}"
                          f"{' ' + unit if unit else ''}, got {tuple(rng)}")  # fmt: skip


class AgentWorld(NamedTuple):
    """Each agent's drawn vehicle and wind, (N,) each: what the simulator is given, never the policy."""

    plant: AgentPlant
    wind_mps: Tensor  # (N,) mean wind speed
    wind_dir_rad: Tensor  # (N,) heading the wind blows towards (0: +x east)
    gust_mps: Tensor  # (N,) gust RMS per axis

    def where(self, mask: Tensor, other: AgentWorld) -> AgentWorld:
        """Per agent: ``other`` where ``mask`` (N,) is true, else self."""
        return records.select_rows(mask, other, self)


def draw_world(
    cfg: RandomisationConfig, airframe_motor_time_constant_s: float, key: Tensor, step: Tensor, dtype: torch.dtype
) -> AgentWorld:
    """(N agents) a world per agent from the agent's stream ``key`` (N,) int64 at control step
    ``step`` (N,) int64 (its (re)start); the motor lag is the airframe's unless ranged."""
    u = noise.uniform(noise.fork(key, RANDOMISATION_FORK), step, 0, 8)  # (N, 8) float64 in (0, 1)

    def span(rng: tuple[float, float], lane: int) -> Tensor:
        return (rng[0] + (rng[1] - rng[0]) * u[:, lane]).to(dtype)

    d_lo, d_hi = cfg.command_delay_steps
    delay = (d_lo + torch.floor(u[:, 0] * (d_hi - d_lo + 1))).long().clamp(max=d_hi)
    tau = cfg.motor_time_constant_s or (airframe_motor_time_constant_s, airframe_motor_time_constant_s)
    plant = AgentPlant(span(cfg.mass_scale, 1), span(cfg.inertia_scale, 2), span(cfg.thrust_scale, 3),
                       span(tau, 4), delay)  # fmt: skip
    return AgentWorld(plant, span(cfg.wind_mps, 5), span((0.0, 2 * math.pi), 6), span(cfg.gust_mps, 7))

