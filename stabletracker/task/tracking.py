"""The batched tracking task: S scenes (one target each) x A agents, on the differentiable dynamics.

Agent ``i`` belongs to scene ``i // A``. The pieces live in their own modules: the configuration
and observation layout (task/config.py), the state record (task/state.py), the observation
(task/observation.py), the (re)start draws (task/starts.py), the reward (task/reward.py) and
perception (task/perception.py). This module joins them into :class:`TrackingTask`.

A step maps a :class:`TaskState` and an action to the next state; observation and reward carry
the autograd graph (for BPTT) and :meth:`TrackingTask.cut` detaches a state between windows.
Terminated agents (crash below ground, too far from the target, non-finite state) and truncated
ones (time limit, target re-draw) are reset in place of the old ones by masked selects; the
observation before the reset is returned as ``final_obs``. What a step reads or changes besides
its arguments, all of it training-only: the start poses and distances of restarted agents are
drawn from the task's generator (task/starts.py), and every ``redraw_every_steps`` control steps
the step replaces the task's table of random target paths (``self.target``; the counter is in
the state, so a resumed state re-draws when the original would). With a fixed target (every
evaluation) and no restart the step reads nothing but its inputs.

Sensing: with ``TaskConfig.perception`` realistic the target part and the own state of the
observation come from the detector and the estimators instead (same layout, no extra numbers),
whose state is carried in ``TaskState.perception``; reward, termination and metrics keep reading
the true state. The default, "ideal", is the privileged observation.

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
from collections.abc import Callable

import torch
from torch import Tensor

from stabletracker import records
from stabletracker.dynamics import Airframe, Plant, Quadrotor, QuadState
from stabletracker.errors import ConfigError
from stabletracker.targets import SampledTrajectory, TargetState
from stabletracker.task import history as hist
from stabletracker.task import perception as perc
from stabletracker.task import starts
from stabletracker.task.camera import CameraConfig, project, target_in_camera
from stabletracker.task.config import ACT_DIM, TaskConfig
from stabletracker.task.observation import believed_observation, observation_noise, task_observation
from stabletracker.task.perception import PerceptionState
from stabletracker.task.randomisation import AgentWorld
from stabletracker.task.reward import RewardTerms, reward_terms, safe_norm
from stabletracker.task.state import StepResult, TaskState
from stabletracker.task.wind import WindConfig, agent_wind_velocity, wind_velocity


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
    perturbed one (default: ``cfg.camera``). ``simulator``: flies the agents in another simulator
    built around this task's :class:`~stabletracker.dynamics.Quadrotor` (evaluation's ``--sim``).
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
        simulator: Callable[[Quadrotor], Quadrotor] | None = None,
    ) -> None:
        self.cfg = cfg = cfg or TaskConfig()
        self.device = torch.device(device or "cpu")
        self.dtype = dtype
        self.generator = generator or torch.Generator(device=self.device).manual_seed(0)
        sim = cfg.sim
        if cfg.randomisation.max_delay_steps > sim.command_delay_steps:  # the queue holds the longest drawn delay
            sim = dataclasses.replace(sim, command_delay_steps=cfg.randomisation.max_delay_steps)
        quad = Quadrotor(Airframe.builtin(cfg.airframe), sim, self.device, dtype, plant=plant)
        # Another simulator behind the same interface (initial_state, step_ctbr, hover_action), built
        # around ours so that it shares the airframe and the controller (dynamics/rotorpy_sim.py).
        self.quad = quad if simulator is None else simulator(quad)
        self.randomisation = cfg.randomisation if cfg.randomisation.active else None
        self.wind = None if wind is None or wind.calm else wind
        self.perception = starts.task_perception(cfg)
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
        return starts.training_targets(self.cfg, self.generator, self.device, self.dtype)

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
    def _random_quad(self, time_s: Tensor) -> QuadState:
        tgt = self.target_state(time_s)
        start = starts.random_start(self.cfg, self.generator, self.dtype)
        return starts.start_state(self.quad, self.cfg, tgt.pos_w, tgt.vel_w, *start)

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
        return starts.world_start(self.randomisation, self.quad.motor_time_constant_s, key, step, self.dtype)

    def _perception_start(self, quad: QuadState, time_s: Tensor, key: Tensor, step: Tensor) -> PerceptionState | None:
        return starts.perception_start(self.cfg, self.perception, quad, self.target_state(time_s), key, step)

    def _started(self, state: TaskState) -> tuple[TaskState, Tensor]:
        """A fresh state with its history begun, and its observation."""
        obs = self.observe(state)
        if self.cfg.obs_history_steps:
            history = hist.fresh(obs, self.quad.hover_action, self.cfg.obs_history_steps)
            state = state._replace(history=history)
            obs = hist.with_history(obs, history)
        return state, obs

    def reset(self) -> tuple[TaskState, Tensor]:
        """Random starts for every agent (1-5 m away at any bearing); scene clocks at 0; desired
        distances drawn from ``distance_range_m`` if set, else ``distance_m``."""
        time_s = torch.zeros(self.cfg.num_scenes, device=self.device, dtype=self.dtype)
        quad = self._random_quad(time_s)
        drawn = starts.random_distance(self.cfg, self.generator, self.dtype)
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
        n = self.num_agents
        scale = drag_scale if drag_scale is not None else torch.ones(n, device=self.device, dtype=self.dtype)
        distance_m = distance_m.to(self.device, self.dtype)
        quad = starts.evaluation_start(
            self.quad, self.cfg, self.target_state(time_s), perspective_deg.to(self.device, self.dtype), distance_m,
            scale, None if tilt_deg is None else tilt_deg.to(self.device, self.dtype),
        )  # fmt: skip
        state = self._fresh(quad, time_s, distance_m, noise_key)
        return self._started(state)

    # ----------------------------------------------------------------- observation, metrics
    def _noise(self, key: Tensor, step: Tensor, stream: int = 0) -> tuple[Tensor, Tensor] | None:
        return observation_noise(self.cfg, key, step, self.dtype, stream)

    def observe(self, state: TaskState, noise: bool = True) -> Tensor:
        """(N, obs_dim) observation; differentiable w.r.t. the state. With realistic perception,
        what the drone believes (its own-state estimate, the filter's target); ``noise`` False:
        the true state without noise, whatever the perception."""
        q = state.quad
        tgt = self.target_state(state.time_s)
        obs = task_observation(
            self.cfg, q, tgt.pos_w, tgt.vel_w, self._noise(state.noise_key, state.noise_step) if noise else None,
            state.distance_m,
        )  # fmt: skip
        if noise and state.perception is not None and self.perception is not None:
            obs = torch.where(state.perception.active.unsqueeze(-1), self._believed_obs(state, state.perception), obs)
        return hist.with_history(obs, state.history)

    def _believed_obs(self, state: TaskState, pstate: PerceptionState) -> Tensor:
        assert self.perception is not None
        return believed_observation(self.cfg, self.perception, self.dt_s, pstate, state.quad, state.distance_m,
                                    state.noise_key, state.noise_step)  # fmt: skip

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
        distance_m = starts.changed_distance(c, self.generator, state.distance_m)
        terms, reward, terminated, obs, finite = self._outcome(
            quad, action, state.prev_action, tgt.pos_w, tgt.vel_w, distance_m, noise
        )
        pstate, seen = state.perception, None
        if pstate is not None and self.perception is not None:
            pstate, seen = perc.perception_step(
                self.perception, c.camera, self.dt_s, pstate, quad, tgt.pos_w, state.noise_key, noise_step,
                self.believed_camera,
            )
        if torch.is_grad_enabled() and not bool(finite.all()):  # backward-pass hooks, for failed agents only
            inputs = records.tensors(state.perception)
            _isolate_gradients(~finite, action, state.prev_action, *state.quad, *inputs)
        episode_step = state.episode_step + 1
        truncated = (episode_step >= c.episode_steps) & ~terminated
        redraw_step, redrawn = state.redraw_step, False
        if c.redraw_every_steps and self._random_targets:
            redraw_step += 1
            if redraw_step >= c.redraw_every_steps:
                # The one change a step makes to the task: its table of random targets (training only).
                redraw_step, redrawn = 0, True
                self.target = self._draw_targets()
                truncated = ~terminated  # every agent starts over on its new path
        if seen is not None and pstate is not None:  # what the drone believes replaces the privileged observation
            believed = task_observation(c, seen.quad, seen.tgt_pos_w, seen.tgt_vel_w, None, distance_m)
            obs = torch.where(pstate.active.unsqueeze(-1), believed, obs)
        history = None if state.history is None else hist.push(state.history, obs, action, c.obs_history_detached)
        nxt = TaskState(
            quad, time_s, action, episode_step, distance_m, state.noise_key, noise_step, redraw_step, pstate,
            world, history,
        )  # fmt: skip
        base_obs, obs = obs, hist.with_history(obs, history)

        if not auto_reset:
            return StepResult(nxt, obs, reward, terms, terminated, truncated, obs, seen, nxt)
        done = terminated | truncated
        tgt = self.target_state(time_s) if redrawn else tgt  # restarts begin on the new paths after a re-draw
        start = starts.random_start(c, self.generator, self.dtype)
        drawn = starts.random_distance(c, self.generator, self.dtype)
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
            p_r = records.select_rows(done, fresh, pstate)
            reset_state = reset_state._replace(perception=p_r)
            # Restarted agents that observe through the sensor see its fresh track; the others
            # keep the reset observation above (the true state, with the after-reset noise).
            believed = self._believed_obs(reset_state, p_r)
            new_obs = torch.where((done & p_r.active).unsqueeze(-1), believed, new_obs)
        if history is not None:  # restarted agents begin a history of their new start
            restarted = hist.fresh(new_obs, self.quad.hover_action, c.obs_history_steps)
            history_r = torch.where(done.reshape(-1, 1, 1), restarted, history)
            reset_state = reset_state._replace(history=history_r)
            new_obs = hist.with_history(new_obs, history_r)
        return StepResult(reset_state, new_obs, reward, terms, terminated, truncated, obs, seen, nxt)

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
            cam, tgt_vel_w, c.min_height_m,
        )
        finite = quad.is_finite() & torch.isfinite(action).all(-1)
        dist = (tgt_pos_w - quad.pos_w).detach().norm(dim=-1)
        terminated = (~finite) | (quad.pos_w[:, 2].detach() < c.min_height_m) | (dist > c.max_distance_m)
        # A non-finite agent contributes nothing, to the reward or to the logged terms; its next
        # state is a reset (NaNs never propagate).
        terms = RewardTerms(*(torch.where(finite, t, torch.zeros_like(t)) for t in terms))
        reward = terms.total()
        return terms, reward, terminated, task_observation(c, quad, tgt_pos_w, tgt_vel_w, noise, distance_m), finite

    def _reset_mix_eager(
        self, quad: QuadState, action: Tensor, episode_step: Tensor, obs: Tensor, done: Tensor,
        tgt_pos_w: Tensor, tgt_vel_w: Tensor, start: tuple[Tensor, ...],
        noise: tuple[Tensor, Tensor] | None, distance_m: Tensor,
    ) -> tuple[QuadState, Tensor, Tensor, Tensor]:  # fmt: skip
        """Done agents replaced by fresh starts (masked selects, pure): quad state, previous
        action, episode step and observation; the others keep theirs."""
        fresh = starts.start_state(self.quad, self.cfg, tgt_pos_w, tgt_vel_w, *start)
        quad_r = quad.where(done, fresh)
        hover = self.quad.hover_action.expand_as(action)
        prev_action = torch.where(done.unsqueeze(-1), hover, action)
        episode_step_r = torch.where(done, torch.zeros_like(episode_step), episode_step)
        # From fresh, not quad_r: equal on the done rows kept, no gradient path back (a smaller graph).
        reset_obs = task_observation(self.cfg, fresh, tgt_pos_w, tgt_vel_w, noise, distance_m)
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
        return records.detach(state)
