"""The batched tracking task: S scenes (one target each) x A agents, on the differentiable dynamics.

Agent ``i`` belongs to scene ``i // A``. The step is pure over a :class:`TaskState` record; the
task object holds constants, the target tables and the random-path generator used to re-draw
them. Observation and reward carry the autograd graph (for BPTT); :meth:`TrackingTask.cut`
detaches a state between windows. Terminated agents (crash below ground, too far from the
target, non-finite state) and truncated ones (time limit, target re-draw) are reset in place of
the old ones by masked selects; the observation before the reset is returned as ``final_obs``.

Observation (16 numbers, paper Sec. III-A, heading frame H = world rotated by the drone's yaw):
``[v_H (3), q_W (4), Omega_B (3), p^t_H (3), v^t_H (3)]`` with Gaussian noise on the relative
target position and velocity. With ``TaskConfig.obs_distance`` two numbers follow (18 in all):
the agent's desired distance d (m) and the range error |p^t_H| - d (m, from the noisy relative
position). We append d rather than re-centre p^t_H on the desired stand-off point because the
stand-off encoding is zero whenever the range is right and so hides the bearing to the target,
which the camera must point along; the range error is given explicitly because it is what the
distance reward penalises and an MLP approximates a norm only roughly.

Sensing: with ``TaskConfig.perception`` realistic (task/perception.py) the target part and the
own state of the observation come from the detector and the estimators instead (same layout, no
extra numbers), whose state is carried in ``TaskState.perception``; reward, termination and
metrics keep reading the true state. The default, "ideal", is the privileged observation above.

Real flight (training only): with ``TaskConfig.randomisation`` each agent flies its own vehicle
and wind (task/randomisation.py, ``TaskState.world``, re-drawn at every restart); with
``obs_history_steps`` the observation carries the policy's recent commands and own states
(task/history.py, ``TaskState.history``); ``agile_fraction`` of the random scenes are drone-like
manoeuvres (targets/agile.py). Evaluation turns the first and the last off.

Desired distance: part of :class:`TaskState` (``distance_m``, per agent). Training may draw it
per agent at every (re)start from ``distance_range_m`` and change it mid-episode at random
(``distance_changes_per_s``); evaluation sets it per run and may schedule changes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.dynamics import Airframe, Plant, Quadrotor, QuadState, SimConfig
from stabletracker.dynamics.rotations import (
    heading_rotation,
    quat_conj,
    quat_from_axis_angle,
    quat_from_yaw,
    quat_mul,
    rotate,
    yaw_of,
)
from stabletracker.errors import ConfigError
from stabletracker.targets import RandomPathConfig, SampledTrajectory, TargetState
from stabletracker.targets.agile import AgileConfig, random_agile_paths
from stabletracker.targets.random_paths import random_closed_splines
from stabletracker.task import history as hist
from stabletracker.task import noise
from stabletracker.task import perception as perc
from stabletracker.task.camera import CameraConfig, project, target_in_camera
from stabletracker.task.perception import PerceptionConfig, PerceptionState
from stabletracker.task.randomisation import AgentWorld, RandomisationConfig, draw_world
from stabletracker.task.reward import RewardTerms, RewardWeights, reward_terms, safe_norm
from stabletracker.task.wind import WindConfig, agent_wind_velocity, wind_velocity

OBS_DIM = 16
# Where things sit in the observation (module docstring): the drone's velocity v_H (3, m/s), the
# target's relative height (z of p^t_H, m), its relative velocity v^t_H (3, m/s) and, with
# ``obs_distance``, the desired distance d (m) followed by the range error.
OBS_VEL = 0
OBS_TARGET_REL_Z = 12
OBS_TARGET_REL_VEL = 13
OBS_DESIRED_DISTANCE = 16
PERCEPTION_MIX_FORK = 3  # noise.fork branch of the per-agent perception draw (1, 2: estimator; 7: gusts)
ACT_DIM = 4
OBS_ATTITUDES = ("world", "heading")


@dataclass(frozen=True)
class TaskConfig:
    """Everything that defines the tracking task (shared by every algorithm and baseline)."""

    num_scenes: int = 32
    agents_per_scene: int = 8
    distance_m: float = 3.0  # desired distance d to the target (every agent unless a range is set)
    # Per-agent desired distance drawn uniformly from [lo, hi] m at every (re)start (None: d =
    # distance_m, the paper's). Drawn after all other start values, so a fixed-d task keeps its
    # random stream.
    distance_range_m: tuple[float, float] | None = None
    # Mean rate of mid-episode re-draws of d per agent (Poisson, 1/s); 0 = d fixed per episode.
    distance_changes_per_s: float = 0.0
    obs_distance: bool = False  # append d and the range error to the observation (18 numbers)
    # Attitude in the observation: "world", the paper's q_W; or "heading", the same rotation with
    # the yaw taken out (q_H = q_yaw^-1 q_W), so that, like every other vector of the observation,
    # it does not depend on which way the world's x axis points (module docstring).
    obs_attitude: str = "world"
    episode_steps: int = 1000  # time limit (30 s at 33 Hz), then truncation
    start_distance_min_m: float = 1.0
    start_distance_max_m: float = 5.0
    start_height_offset_min_m: float = -0.5  # start height relative to the target
    start_height_offset_max_m: float = 1.0
    min_start_height_m: float = 0.3
    # Random starts tilted by up to this angle about a random horizontal axis (0: level, the
    # paper's). Practice in recovering from attitudes the policy would otherwise only meet after
    # a mistake, e.g. over-banking in a tight corner.
    start_tilt_max_deg: float = 0.0
    obs_noise_pos_m: float = 0.02  # std of noise on the relative target position
    obs_noise_vel_mps: float = 0.05  # std of noise on the relative target velocity
    drag_scale_min: float = 0.5  # per-agent multiplier on the airframe's drag coefficients
    drag_scale_max: float = 1.5
    max_distance_m: float = 12.0  # farther than this from the target terminates
    min_height_m: float = 0.0  # below this is a crash
    redraw_every_steps: int = 0  # re-draw random targets every K control steps (0: never)
    airframe: str = "visfly"  # built-in name or YAML path
    sim: SimConfig = field(default_factory=SimConfig)
    reward: RewardWeights = field(default_factory=RewardWeights)
    camera: CameraConfig = field(default_factory=CameraConfig)
    paths: RandomPathConfig = field(default_factory=RandomPathConfig)
    # The target sensor and estimators the policy observes through ("ideal": the true state).
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    # With realistic perception: the fraction of agents that observe through it, drawn per agent
    # at every (re)start; the others observe the true state with the noise above (training on a
    # mix keeps the fast-target practice that a lagging estimate would take away).
    perception_fraction: float = 1.0
    # Real-flight variation per agent (task/randomisation.py): each agent's vehicle (delay, motor
    # lag, thrust, mass, inertia) and wind, drawn at every (re)start; the default varies nothing.
    randomisation: RandomisationConfig = field(default_factory=RandomisationConfig)
    # The policy's memory (task/history.py): its last k commands and own-state observations,
    # appended to the observation (10 numbers per step); 0: none (the paper's memoryless input).
    obs_history_steps: int = 0
    # Fraction of the random training scenes that manoeuvre like a drone (targets/agile.py:
    # stops, reversals, sharp turns at up to 10 m/s^2) instead of following a smooth loop.
    agile_fraction: float = 0.0
    agile: AgileConfig = field(default_factory=AgileConfig)

    def __post_init__(self) -> None:
        if self.num_scenes < 1 or self.agents_per_scene < 1:
            raise ConfigError("num_scenes and agents_per_scene must be >= 1")
        if not 0 < self.start_distance_min_m <= self.start_distance_max_m:
            raise ConfigError("need 0 < start_distance_min_m <= start_distance_max_m")
        if not 0 <= self.start_tilt_max_deg <= 180:
            raise ConfigError("start_tilt_max_deg must lie in [0, 180]")
        if not 0 <= self.drag_scale_min <= self.drag_scale_max:
            raise ConfigError("need 0 <= drag_scale_min <= drag_scale_max")
        if self.distance_m <= 0 or self.max_distance_m <= self.start_distance_max_m:
            raise ConfigError("need distance_m > 0 and max_distance_m > start_distance_max_m")
        if self.episode_steps < 1 or self.redraw_every_steps < 0:
            raise ConfigError("episode_steps must be >= 1 and redraw_every_steps >= 0")
        if self.distance_range_m is not None:
            lo, hi = self.distance_range_m
            if not 0 < lo <= hi < self.max_distance_m:
                raise ConfigError("need 0 < distance_range_m[0] <= distance_range_m[1] < max_distance_m")
        if not self.distance_changes_per_s >= 0:
            raise ConfigError("distance_changes_per_s must be >= 0")
        if self.distance_changes_per_s > 0 and self.distance_range_m is None:
            raise ConfigError("distance_changes_per_s > 0 needs a distance_range_m to draw from")
        if not 0.0 <= self.perception_fraction <= 1.0:
            raise ConfigError(f"perception_fraction must lie in [0, 1], got {self.perception_fraction}")
        if self.obs_attitude not in OBS_ATTITUDES:
            raise ConfigError(f"obs_attitude must be one of {', '.join(OBS_ATTITUDES)}, got '{self.obs_attitude}'")
        k = self.obs_history_steps
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= hist.MAX_HISTORY_STEPS:
            raise ConfigError(f"obs_history_steps must be a whole number in [0, {hist.MAX_HISTORY_STEPS}], got {k}")
        if k and not self.obs_distance:  # the history follows d and the range error (task/history.py)
            raise ConfigError("obs_history_steps > 0 needs obs_distance=true")
        if not 0.0 <= self.agile_fraction <= 1.0:
            raise ConfigError(f"agile_fraction must lie in [0, 1], got {self.agile_fraction}")

    @property
    def num_agents(self) -> int:
        return self.num_scenes * self.agents_per_scene

    @property
    def obs_dim(self) -> int:
        return self.base_obs_dim + hist.ROW_DIM * self.obs_history_steps

    @property
    def base_obs_dim(self) -> int:
        """The numbers before the history: 16, or 18 with d and the range error."""
        return OBS_DIM + (2 if self.obs_distance else 0)


class TaskState(NamedTuple):
    quad: QuadState  # N agents
    time_s: Tensor  # (S,) scene clocks, s
    prev_action: Tensor  # (N, 4) last action (for the action-change penalty)
    episode_step: Tensor  # (N,) long, control steps since the agent's reset
    distance_m: Tensor  # (N,) desired distance d of each agent, m
    # Observation noise is a pure function of (noise_key, noise_step) per agent (task/noise.py):
    # a run draws the same noise alone or in any batch, and a step mutates no generator for it.
    noise_key: Tensor  # (N,) int64, the agent's stream
    noise_step: Tensor  # (N,) int64, control steps since the stream started (not reset with episodes)
    # Control steps since the random targets were last re-drawn (redraw_every_steps): in the state,
    # not the task, so that a resumed or copied state re-draws when the original would. A Python
    # int, not a tensor: only the step's Python branch reads it (no device sync per step).
    redraw_step: int
    # The sensor's frames in flight and the target filter (realistic perception only, else None).
    perception: PerceptionState | None = None
    # Each agent's drawn vehicle and wind (TaskConfig.randomisation active, else None).
    world: AgentWorld | None = None
    # (N, k, 10) the policy's recent commands and own-state observations (obs_history_steps > 0).
    history: Tensor | None = None


class StepResult(NamedTuple):
    state: TaskState
    obs: Tensor  # (N, obs_dim) observation of the (possibly reset) next state
    reward: Tensor  # (N,)
    terms: RewardTerms
    terminated: Tensor  # (N,) bool
    truncated: Tensor  # (N,) bool
    final_obs: Tensor  # (N, obs_dim) observation before the reset (== obs where not done)
    # Realistic perception only: what the drone believed after the step, before any reset
    # (the delivered frame, the estimate and its covariance; evaluation records them).
    perceived: perc.Perceived | None = None


def observation(
    quad: QuadState, tgt_pos_w: Tensor, tgt_vel_w: Tensor, noise: tuple[Tensor, Tensor] | None = None,
    distance_m: Tensor | None = None, attitude: str = "world",
) -> Tensor:  # fmt: skip
    """(N, 16) observation of ``quad`` for targets at (N, 3) m, (N, 3) m/s, with ``noise`` added
    to the relative position and velocity; (N, 18) with the desired distance ``distance_m`` (N,)
    and the range error appended; ``attitude`` "heading" observes q_yaw^-1 q_W instead of q_W
    (pure; differentiable w.r.t. the state)."""
    yaw = yaw_of(quad.quat_wxyz)
    r_wh = heading_rotation(yaw)
    rel_p, rel_v = tgt_pos_w - quad.pos_w, tgt_vel_w - quad.vel_w
    if noise is not None:
        rel_p, rel_v = rel_p + noise[0], rel_v + noise[1]
    quat = quad.quat_wxyz
    if attitude == "heading":
        quat = quat_mul(quat_conj(quat_from_yaw(yaw)), quat)
        # q and -q are one rotation; the integrator may carry either. Observe the one with w >= 0.
        quat = quat * torch.where(quat[..., :1] < 0, -1.0, 1.0)
    parts = [rotate(r_wh, quad.vel_w), quat, quad.omega_b, rotate(r_wh, rel_p), rotate(r_wh, rel_v)]
    if distance_m is not None:
        d = distance_m.unsqueeze(-1)
        parts += [d, safe_norm(rel_p).unsqueeze(-1) - d]
    return torch.cat(parts, dim=-1)


def _isolate_gradients(bad: Tensor, *inputs: Tensor) -> None:
    """Exclude agents whose step went non-finite (``bad`` (N,) bool) from every gradient, by
    selection on the step's inputs. Their reward and terms are already selected away in the
    forward pass, but the backward pass multiplies that zero by the step's NaN derivatives
    (0 * NaN = NaN), which would poison the shared weights; the hook replaces those rows of the
    inputs' gradients by zeros, so nothing of the failed step flows back."""
    for t in inputs:
        if t.requires_grad:
            mask = bad.reshape(-1, *([1] * (t.dim() - 1)))
            t.register_hook(lambda g, mask=mask: torch.where(mask, torch.zeros_like(g), g))


class TrackingTask:
    """Batched tracking environment. See the module docstring.

    ``plant`` and ``wind`` change the simulated world only (evaluation's ``--perturb``): the
    flown vehicle differs from the configured airframe (:class:`~stabletracker.dynamics.Plant`)
    and the air moves (:mod:`stabletracker.task.wind`); None: the nominal, still-air task.
    ``believed_camera``: the camera mount the estimator assumes when ``cfg.camera`` is the true,
    perturbed one (default: ``cfg.camera``).
    """

    def __init__(
        self,
        cfg: TaskConfig | None = None,
        target: SampledTrajectory | None = None,
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        compile_dynamics: bool = False,
        plant: Plant | None = None,
        wind: WindConfig | None = None,
        believed_camera: CameraConfig | None = None,
    ) -> None:
        self.cfg = cfg = cfg or TaskConfig()
        self.device = torch.device(device or "cpu")
        self.dtype = dtype
        self.generator = generator or torch.Generator(device=self.device).manual_seed(0)
        sim = cfg.sim
        if cfg.randomisation.max_delay_steps > sim.command_delay_steps:  # the queue holds the longest drawn delay
            sim = dataclasses.replace(sim, command_delay_steps=cfg.randomisation.max_delay_steps)
        self.quad = Quadrotor(Airframe.builtin(cfg.airframe), sim, self.device, dtype, plant=plant)
        self.randomisation = cfg.randomisation if cfg.randomisation.active else None
        self.wind = None if wind is None or wind.calm else wind
        self.perception = cfg.perception if cfg.perception.realistic else None
        self.believed_camera = believed_camera or cfg.camera
        # The step's pure tensor math after the dynamics (reward, termination, observation) and
        # of the resets; eager unless compiled below. Random draws stay outside (generators).
        self._outcome, self._reset_mix = self._outcome_eager, self._reset_mix_eager
        if compile_dynamics:  # sub-step granularity: quick to compile with autograd (training)
            self.quad.compile(granularity="substep")
            self._compile_task_math()
        self.dt_s = cfg.sim.ctrl_dt_s
        self._random_targets = target is None
        self.target = target if target is not None else self._draw_targets()
        if self.target.num_scenes != cfg.num_scenes:
            raise ConfigError(f"target has {self.target.num_scenes} scenes, task expects {cfg.num_scenes}")
        self.target = self.target.to(self.device, dtype)
        self.scene_of_agent = torch.arange(cfg.num_agents, device=self.device) // cfg.agents_per_scene
        self.agent_keys = self._draw_keys()

    def _draw_keys(self) -> Tensor:
        """(N,) int64 noise keys of a training batch: one random base from the generator, then
        consecutive keys (the stream scrambles them, task/noise.py)."""
        base = torch.randint(-(2**62), 2**62, (1,), generator=self.generator, device=self.generator.device)
        return base.to(self.device) + torch.arange(self.num_agents, device=self.device)

    def reseed(self, seed: int) -> None:
        """Restart every random stream of the task from ``seed``: the generator, the random
        targets (re-drawn, if the task draws its own) and the agents' noise keys (a state from
        :meth:`reset` after this starts the re-draw counter afresh too)."""
        self.generator.manual_seed(int(seed))
        if self._random_targets:
            self.set_target(self._draw_targets())
        self.agent_keys = self._draw_keys()

    @property
    def num_agents(self) -> int:
        return self.cfg.num_agents

    # ----------------------------------------------------------------- targets
    def _draw_targets(self) -> SampledTrajectory:
        cpu_gen = torch.Generator().manual_seed(
            int(torch.randint(0, 2**62, (1,), generator=self.generator, device=self.generator.device).item())
        )
        loops = random_closed_splines(self.cfg.num_scenes, cpu_gen, self.cfg.paths)
        n_agile = round(self.cfg.agile_fraction * self.cfg.num_scenes)
        if n_agile:  # the last scenes manoeuvre like a drone (drawn after the loops: loops keep their stream)
            agile = random_agile_paths(n_agile, cpu_gen, dataclasses.replace(self.cfg.agile, dt_s=self.cfg.paths.dt_s))
            loops = SampledTrajectory.stack([loops.select(list(range(self.cfg.num_scenes - n_agile))), agile])
        return loops.to(self.device, self.dtype)

    def set_target(self, target: SampledTrajectory) -> None:
        if target.num_scenes != self.cfg.num_scenes:
            raise ConfigError(f"target has {target.num_scenes} scenes, task expects {self.cfg.num_scenes}")
        self.target = target.to(self.device, self.dtype)

    def target_state(self, time_s: Tensor) -> TargetState:
        """Per-agent target state (N, 3) at scene clocks ``time_s`` (S,)."""
        ts = self.target.state(time_s)
        idx = self.scene_of_agent
        return TargetState(ts.pos_w[idx], ts.vel_w[idx], ts.acc_w[idx])

    # ----------------------------------------------------------------- resets
    def _start_state(
        self, tgt_pos_w: Tensor, tgt_vel_w: Tensor, bearing_rad: Tensor, dist_m: Tensor, dz_m: Tensor,
        drag_scale: Tensor, tilt_axis_rad: Tensor | None = None, tilt_rad: Tensor | None = None,
    ) -> QuadState:  # fmt: skip
        """Drones at ``dist_m`` from the target at world bearing ``bearing_rad``, with the
        target's velocity, yawed to face it (paper Sec. III-D); then, if given, tilted by
        ``tilt_rad`` about the horizontal world axis at angle ``tilt_axis_rad``."""
        offset = torch.stack((torch.cos(bearing_rad), torch.sin(bearing_rad), torch.zeros_like(dist_m)), -1)
        pos = tgt_pos_w + dist_m.unsqueeze(-1) * offset
        z = (pos[:, 2] + dz_m).clamp(min=self.cfg.min_start_height_m)
        pos = torch.stack((pos[:, 0], pos[:, 1], z), -1)
        yaw = bearing_rad + math.pi  # look back at the target
        quat = quat_from_yaw(yaw)
        if tilt_rad is not None and tilt_axis_rad is not None:
            axis = torch.stack((torch.cos(tilt_axis_rad), torch.sin(tilt_axis_rad), torch.zeros_like(tilt_rad)), -1)
            quat = quat_mul(quat_from_axis_angle(axis, tilt_rad), quat)  # world-frame tilt after the yaw
        return self.quad.initial_state(
            pos.shape[0],
            pos_w=pos,
            quat_wxyz=quat,
            vel_w=tgt_vel_w,
            drag_scale=drag_scale.unsqueeze(-1),
        )

    def _uniform(self, n: int, lo: float, hi: float) -> Tensor:
        u = torch.rand(n, generator=self.generator, device=self.device, dtype=self.dtype)
        return lo + (hi - lo) * u

    def _random_start(self) -> tuple[Tensor, ...]:
        """Random start parameters (N,) each: bearing rad, distance m, height offset m, drag scale
        and, with ``start_tilt_max_deg`` > 0, tilt axis rad and tilt rad; always drawn in this
        order (level starts draw no tilt, so their random stream is the paper set-up's)."""
        c, n = self.cfg, self.num_agents
        start = (
            self._uniform(n, 0.0, 2 * math.pi),
            self._uniform(n, c.start_distance_min_m, c.start_distance_max_m),
            self._uniform(n, c.start_height_offset_min_m, c.start_height_offset_max_m),
            self._uniform(n, c.drag_scale_min, c.drag_scale_max),
        )
        if c.start_tilt_max_deg > 0:
            start += (self._uniform(n, 0.0, 2 * math.pi), self._uniform(n, 0.0, math.radians(c.start_tilt_max_deg)))
        return start

    def _random_quad(self, time_s: Tensor) -> QuadState:
        tgt = self.target_state(time_s)
        return self._start_state(tgt.pos_w, tgt.vel_w, *self._random_start())

    def _random_distance(self) -> Tensor | None:
        """(N,) desired distances drawn from ``distance_range_m``; None (no draw) for a fixed d."""
        rng = self.cfg.distance_range_m
        return None if rng is None else self._uniform(self.num_agents, rng[0], rng[1])

    def _nominal_distance(self) -> Tensor:
        return torch.full((self.num_agents,), self.cfg.distance_m, device=self.device, dtype=self.dtype)

    def _fresh(self, quad: QuadState, time_s: Tensor, distance_m: Tensor, noise_key: Tensor | None = None) -> TaskState:
        n = self.num_agents
        zeros = torch.zeros(n, dtype=torch.long, device=self.device)
        key = self.agent_keys if noise_key is None else noise_key.to(self.device, torch.long)
        return TaskState(
            quad=quad,
            time_s=time_s,
            prev_action=self.quad.hover_action.expand(n, ACT_DIM).clone(),
            episode_step=zeros,
            distance_m=distance_m,
            noise_key=key,
            noise_step=zeros.clone(),
            redraw_step=0,
            perception=self._perception_start(quad, time_s, key, zeros),
            world=self._world_start(key, zeros),
        )

    def _world_start(self, key: Tensor, step: Tensor) -> AgentWorld | None:
        """Each agent's vehicle and wind for a (re)start at ``step`` (None without randomisation)."""
        if self.randomisation is None:
            return None
        return draw_world(self.randomisation, self.quad.motor_time_constant_s, key, step, self.dtype)

    def _started(self, state: TaskState) -> tuple[TaskState, Tensor]:
        """A fresh state with its history begun, and its observation."""
        obs = self.observe(state)
        if self.cfg.obs_history_steps:
            history = hist.fresh(obs, self.quad.hover_action, self.cfg.obs_history_steps)
            state = state._replace(history=history)
            obs = hist.with_history(obs, history)
        return state, obs

    def _perception_start(self, quad: QuadState, time_s: Tensor, key: Tensor, step: Tensor) -> PerceptionState | None:
        """A locked track on every agent's target, and which agents observe through it
        (``perception_fraction``, a counter-based draw: no generator is touched); None without
        realistic perception."""
        if self.perception is None:
            return None
        tgt = self.target_state(time_s)
        state = perc.perception_reset(self.perception, self.dt_s, quad, tgt.pos_w, tgt.vel_w, key, step)[0]
        if self.cfg.perception_fraction < 1.0:
            u = noise.uniform(noise.fork(key, PERCEPTION_MIX_FORK), step, 0, 1)[:, 0]
            state = state._replace(active=u < self.cfg.perception_fraction)
        return state

    def reset(self) -> tuple[TaskState, Tensor]:
        """Random starts for every agent (1-5 m away at any bearing); scene clocks at 0; desired
        distances drawn from ``distance_range_m`` if set, else ``distance_m``."""
        time_s = torch.zeros(self.cfg.num_scenes, device=self.device, dtype=self.dtype)
        quad = self._random_quad(time_s)
        drawn = self._random_distance()
        state = self._fresh(quad, time_s, self._nominal_distance() if drawn is None else drawn)
        return self._started(state)

    def reset_at(
        self, perspective_deg: Tensor, distance_m: Tensor, drag_scale: Tensor | None = None,
        tilt_deg: Tensor | None = None, noise_key: Tensor | None = None,
    ) -> tuple[TaskState, Tensor]:  # fmt: skip
        """Evaluation starts: each agent at ``distance_m`` (N,) from its target, which is also its
        desired distance, at clock angle ``perspective_deg`` (N,) relative to the target's
        heading (0 in front, 90 its left, 180 behind, 270 its right), level with it, nominal drag
        unless ``drag_scale`` (N,); banked by ``tilt_deg`` (N,) about its forward axis if given
        (right side down); ``noise_key`` (N,) int64 names each agent's noise stream (evaluation
        keys it by the run, so a run's noise does not depend on its batch)."""
        time_s = torch.zeros(self.cfg.num_scenes, device=self.device, dtype=self.dtype)
        tgt = self.target_state(time_s)
        heading = torch.atan2(tgt.vel_w[:, 1], tgt.vel_w[:, 0])  # 0 for a target at rest
        bearing = heading + torch.deg2rad(perspective_deg.to(self.device, self.dtype))
        n = self.num_agents
        scale = drag_scale if drag_scale is not None else torch.ones(n, device=self.device, dtype=self.dtype)
        tilt = None if tilt_deg is None else torch.deg2rad(tilt_deg.to(self.device, self.dtype))
        quad = self._start_state(
            tgt.pos_w,
            tgt.vel_w,
            bearing,
            distance_m.to(self.device, self.dtype),
            torch.zeros(n, device=self.device, dtype=self.dtype),
            scale,
            None if tilt is None else bearing + math.pi,  # the drone's forward axis (it faces the target)
            tilt,
        )
        state = self._fresh(quad, time_s, distance_m.to(self.device, self.dtype), noise_key)
        return self._started(state)

    # ----------------------------------------------------------------- observation, metrics
    def _noise(self, key: Tensor, step: Tensor, stream: int = 0) -> tuple[Tensor, Tensor] | None:
        """Observation noise of agents with ``key`` at ``step`` (N,) each: relative position
        (N, 3) m and relative velocity (N, 3) m/s; None when the task has no noise. Stream 0 is
        a step's observation, 1 the observation after a reset in the same step."""
        c = self.cfg
        if not (c.obs_noise_pos_m > 0 or c.obs_noise_vel_mps > 0):
            return None
        z = noise.normal(key, step, stream, 6).to(self.dtype)
        return c.obs_noise_pos_m * z[:, :3], c.obs_noise_vel_mps * z[:, 3:]

    def _observation(
        self, quad: QuadState, tgt_pos_w: Tensor, tgt_vel_w: Tensor, noise: tuple[Tensor, Tensor] | None,
        distance_m: Tensor,
    ) -> Tensor:  # fmt: skip
        """The observation in this task's configured form (see :func:`observation`)."""
        c = self.cfg
        return observation(quad, tgt_pos_w, tgt_vel_w, noise, distance_m if c.obs_distance else None, c.obs_attitude)

    def observe(self, state: TaskState, noise: bool = True) -> Tensor:
        """(N, obs_dim) observation; differentiable w.r.t. the state. With realistic perception,
        what the drone believes (its own-state estimate, the filter's target); ``noise`` False:
        the true state without noise, whatever the perception."""
        q = state.quad
        tgt = self.target_state(state.time_s)
        obs = self._observation(
            q, tgt.pos_w, tgt.vel_w, self._noise(state.noise_key, state.noise_step) if noise else None,
            state.distance_m,
        )  # fmt: skip
        if noise and state.perception is not None and self.perception is not None:
            obs = torch.where(state.perception.active.unsqueeze(-1), self._believed_obs(state, state.perception), obs)
        return hist.with_history(obs, state.history)

    def _believed_obs(self, state: TaskState, pstate: PerceptionState) -> Tensor:
        """(N, obs_dim) observation of what the drone believes in ``state`` (perception on)."""
        assert self.perception is not None
        est, tgt_pos_w, tgt_vel_w = perc.perceived_now(
            self.perception, self.dt_s, pstate, state.quad, state.noise_key, state.noise_step
        )
        return self._observation(est, tgt_pos_w, tgt_vel_w, None, state.distance_m)

    def metrics(self, state: TaskState) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Image-plane metrics of the paper's Eq. (metric): (e_h, e_v, e_d m, lost), each (N,)."""
        q = state.quad
        tgt = self.target_state(state.time_s)
        proj = project(self.cfg.camera, q.pos_w, q.quat_wxyz, tgt.pos_w)
        e_d = safe_norm(tgt.pos_w - q.pos_w) - state.distance_m
        return proj.e_h, proj.e_v, e_d, proj.lost

    # ----------------------------------------------------------------- step
    def step(self, state: TaskState, action: Tensor, auto_reset: bool = True) -> StepResult:
        """Advance every agent by one control step under CTBR ``action`` (N, 4) in [-1, 1]."""
        c = self.cfg
        wind_w, world = None, state.world
        if world is not None:
            wind_w = agent_wind_velocity(world.wind_mps, world.wind_dir_rad, world.gust_mps, state.noise_key,
                                         state.time_s[self.scene_of_agent])  # fmt: skip
        elif self.wind is not None:
            wind_w = wind_velocity(self.wind, state.noise_key, state.time_s[self.scene_of_agent])
        quad = self.quad.step_ctbr(state.quad, action, wind_w, None if world is None else world.plant)
        time_s = state.time_s + self.dt_s
        tgt = self.target_state(time_s)
        noise_step = state.noise_step + 1
        noise = self._noise(state.noise_key, noise_step)
        distance_m = self._changed_distance(state.distance_m)
        terms, reward, terminated, obs, finite = self._outcome(
            quad, action, state.prev_action, tgt.pos_w, tgt.vel_w, distance_m, noise
        )
        pstate, seen = state.perception, None
        if pstate is not None and self.perception is not None:
            pstate, seen = perc.perception_step(
                self.perception, c.camera, self.dt_s, pstate, quad, tgt.pos_w, state.noise_key, noise_step,
                self.believed_camera,
            )
        if torch.is_grad_enabled():  # hooks act in the backward pass, so registering them now is in time
            inputs = perc.flatten(state.perception) if state.perception is not None else []
            _isolate_gradients(~finite, action, state.prev_action, *state.quad, *inputs)
        episode_step = state.episode_step + 1
        truncated = (episode_step >= c.episode_steps) & ~terminated
        redraw_step = state.redraw_step
        if c.redraw_every_steps and self._random_targets:
            redraw_step += 1
            if redraw_step >= c.redraw_every_steps:
                # The one change a step makes to the task: its table of random targets (training only).
                redraw_step = 0
                self.target = self._draw_targets()
                truncated = ~terminated  # every agent starts over on its new path
        if seen is not None and pstate is not None:  # what the drone believes replaces the privileged observation
            believed = self._observation(seen.quad, seen.tgt_pos_w, seen.tgt_vel_w, None, distance_m)
            obs = torch.where(pstate.active.unsqueeze(-1), believed, obs)
        history = None if state.history is None else hist.push(state.history, obs, action)
        nxt = TaskState(
            quad, time_s, action, episode_step, distance_m, state.noise_key, noise_step, redraw_step, pstate,
            world, history,
        )  # fmt: skip
        base_obs, obs = obs, hist.with_history(obs, history)

        if not auto_reset:
            return StepResult(nxt, obs, reward, terms, terminated, truncated, obs, seen)
        done = terminated | truncated
        tgt = self.target_state(time_s)  # the new paths' after a re-draw
        start = self._random_start()
        drawn = self._random_distance()
        distance_r = distance_m if drawn is None else torch.where(done, drawn, distance_m)
        quad_r, prev_action, episode_step_r, new_obs = self._reset_mix(
            quad, action, episode_step, base_obs, done, tgt.pos_w, tgt.vel_w, start,
            self._noise(state.noise_key, noise_step, stream=1), distance_r,
        )  # fmt: skip
        world_r = world
        if world is not None:  # restarted agents fly a newly drawn vehicle in a newly drawn wind
            fresh_world = self._world_start(state.noise_key, noise_step)
            assert fresh_world is not None
            world_r = world.where(done, fresh_world)
        reset_state = TaskState(
            quad_r, time_s, prev_action, episode_step_r, distance_r, state.noise_key, noise_step, redraw_step, pstate,
            world_r,
        )  # fmt: skip
        if pstate is not None:  # restarted agents start a locked track on their (possibly new) target
            fresh = self._perception_start(quad_r, time_s, state.noise_key, noise_step)
            assert fresh is not None
            p_r = perc.select_rows(done, fresh, pstate)
            reset_state = reset_state._replace(perception=p_r)
            # Restarted agents that observe through the sensor see its fresh track; the others
            # keep the reset observation above (the true state, with the after-reset noise).
            believed = self._believed_obs(reset_state, p_r)
            new_obs = torch.where((done & p_r.active).unsqueeze(-1), believed, new_obs)
        if history is not None:  # restarted agents begin a history of their new start
            restarted = hist.fresh(new_obs, self.quad.hover_action, self.cfg.obs_history_steps)
            history_r = torch.where(done.reshape(-1, 1, 1), restarted, history)
            reset_state = reset_state._replace(history=history_r)
            new_obs = hist.with_history(new_obs, history_r)
        return StepResult(reset_state, new_obs, reward, terms, terminated, truncated, obs, seen)

    def _changed_distance(self, distance_m: Tensor) -> Tensor:
        """Mid-episode re-draws of d (``distance_changes_per_s``): each agent independently with
        probability rate * dt per control step. No draw at all when the rate is 0."""
        rate = self.cfg.distance_changes_per_s
        if rate <= 0:
            return distance_m
        change = self._uniform(self.num_agents, 0.0, 1.0) < rate * self.dt_s
        drawn = self._random_distance()
        assert drawn is not None  # guaranteed by TaskConfig validation
        return torch.where(change, drawn, distance_m)

    def _outcome_eager(
        self, quad: QuadState, action: Tensor, prev_action: Tensor, tgt_pos_w: Tensor, tgt_vel_w: Tensor,
        distance_m: Tensor, noise: tuple[Tensor, Tensor] | None,
    ) -> tuple[RewardTerms, Tensor, Tensor, Tensor, Tensor]:  # fmt: skip
        """Reward terms, reward, termination, observation and the (N,) finite mask after the
        dynamics (pure)."""
        c = self.cfg
        cam = target_in_camera(c.camera, quad.pos_w, quad.quat_wxyz, tgt_pos_w) if c.reward.image > 0 else None
        terms = reward_terms(
            c.reward, distance_m, quad.pos_w, quad.quat_wxyz, quad.vel_w, quad.omega_b, tgt_pos_w, action, prev_action,
            cam, tgt_vel_w,
        )
        finite = quad.is_finite() & torch.isfinite(action).all(-1)
        dist = (tgt_pos_w - quad.pos_w).detach().norm(dim=-1)
        terminated = (~finite) | (quad.pos_w[:, 2].detach() < c.min_height_m) | (dist > c.max_distance_m)
        # A non-finite agent contributes nothing, to the reward or to the logged terms; its next
        # state is a reset (NaNs never propagate).
        terms = RewardTerms(*(torch.where(finite, t, torch.zeros_like(t)) for t in terms))
        reward = terms.total()
        return terms, reward, terminated, self._observation(quad, tgt_pos_w, tgt_vel_w, noise, distance_m), finite

    def _reset_mix_eager(
        self, quad: QuadState, action: Tensor, episode_step: Tensor, obs: Tensor, done: Tensor,
        tgt_pos_w: Tensor, tgt_vel_w: Tensor, start: tuple[Tensor, ...],
        noise: tuple[Tensor, Tensor] | None, distance_m: Tensor,
    ) -> tuple[QuadState, Tensor, Tensor, Tensor]:  # fmt: skip
        """Done agents replaced by fresh starts (masked selects, pure): quad state, previous
        action, episode step and observation; the others keep theirs."""
        fresh = self._start_state(tgt_pos_w, tgt_vel_w, *start)
        quad_r = quad.where(done, fresh)
        hover = self.quad.hover_action.expand_as(action)
        prev_action = torch.where(done.unsqueeze(-1), hover, action)
        episode_step_r = torch.where(done, torch.zeros_like(episode_step), episode_step)
        reset_obs = self._observation(quad_r, tgt_pos_w, tgt_vel_w, noise, distance_m)
        return quad_r, prev_action, episode_step_r, torch.where(done.unsqueeze(-1), reset_obs, obs)

    def _compile_task_math(self) -> None:
        """torch.compile the pure step math (eager fallback with a warning, like the dynamics)."""
        # pragma: no mutate start
        # (Which implementation runs, not what it computes: compiled and eager results are equal
        # by design, so mutmut's tests cannot tell these mutants apart; docs/testing.md.)
        try:
            self._outcome = torch.compile(self._outcome_eager, dynamic=False)
            self._reset_mix = torch.compile(self._reset_mix_eager, dynamic=False)
        except Exception as exc:  # pragma: no cover - platform dependent
            import warnings

            warnings.warn(f"torch.compile unavailable, using eager task math: {exc}", stacklevel=2)
        # pragma: no mutate end

    @staticmethod
    def cut(state: TaskState) -> TaskState:
        """Detach the state from the autograd graph (between BPTT windows)."""
        return TaskState(
            state.quad.detach(), state.time_s.detach(), state.prev_action.detach(), state.episode_step,
            state.distance_m.detach(), state.noise_key, state.noise_step, state.redraw_step,
            None if state.perception is None else perc.detach(state.perception),
            state.world,  # drawn numbers, never in the graph
            None if state.history is None else state.history.detach(),
        )
