"""Perturbed evaluation (``eval --perturb KEY=VALUE``): the simulated vehicle and world differ
from what the policy was told; its observation, its task configuration and its airframe check do
not change.

Keys (each defaults to "no change"):

* ``mass_scale``, ``inertia_scale``: true mass / inertia over the airframe's. The flight
  controller (CTBR thrust map, rate loop) and the SO(3) baselines keep the airframe's values
  (:class:`~stabletracker.dynamics.Plant`), so a heavier drone falls short of the commanded
  acceleration and a stiffer one turns slower than commanded.
* ``thrust_scale``: rotor thrust per unit commanded (0.8: thrust-to-weight -20 %, and every
  command gives 20 % less thrust, as with a sagging battery).
* ``motor_time_constant_s``: the rotors' true first-order lag.
* ``command_delay_steps``: commands reach the vehicle this many control steps late (the
  simulator's FIFO; the policy is not told).
* ``wind_mps``, ``wind_dir_deg``, ``gust_mps``: constant horizontal wind towards heading
  ``wind_dir_deg`` (0: +x) plus gusts of RMS ``gust_mps`` per axis (:mod:`stabletracker.task.wind`);
  the drag acts on the velocity relative to the air.
* ``camera_pitch_deg``: the camera is mounted this much more pitched up than configured. The
  image metrics (and a realistic sensor's detector) use the true, tilted camera; no policy
  observes the camera (the observation is the relative target position), so this moves the
  target in the image without changing any flight.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from stabletracker.config import apply_overrides, from_dict
from stabletracker.dynamics import Plant
from stabletracker.errors import ConfigError
from stabletracker.task import TaskConfig
from stabletracker.task.randomisation import MAX_DELAY_STEPS, MAX_MOTOR_TIME_CONSTANT_S, MAX_WIND_MPS, SCALE_LIMITS
from stabletracker.task.wind import WindConfig


@dataclass(frozen=True)
class Perturbation:
    """What differs in the simulated world; see the module docstring for each key."""

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    thrust_scale: float = 1.0
    motor_time_constant_s: float | None = None  # None: the airframe's
    command_delay_steps: int | None = None  # None: the simulator configuration's
    wind_mps: float = 0.0
    wind_dir_deg: float = 0.0
    gust_mps: float = 0.0
    camera_pitch_deg: float = 0.0  # mount pitch error, deg, positive up

    def __post_init__(self) -> None:
        # The physical bounds of training's randomisation (task/randomisation.py): beyond them the
        # vehicle is no quadrotor the controller can fly, and 1e6 m/s of wind is a typo.
        for name in ("wind_mps", "gust_mps"):  # checked here so that the message names the key
            if not 0 <= getattr(self, name) <= MAX_WIND_MPS:
                raise ConfigError(f"{name} must lie in [0, {MAX_WIND_MPS:g}] m/s, got {getattr(self, name)}")
        if not math.isfinite(self.wind_dir_deg):
            raise ConfigError(f"wind_dir_deg must be a finite angle in deg, got {self.wind_dir_deg}")
        self.plant()  # validates the vehicle's keys first: "cannot hover" says more than a range
        self.wind()
        for name in ("mass_scale", "inertia_scale", "thrust_scale"):
            if not SCALE_LIMITS[0] <= getattr(self, name) <= SCALE_LIMITS[1]:
                raise ConfigError(f"{name} must lie in [{SCALE_LIMITS[0]:g}, {SCALE_LIMITS[1]:g}], got "
                                  f"{getattr(self, name)}")  # fmt: skip
        tau = self.motor_time_constant_s
        if tau is not None and not 0 <= tau <= MAX_MOTOR_TIME_CONSTANT_S:
            raise ConfigError(f"motor_time_constant_s must lie in [0, {MAX_MOTOR_TIME_CONSTANT_S:g}] s, got {tau}")
        delay = self.command_delay_steps
        if delay is not None and not 0 <= delay <= MAX_DELAY_STEPS:
            raise ConfigError(f"command_delay_steps must lie in 0..{MAX_DELAY_STEPS} control steps, got {delay}")
        if not abs(self.camera_pitch_deg) < 90:
            raise ConfigError(f"camera_pitch_deg must lie in (-90, 90) deg, got {self.camera_pitch_deg}")

    @classmethod
    def from_items(cls, items: list[str] | None) -> Perturbation:
        """``["key=value", ...]`` (the CLI's repeated ``--perturb``); one-line errors."""
        try:
            return from_dict(cls, apply_overrides({}, list(items or [])))
        except ConfigError as exc:
            raise ConfigError(f"--perturb: {exc}") from None

    def changes(self) -> dict[str, Any]:
        """The keys that differ from no perturbation (what eval.json records)."""
        base = Perturbation()
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) != getattr(base, f.name)}  # fmt: skip

    def label(self) -> str:
        return ", ".join(f"{k}={v:g}" for k, v in self.changes().items()) or "nominal"

    def plant(self) -> Plant:
        return Plant(self.mass_scale, self.inertia_scale, self.thrust_scale, self.motor_time_constant_s)

    def wind(self) -> WindConfig:
        return WindConfig(self.wind_mps, self.wind_dir_deg, self.gust_mps)

    def task_config(self, cfg: TaskConfig) -> TaskConfig:
        """The evaluation's task configuration with the true command delay and camera mount."""
        sim = cfg.sim
        if self.command_delay_steps is not None:
            sim = dataclasses.replace(sim, command_delay_steps=self.command_delay_steps)
        pitch = cfg.camera.mount_pitch_deg + self.camera_pitch_deg
        try:
            camera = dataclasses.replace(cfg.camera, mount_pitch_deg=pitch)
        except ConfigError as exc:
            raise ConfigError(f"--perturb camera_pitch_deg: {exc}") from None
        return dataclasses.replace(cfg, sim=sim, camera=camera)
