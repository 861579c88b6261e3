"""The batched, differentiable quadrotor: rate controller, mixer, motor lag, rigid-body integrator.

Physics (paper Eq. dynamics), per physics sub-step of ``dt = physics_dt_s``:

    p' = v,   v' = R (f + d) / m + g,   q' = q ⊗ (0, w) / 2,   w' = J^-1 (tau - w x J w)

with f = (0, 0, sum T_i) along body z, body-frame drag d = -(k_lin v_b + k_quad v_b |v_b|) per
axis on the velocity relative to the air, v_b = R^T (v - w_wind) (no wind unless a step is given
one), and tau from the X-layout allocation of the rotor thrusts T_i. Integration is
semi-implicit (symplectic) Euler: velocities first, then positions and attitude with the new
velocities; the quaternion is renormalised after each sub-step. Rotor thrusts follow their
commands through an exactly discretised first-order lag, alpha = 1 - exp(-dt / tau_m).

Two public entry points, each one control step of ``ctrl_dt_s`` (= ``substeps`` sub-steps):

* :meth:`Quadrotor.step_rotor` takes per-rotor thrust commands in newtons;
* :meth:`Quadrotor.step_ctbr` takes CTBR actions in [-1, 1]^4 (collective thrust, body rates),
  runs the PD body-rate controller and the mixer at every sub-step, as a flight controller would.

A :class:`~stabletracker.dynamics.params.Plant` makes the flown vehicle (mass, inertia, rotor
thrust gain and lag) differ from the airframe the flight controller is set up for; the default
changes nothing. An optional FIFO delays the command by ``command_delay_steps`` control steps. Saturations are a
hard clamp by default (zero gradient outside the limits); ``SimConfig.saturation =
"straight_through"`` passes gradients through them instead, which wrecked BPTT training
(docs/dynamics.md).
Everything is out-of-place, so mid-rollout resets (``QuadState.where``) and ``backward()`` work.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.dynamics.actuation import allocation_matrix, collective_thrust_n, hover_command
from stabletracker.dynamics.columns import clamp_straight_through, columns, const_matvec
from stabletracker.dynamics.params import Airframe, Plant, SimConfig
from stabletracker.dynamics.rotations import (
    Parts,
    cross_parts,
    quat_mul_parts,
    rotate_inv_parts,
    rotate_parts,
    rotmat_parts,
)
from stabletracker.dynamics.state import AgentPlant, QuadState
from stabletracker.dynamics.warmup import start_compile_warmup


class _Parts(NamedTuple):
    """The evolving part of a QuadState as component columns, each (N,): what the step loops over."""

    pos: Parts
    quat: Parts
    vel: Parts
    omega: Parts
    thrust: Parts
    drag_lin: Parts
    drag_quad: Parts

    @staticmethod
    def of(state: QuadState) -> _Parts:
        return _Parts(
            state.pos_w.unbind(-1),
            state.quat_wxyz.unbind(-1),
            state.vel_w.unbind(-1),
            state.omega_b.unbind(-1),
            state.motor_thrust_n.unbind(-1),
            state.drag_lin_nspm.unbind(-1),
            state.drag_quad_ns2pm2.unbind(-1),
        )

    def into(self, state: QuadState, cmd_queue: Tensor) -> QuadState:
        return state._replace(
            pos_w=columns(self.pos),
            quat_wxyz=columns(self.quat),
            vel_w=columns(self.vel),
            omega_b=columns(self.omega),
            motor_thrust_n=columns(self.thrust),
            cmd_queue=cmd_queue,
        )


class _Body(NamedTuple):
    """The rigid body and rotors one sub-step integrates, per agent (N,) each (or Python floats
    for the Quadrotor's own plant): mass kg, inertia kg m^2 per body axis, rotor thrust gain,
    and the motor lag's per-sub-step factor alpha = 1 - exp(-dt / tau)."""

    mass_kg: Tensor | float
    inertia_kgm2: tuple[Tensor | float, ...]
    thrust_gain: Tensor | float
    motor_alpha: Tensor | float


class Quadrotor:
    """N quadrotors of one airframe. Holds constant tensors; the state lives in :class:`QuadState`."""

    def __init__(
        self,
        airframe: Airframe | None = None,
        sim: SimConfig | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        plant: Plant | None = None,
    ) -> None:
        self.airframe = airframe or Airframe()
        self.sim = sim or SimConfig()
        self.plant = plant or Plant()
        self.airframe.validate_against(self.sim.gravity_mps2)
        self.plant.validate_against(self.airframe, self.sim.gravity_mps2)
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.dtype = dtype
        af, sim = self.airframe, self.sim
        # Constants are Python floats: they are baked into the compiled kernel and adopt the
        # state's dtype and device, so one Quadrotor serves float32/float64 alike.
        # The airframe's mass and inertia are the flight controller's model (the CTBR map, the rate
        # loop, and what the SO(3) baselines read); the rigid body integrates the plant's.
        self.mass_kg = af.mass_kg
        self.inertia_kgm2 = tuple(af.inertia_kgm2)
        self.body_mass_kg = af.mass_kg * self.plant.mass_scale
        self.body_inertia_kgm2 = tuple(j * self.plant.inertia_scale for j in af.inertia_kgm2)
        self.thrust_gain = self.plant.thrust_scale
        self.gravity_mps2 = sim.gravity_mps2
        alloc = allocation_matrix(af)
        self.alloc: list[list[float]] = alloc.tolist()
        self.alloc_inv: list[list[float]] = torch.linalg.inv(alloc).tolist()
        self.max_thrust_n = af.max_thrust_per_rotor_n
        tau = af.motor_time_constant_s if self.plant.motor_time_constant_s is None else self.plant.motor_time_constant_s
        self.motor_time_constant_s = tau  # the rotors' true lag, s
        self.motor_alpha = 1.0 if tau == 0 else 1.0 - math.exp(-sim.physics_dt_s / tau)
        self.rate_kp = tuple(af.rate_kp_per_s)
        self.rate_kd = tuple(af.rate_kd_s)
        self.max_rate_radps = tuple(af.ctbr_max_rate_radps)
        self.max_acc_mps2 = af.ctbr_max_acc_g * sim.gravity_mps2
        self.dt_s = sim.physics_dt_s
        self.substeps = sim.substeps
        self._clamp: Callable[[Tensor, float, float], Tensor] = (
            clamp_straight_through if sim.saturation == "straight_through" else torch.clamp
        )
        self._ctbr_impl = self._step_ctbr
        self._rotor_impl = self._step_rotor
        self._controlled_substep = self._controlled_substep_eager
        self.compiled = False

    # ----------------------------------------------------------------- set-up helpers
    @property
    def hover_thrust_n(self) -> float:
        """Total thrust that balances gravity (N)."""
        return self.mass_kg * self.sim.gravity_mps2

    @property
    def hover_action(self) -> Tensor:
        """(4,) CTBR action that hovers: u0 = 2 m g / (m a_max) - 1, zero rates."""
        u0 = hover_command(self.sim.gravity_mps2, self.max_acc_mps2)
        return torch.tensor([u0, 0.0, 0.0, 0.0], dtype=self.dtype, device=self.device)

    @property
    def hover_rotor_thrust_n(self) -> Tensor:
        """(4,) per-rotor thrusts that hover."""
        return torch.full((4,), self.hover_thrust_n / 4, dtype=self.dtype, device=self.device)

    def initial_state(
        self,
        num_agents: int,
        pos_w: Tensor | None = None,
        quat_wxyz: Tensor | None = None,
        vel_w: Tensor | None = None,
        omega_b: Tensor | None = None,
        drag_scale: Tensor | None = None,
        queue_fill: Tensor | None = None,
    ) -> QuadState:
        """A state record with rotors at hover thrust. ``drag_scale`` (N, 1) or (N, 3) multiplies
        the airframe drag coefficients (domain randomisation); ``queue_fill`` (4,) is the command
        the delay queue starts with (default: the hover CTBR action; use
        :attr:`hover_rotor_thrust_n` with :meth:`step_rotor`)."""
        n, kw = num_agents, {"dtype": self.dtype, "device": self.device}

        def zeros3() -> Tensor:  # a fresh tensor per field: no aliasing between state entries
            return torch.zeros(n, 3, **kw)

        quat = quat_wxyz if quat_wxyz is not None else torch.tensor([1.0, 0, 0, 0], **kw).expand(n, 4)
        scale = drag_scale if drag_scale is not None else torch.ones(n, 1, **kw)
        fill = queue_fill if queue_fill is not None else self.hover_action
        delay = self.sim.command_delay_steps

        def col(x: Tensor) -> Tensor:  # the step's storage layout, so compiled code never re-specialises
            return columns(x.to(**kw).expand(n, x.shape[-1]).unbind(-1))

        return QuadState(
            pos_w=col(pos_w if pos_w is not None else zeros3()),
            quat_wxyz=col(quat),
            vel_w=col(vel_w if vel_w is not None else zeros3()),
            omega_b=col(omega_b if omega_b is not None else zeros3()),
            motor_thrust_n=col(self.hover_rotor_thrust_n),
            # repeat, not expand + clone: with no delay that keeps the (N, 0, 4) queue's strides
            # (0, 0, 1), and compiled code guarded on them re-compiles once the step's (4, 4, 1) come.
            cmd_queue=fill.to(**kw).reshape(1, 1, 4).repeat(n, delay, 1),
            drag_lin_nspm=col(torch.as_tensor(self.airframe.drag_lin_nspm, **kw) * scale.to(**kw)),
            drag_quad_ns2pm2=col(torch.as_tensor(self.airframe.drag_quad_ns2pm2, **kw) * scale.to(**kw)),
        )

    # ----------------------------------------------------------------- building blocks
    def _ctbr_setpoint(self, action: Tensor) -> tuple[Tensor, Parts]:
        """CTBR action (N, 4) in [-1, 1] -> (collective thrust (N,) N, body-rate setpoint parts rad/s)."""
        u = self._clamp(action, -1.0, 1.0).unbind(-1)
        thrust_n = collective_thrust_n(u[0], self.mass_kg, self.max_acc_mps2)
        return thrust_n, tuple(u[i + 1] * self.max_rate_radps[i] for i in range(3))

    def _rate_controller(self, x: _Parts, thrust_n: Tensor, omega_des: Parts) -> Parts:
        """PD body-rate loop + mixer -> rotor thrust command parts, clamped to [0, T_max].

        tau = J Kp (w_d - w) + w x J w - J Kd dw/dt, where dw/dt is the angular acceleration the
        current rotor thrusts produce (a model-based derivative: no extra filter state needed).
        """
        j = self.inertia_kgm2
        gyro = cross_parts(x.omega, tuple(j[i] * x.omega[i] for i in range(3)))
        tau_now = const_matvec(self.alloc[1:], x.thrust)
        tau_des = tuple(
            j[i]
            * (
                self.rate_kp[i] * (omega_des[i] - x.omega[i])
                - self.rate_kd[i] * (tau_now[i] - gyro[i]) / j[i]
            )
            + gyro[i]
            for i in range(3)
        )
        cmd = const_matvec(self.alloc_inv, (thrust_n, *tau_des))
        return tuple(self._clamp(c, 0.0, self.max_thrust_n) for c in cmd)

    def _body(self, plant: AgentPlant | None) -> _Body:
        """What a sub-step integrates: the Quadrotor's own plant (Python floats), or with a
        per-agent ``plant`` its factors on top of it and the agents' own motor lags."""
        if plant is None:
            return _Body(self.body_mass_kg, self.body_inertia_kgm2, self.thrust_gain, self.motor_alpha)
        tau = plant.motor_time_constant_s
        # 1 - exp(-dt / tau) as -expm1 (exact for small dt / tau); tau = 0: the rotor follows at once.
        alpha = torch.where(tau > 0, -torch.expm1(-self.dt_s / tau.clamp(min=1e-9)), torch.ones_like(tau))
        return _Body(
            self.body_mass_kg * plant.mass_scale,
            tuple(j * plant.inertia_scale for j in self.body_inertia_kgm2),
            self.thrust_gain * plant.thrust_scale,
            alpha,
        )

    def _substep(self, x: _Parts, rotor_cmd_n: Parts, wind: Parts | None = None, body: _Body | None = None) -> _Parts:
        """Advance one physics sub-step of ``physics_dt_s`` under rotor thrust commands, in the
        air velocity ``wind`` (world, m/s; None: still air), for ``body`` (None: the Quadrotor's plant)."""
        m, j, gain, alpha = body if body is not None else self._body(None)
        dt = self.dt_s
        if not (isinstance(gain, float) and gain == 1.0):  # Python-level: the nominal plant runs the same ops
            rotor_cmd_n = tuple(c * gain for c in rotor_cmd_n)
        thrust = tuple(t + alpha * (c - t) for t, c in zip(x.thrust, rotor_cmd_n, strict=True))
        wrench = const_matvec(self.alloc, thrust)  # collective, tau_x, tau_y, tau_z
        rows = rotmat_parts(x.quat)
        air = x.vel if wind is None else tuple(v - w for v, w in zip(x.vel, wind, strict=True))
        vel_b = rotate_inv_parts(rows, air)  # drag acts on the velocity relative to the air
        force_b = tuple(
            -(x.drag_lin[i] * vel_b[i] + x.drag_quad[i] * vel_b[i] * vel_b[i].abs())
            + (wrench[0] if i == 2 else 0.0)
            for i in range(3)
        )
        acc_w = rotate_parts(rows, force_b)
        vel = tuple(x.vel[i] + (acc_w[i] / m - (self.gravity_mps2 if i == 2 else 0.0)) * dt for i in range(3))
        gyro = cross_parts(x.omega, tuple(j[i] * x.omega[i] for i in range(3)))
        omega = tuple(x.omega[i] + (wrench[i + 1] - gyro[i]) / j[i] * dt for i in range(3))
        dq = quat_mul_parts(x.quat, (torch.zeros_like(omega[0]), *omega))
        quat = tuple(q + (0.5 * dt) * d for q, d in zip(x.quat, dq, strict=True))
        inv_norm = torch.rsqrt(sum(q * q for q in quat))
        return x._replace(
            pos=tuple(p + v * dt for p, v in zip(x.pos, vel, strict=True)),
            quat=tuple(q * inv_norm for q in quat),
            vel=vel,
            omega=omega,
            thrust=thrust,
        )

    def ctbr_command(
        self, state: QuadState, action: Tensor, plant: AgentPlant | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """What :meth:`step_ctbr` hands its rate controller for CTBR ``action`` (N, 4): collective
        thrust (N,) N, body-rate setpoint (N, 3) rad/s, and the new delay queue (``plant``: the
        agents' own delays). For a second simulator that flies the same command (dynamics/rotorpy_sim.py)."""
        applied, queue = self._delay(state, action, None if plant is None else plant.delay_steps)
        thrust_n, omega_des = self._ctbr_setpoint(applied)
        return thrust_n, torch.stack(omega_des, -1), queue

    def rate_controller(self, state: QuadState, thrust_n: Tensor, omega_des_b: Tensor) -> Tensor:
        """Rotor thrust commands (N, 4) from collective thrust (N,) and body-rate setpoint (N, 3)."""
        return torch.stack(self._rate_controller(_Parts.of(state), thrust_n, omega_des_b.unbind(-1)), -1)

    def substep(
        self, state: QuadState, rotor_cmd_n: Tensor, wind_w: Tensor | None = None, plant: AgentPlant | None = None
    ) -> QuadState:
        """One physics sub-step under rotor thrust commands (N, 4) in wind ``wind_w`` (N, 3) m/s,
        world (None: still air), for the agents' vehicles ``plant`` (None: the Quadrotor's); the
        delay queue is untouched."""
        wind = None if wind_w is None else wind_w.unbind(-1)
        x = self._substep(_Parts.of(state), rotor_cmd_n.unbind(-1), wind, self._body(plant))
        return x.into(state, state.cmd_queue)

    def _delay(self, state: QuadState, command: Tensor, delay_steps: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Push ``command`` into the FIFO, pop the one due now. Returns (applied, new queue).

        The queue holds the last D commands (D = ``command_delay_steps``); ``delay_steps`` (N,)
        picks each agent's own delay k <= D: the command sent k steps ago (None: k = D for all)."""
        depth = state.cmd_queue.shape[1]
        if depth == 0:
            return command, state.cmd_queue
        queue = torch.cat((state.cmd_queue, command.unsqueeze(1)), dim=1)  # (N, D + 1, 4), oldest first
        # The kept part as a tensor of its own (not a view into the longer one): laid out as a
        # fresh queue is, so compiled code guarded on its strides never re-specialises.
        kept = queue[:, 1:].contiguous()
        if delay_steps is None:
            return queue[:, 0], kept
        idx = (depth - delay_steps.clamp(0, depth)).reshape(-1, 1, 1).expand(-1, 1, queue.shape[-1])
        return queue.gather(1, idx).squeeze(1), kept

    def _controlled_substep_eager(
        self, x: _Parts, thrust_n: Tensor, omega_des: Parts, wind: Parts | None = None, body: _Body | None = None
    ) -> _Parts:
        return self._substep(x, self._rate_controller(x, thrust_n, omega_des), wind, body)

    def _step_ctbr(
        self, state: QuadState, action: Tensor, wind: Parts | None = None, plant: AgentPlant | None = None
    ) -> QuadState:
        applied, queue = self._delay(state, action, None if plant is None else plant.delay_steps)
        thrust_n, omega_des = self._ctbr_setpoint(applied)
        body = None if plant is None else self._body(plant)
        x = _Parts.of(state)
        for _ in range(self.substeps):
            x = self._controlled_substep(x, thrust_n, omega_des, wind, body)
        return x.into(state, queue)

    def _step_rotor(
        self, state: QuadState, rotor_cmd_n: Tensor, wind: Parts | None = None, plant: AgentPlant | None = None
    ) -> QuadState:
        applied, queue = self._delay(state, rotor_cmd_n, None if plant is None else plant.delay_steps)
        cmd = self._clamp(applied, 0.0, self.max_thrust_n).unbind(-1)
        body = self._body(plant)
        x = _Parts.of(state)
        for _ in range(self.substeps):
            x = self._substep(x, cmd, wind, body)
        return x.into(state, queue)

    # ----------------------------------------------------------------- public steps
    # ``wind_w`` (N, 3) m/s, world: the air velocity, held over the control step (gusts vary on
    # the scale of seconds, not of a 30 ms step); None: still air, the exact physics of before.
    # ``plant``: each agent's own vehicle (AgentPlant, domain randomisation); None: the Quadrotor's.
    def step_ctbr(
        self, state: QuadState, action: Tensor, wind_w: Tensor | None = None, plant: AgentPlant | None = None
    ) -> QuadState:
        """One control step under CTBR actions (N, 4) in [-1, 1], in wind ``wind_w``."""
        wind = None if wind_w is None else wind_w.unbind(-1)
        return self._ctbr_impl(state, columns(action.unbind(-1)), wind, plant)

    def step_rotor(
        self, state: QuadState, rotor_cmd_n: Tensor, wind_w: Tensor | None = None, plant: AgentPlant | None = None
    ) -> QuadState:
        """One control step under per-rotor thrust commands (N, 4) in newtons, in wind ``wind_w``."""
        wind = None if wind_w is None else wind_w.unbind(-1)
        return self._rotor_impl(state, columns(rotor_cmd_n.unbind(-1)), wind, plant)

    def compile(self, granularity: str = "step", **compile_kwargs: object) -> Quadrotor:
        """Use torch.compile (in place, returns self); results equal the eager ones.

        ``granularity="step"`` fuses a whole control step (all sub-steps) into one kernel: the
        fastest without gradient, but compiling its backward takes minutes on a small CPU.
        ``"substep"`` compiles one controller + physics sub-step and loops over it: compiles in
        tens of seconds with autograd and runs ~8x faster than eager, so training uses it.
        If compilation is unavailable the eager functions stay and a warning says why.
        """
        if granularity not in ("step", "substep"):
            raise ValueError(f"granularity must be 'step' or 'substep', got {granularity!r}")
        # pragma: no mutate start
        # (Which implementation runs, not what it computes: compiled and eager results are equal
        # by design, so mutmut's tests cannot tell these mutants apart; docs/testing.md.)
        start_compile_warmup()  # a first run's one-time caches, built while the caller sets up
        try:
            import torch._dynamo  # noqa: F401

            kwargs = {"dynamic": False, **compile_kwargs}
            if granularity == "step":
                self._ctbr_impl = torch.compile(self._step_ctbr, **kwargs)
                self._rotor_impl = torch.compile(self._step_rotor, **kwargs)
            else:
                self._controlled_substep = torch.compile(self._controlled_substep_eager, **kwargs)
            self.compiled = True
        except Exception as exc:  # pragma: no cover - platform dependent
            import warnings

            warnings.warn(f"torch.compile unavailable, using eager dynamics: {exc}", stacklevel=2)
        # pragma: no mutate end
        return self
