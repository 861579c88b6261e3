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
* ``wind_mps`` towards a uniformly random heading, plus gusts of RMS ``gust_mps`` per axis;
* for agents that observe through the realistic sensor, that sensor's own ``sensor_latency_steps``,
  ``pixel_noise_px``, ``range_noise_frac`` and ``dropout_prob`` (:func:`draw_sensor`; None keeps
  the :class:`~stabletracker.task.sensing.SensorConfig` value for every agent).

Every range is uniform (the delay uniform over its whole steps). Independent uniform draws almost
never stack the hard ends of every range on one agent (two steps of delay with a slow motor, weak
rotors and the sensor: about 1 agent in 200), yet that is the flight a real link, battery and
detector bring together; ``harsh_fraction`` of the agents (drawn at every start) therefore draw
every quantity from the harder half of its range (more delay, lag, mass, inertia, wind, sensor
latency, noise and dropout; less thrust), and observe through the sensor if the task has one.
A draw is a pure function of the agent's noise key and the control step of its (re)start
(:mod:`stabletracker.task.noise`, ``fork(key, RANDOMISATION_FORK)``), so a run meets the same
vehicle alone or in any batch and no generator is read. The default config varies nothing
(:attr:`RandomisationConfig.active` is False) and the task then runs the nominal physics bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker import records
from stabletracker.dynamics import AgentPlant
from stabletracker.errors import ConfigError
from stabletracker.task import noise
from stabletracker.task.sensing import MAX_SENSOR_STEPS, SensorConfig, SensorDraw

RANDOMISATION_FORK = 11  # noise.fork branch of the per-agent draws (1, 2: estimator; 3: perception mix; 7: gusts)
SENSOR_DRAW_FORK = 12  # noise.fork branch of the per-agent sensor draws
HARSH_FORK = 13  # noise.fork branch of the draw that makes an agent harsh (harsh_fraction)
# Which end of each lane of draw_world is the harder flight: +1 the top (more delay, mass,
# inertia, motor lag, wind, gusts), -1 the bottom (less thrust), 0 neither (the wind's heading).
WORLD_HARDER_END = (1, 1, 1, -1, 1, 1, 0, 1)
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
    # The realistic sensor's own parameters, per agent; None: the SensorConfig's for every agent.
    sensor_latency_steps: tuple[int, int] | None = None  # control steps (uniform over whole steps)
    pixel_noise_px: tuple[float, float] | None = None  # px, box-centre std
    range_noise_frac: tuple[float, float] | None = None  # -, range std relative to the range
    dropout_prob: tuple[float, float] | None = None  # -, missed-frame probability
    # Fraction of agents whose every draw comes from the harder half of its range (module docstring).
    harsh_fraction: float = 0.0  # -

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
        if self.sensor_latency_steps is not None:
            lo, hi = self.sensor_latency_steps
            if not (isinstance(lo, int) and isinstance(hi, int) and 0 <= lo <= hi <= MAX_SENSOR_STEPS):
                raise ConfigError(f"randomisation.sensor_latency_steps must be whole steps 0 <= lo <= hi <= "
                                  f"{MAX_SENSOR_STEPS}, got {self.sensor_latency_steps}")  # fmt: skip
        if not 0.0 <= self.harsh_fraction <= 1.0:  # `not (valid)`: NaN fails too
            raise ConfigError(f"randomisation.harsh_fraction must lie in [0, 1], got {self.harsh_fraction!r}")
        for name, hi_limit, unit in (("pixel_noise_px", 100.0, "px"), ("range_noise_frac", 1.0, ""),
                                     ("dropout_prob", 1.0, "")):  # fmt: skip
            if getattr(self, name) is not None:
                _check_range(name, getattr(self, name), 0.0, hi_limit, unit)

    @property
    def active(self) -> bool:
        """Whether anything varies (the default: nothing, the nominal task)."""
        return self != RandomisationConfig()

    @property
    def max_delay_steps(self) -> int:
        return self.command_delay_steps[1]

    @property
    def sensor_varies(self) -> bool:
        """Whether each sensing agent draws its own sensor (:func:`draw_sensor`)."""
        ranges = (self.sensor_latency_steps, self.pixel_noise_px, self.range_noise_frac, self.dropout_prob)
        return any(r is not None for r in ranges)

    def sensor_buffer(self, sensor: SensorConfig) -> SensorConfig:
        """``sensor`` with its frame buffer as long as the longest drawn latency (the simulator's
        command queue is raised the same way)."""
        if self.sensor_latency_steps is None or self.sensor_latency_steps[1] <= sensor.latency_steps:
            return sensor
        return dataclasses.replace(sensor, latency_steps=self.sensor_latency_steps[1])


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


def harsh_agents(cfg: RandomisationConfig, key: Tensor, step: Tensor) -> Tensor:
    """(N,) bool: the agents of stream ``key`` that draw from the harder halves at ``step``."""
    if cfg.harsh_fraction == 0.0:
        return torch.zeros_like(key, dtype=torch.bool)
    return noise.uniform(noise.fork(key, HARSH_FORK), step, 0, 1)[:, 0] < cfg.harsh_fraction


def _harder(u: Tensor, harsh: Tensor, harder_end: tuple[int, ...]) -> Tensor:
    """Uniforms ``u`` (N, L) with the rows of ``harsh`` agents moved into the harder half of each
    lane (+1: [0.5, 1), -1: (0, 0.5], 0: unchanged)."""
    end = torch.tensor(harder_end, dtype=u.dtype, device=u.device)
    moved = torch.where(end > 0, 0.5 + 0.5 * u, torch.where(end < 0, 0.5 * u, u))
    return torch.where(harsh.unsqueeze(-1), moved, u)


def draw_world(
    cfg: RandomisationConfig, airframe_motor_time_constant_s: float, key: Tensor, step: Tensor, dtype: torch.dtype
) -> AgentWorld:
    """(N agents) a world per agent from the agent's stream ``key`` (N,) int64 at control step
    ``step`` (N,) int64 (its (re)start); the motor lag is the airframe's unless ranged."""
    u = noise.uniform(noise.fork(key, RANDOMISATION_FORK), step, 0, 8)  # (N, 8) float64 in (0, 1)
    if cfg.harsh_fraction > 0.0:
        u = _harder(u, harsh_agents(cfg, key, step), WORLD_HARDER_END)

    def span(rng: tuple[float, float], lane: int) -> Tensor:
        return (rng[0] + (rng[1] - rng[0]) * u[:, lane]).to(dtype)

    d_lo, d_hi = cfg.command_delay_steps
    delay = (d_lo + torch.floor(u[:, 0] * (d_hi - d_lo + 1))).long().clamp(max=d_hi)
    tau = cfg.motor_time_constant_s or (airframe_motor_time_constant_s, airframe_motor_time_constant_s)
    plant = AgentPlant(span(cfg.mass_scale, 1), span(cfg.inertia_scale, 2), span(cfg.thrust_scale, 3),
                       span(tau, 4), delay)  # fmt: skip
    return AgentWorld(plant, span(cfg.wind_mps, 5), span((0.0, 2 * math.pi), 6), span(cfg.gust_mps, 7))


def draw_sensor(
    cfg: RandomisationConfig, sensor: SensorConfig, key: Tensor, step: Tensor, dtype: torch.dtype
) -> SensorDraw | None:
    """(N agents) each agent's own sensor from its stream ``key`` at control step ``step`` (its
    (re)start), the config's value where a range is None; None if nothing of the sensor varies.
    ``sensor`` must have the buffer of :meth:`RandomisationConfig.sensor_buffer`."""
    if not cfg.sensor_varies:
        return None
    u = noise.uniform(noise.fork(key, SENSOR_DRAW_FORK), step, 0, 4)  # (N, 4) float64 in (0, 1)
    if cfg.harsh_fraction > 0.0:  # later, noisier, more dropout: every lane's top is the harder end
        u = _harder(u, harsh_agents(cfg, key, step), (1, 1, 1, 1))
    lat = cfg.sensor_latency_steps or (sensor.latency_steps, sensor.latency_steps)
    if lat[1] > sensor.latency_steps:  # a shorter buffer would hand an agent another step's frame
        raise ValueError(f"sensor buffer of {sensor.latency_steps} steps is shorter than the drawn latency "
                         f"{lat[1]}: build the sensor with RandomisationConfig.sensor_buffer")  # fmt: skip
    latency = (lat[0] + torch.floor(u[:, 0] * (lat[1] - lat[0] + 1))).long().clamp(max=lat[1])

    def span(rng: tuple[float, float] | None, default: float, lane: int) -> Tensor:
        lo, hi = rng or (default, default)
        return lo + (hi - lo) * u[:, lane]

    pixel = span(cfg.pixel_noise_px, sensor.pixel_noise_px, 1).to(dtype)
    range_frac = span(cfg.range_noise_frac, sensor.range_noise_frac, 2).to(dtype)
    return SensorDraw(latency, pixel, range_frac, span(cfg.dropout_prob, sensor.dropout_prob, 3))
