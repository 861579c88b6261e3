"""Simulator throughput benchmark (printed numbers; speed claims live here, never in tests).

Measures agent-steps/s of the CTBR control step (``substeps`` physics sub-steps each, motor lag
on) without gradient, eager and torch.compile'd, at several batch sizes, and with gradient
(forward + backward of a 32-step rollout).
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import torch

from stabletracker.dynamics import Quadrotor, SimConfig


def _steps_per_s(quad: Quadrotor, n: int, steps: int, grad: bool, horizon: int = 32) -> float:
    state = quad.initial_state(n)
    hover = quad.hover_action.expand(n, 4)
    gen = torch.Generator().manual_seed(0)
    noise = 0.01 * torch.randn(n, 4, generator=gen)
    if not grad:
        with torch.no_grad():
            for _ in range(3):  # warm-up (and compilation)
                state = quad.step_ctbr(state, hover + noise)
            t0 = time.perf_counter()
            for _ in range(steps):
                state = quad.step_ctbr(state, hover + noise)
            return n * steps / (time.perf_counter() - t0)
    actions = (hover + noise).unsqueeze(0).repeat(horizon, 1, 1).requires_grad_(True)

    def window() -> None:
        s = state
        loss = 0.0
        for k in range(horizon):
            s = quad.step_ctbr(s, actions[k])
            loss = loss + (s.pos_w * s.pos_w).sum()
        loss.backward()

    window()  # warm-up
    reps = max(1, steps // horizon)
    t0 = time.perf_counter()
    for _ in range(reps):
        window()
    return n * horizon * reps / (time.perf_counter() - t0)


def run_benchmark(
    sizes: Iterable[int] = (256, 4096),
    substeps: int = 6,
    steps: int = 200,
    compile_modes: Iterable[bool] = (False, True),
) -> list[dict]:
    """Print and return one row per (batch size, mode)."""
    sim = SimConfig(ctrl_dt_s=0.005 * substeps, physics_dt_s=0.005)
    rows = []
    print(
        f"simulator benchmark: CTBR step, {substeps} sub-steps of 5 ms, motor lag on, "
        f"float32, torch {torch.__version__}, {torch.get_num_threads()} threads"
    )
    print(f"{'agents':>7} {'mode':>9} {'no-grad steps/s':>16} {'grad (32-step fwd+bwd)':>23}")
    for compiled in compile_modes:
        for n in sizes:
            quad = Quadrotor(sim=sim)
            grad_quad = Quadrotor(sim=sim)
            if compiled:
                # Whole-step fusion for the no-grad rate; the sub-step kernel (what training uses)
                # for the gradient rate, because compiling the fused step's backward takes minutes.
                quad.compile("step")
                grad_quad.compile("substep")
            t0 = time.perf_counter()
            nograd = _steps_per_s(quad, n, steps if n <= 1024 else max(50, steps // 4), grad=False)
            warm = time.perf_counter() - t0
            withgrad = _steps_per_s(grad_quad, n, 64, grad=True)
            mode = "compiled" if compiled else "eager"
            rows.append(
                {
                    "agents": n,
                    "mode": mode,
                    "nograd_agent_steps_per_s": nograd,
                    "grad_agent_steps_per_s": withgrad,
                    "first_call_s": warm,
                }
            )
            print(f"{n:>7} {mode:>9} {nograd:>16.3g} {withgrad:>23.3g}", flush=True)
    return rows


def matmul_gflops(size: int = 512, batch: int = 256, reps: int = 200) -> float:
    """Measured dense float32 matmul throughput of a (batch x size) @ (size x size) product."""
    a, w = torch.randn(batch, size), torch.randn(size, size)
    for _ in range(10):
        a @ w
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ w
    return 2 * batch * size * size * reps / (time.perf_counter() - t0) / 1e9


def mlp_forward_flops(dims: tuple[int, ...]) -> float:
    """FLOPs of one forward pass of an MLP with layer widths ``dims`` (2 per multiply-add)."""
    return float(sum(2 * a * b for a, b in zip(dims[:-1], dims[1:], strict=True)))


def actor_flops_per_agent_step(hidden: tuple[int, ...], obs_dim: int = 16, act_dim: int = 4,
                               memory_dim: int = 0) -> float:  # fmt: skip
    """Forward + backward FLOPs of the actor per agent-step: backward ~ 2x forward. A recurrent
    actor (``memory_dim`` GRU units) adds its cell's three gates on [observation, h] and feeds h
    to the MLP too."""
    gru = 2 * 3 * memory_dim * (obs_dim + memory_dim)
    return 3 * (mlp_forward_flops((obs_dim + memory_dim, *hidden, act_dim)) + gru)


def network_flops_per_agent_step(cfg, act_dim: int = 4) -> float:
    """All matmul FLOPs one SHAC agent-step costs: the actor forward + backward, the target
    critic's values (one forward over every next observation, and forward + input gradient with
    the graph live on the window's last step's agents, ~1/horizon of them; the truncated agents
    before it are few and not counted) and the critic regression (``critic_iterations``
    forward + backward passes over every sample); the
    observation width is the config's task's (16, or 18 distance-conditioned), the critic's input
    the privileged one with ``privileged_critic``."""
    from stabletracker.task.privileged import critic_dim

    obs_dim = cfg.task.obs_dim
    total = actor_flops_per_agent_step(cfg.actor_hidden, obs_dim, act_dim, cfg.actor_memory_dim)
    if cfg.use_critic:
        critic_in = critic_dim(cfg.task) if cfg.privileged_critic else obs_dim
        critic = mlp_forward_flops((critic_in, *cfg.critic_hidden, 1))
        total += critic * (1 + 2 / cfg.horizon) + cfg.critic_iterations * 3 * critic
    return total


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _window_phases(algo) -> dict[str, float]:
    """Seconds of one window by phase: rollout (actor + simulator + target critic forward),
    backward through it, critic regression; and the actor's own forward + backward over the
    same number of steps (no simulator), the ceiling the actor alone allows."""
    out: dict[str, float] = {}
    t0 = time.perf_counter()
    loss, buf = algo.rollout_loss()
    out["rollout"] = time.perf_counter() - t0
    algo.actor_opt.zero_grad(set_to_none=True)
    out["backward"] = _timed(loss.backward)
    obs, rew, val, cut = (torch.stack(getattr(buf, k)) for k in ("obs", "rew", "val", "cut"))
    critic_in = torch.stack(buf.critic_in) if algo.cfg.privileged_critic else obs
    out["critic"] = _timed(lambda: algo._update_critic(critic_in, rew, val, cut)) if algo.cfg.use_critic else 0.0

    def actor_only() -> None:
        total, memory = 0.0, algo.actor.initial_memory(obs.shape[1])
        for o in obs:  # a recurrent actor's memory carried, as in the window
            action, memory = algo.actor.sample_step(o, memory, algo.policy_gen)
            total = total + action.sum()
        total.backward()

    out["actor_alone"] = _timed(actor_only)
    algo.actor_opt.zero_grad(set_to_none=True)
    return out


def run_training_benchmark(presets: Iterable[str] = ("quick", "paper"), windows: int = 3) -> list[dict]:
    """Agent-steps/s of SHAC training per preset, the fraction of the actor's matmul bound
    (docs/sources.md, our own early measurements) and of all networks' matmul bound, and where a window's time goes."""
    from stabletracker.algorithms.shac import SHAC, preset

    gflops = matmul_gflops()
    print(f"training benchmark: dense 512-wide matmul {gflops:.0f} GFLOP/s on this machine")
    rows = []
    for name in presets:
        cfg = preset(name)
        algo = SHAC(cfg, seed=0)
        for _ in range(2):  # compilation and warm-up
            algo.window()
        t0 = time.perf_counter()
        for _ in range(windows):
            algo.window()
        window_s = (time.perf_counter() - t0) / windows
        sps = cfg.steps_per_window / window_s
        actor_flops = actor_flops_per_agent_step(cfg.actor_hidden, cfg.task.obs_dim, memory_dim=cfg.actor_memory_dim)
        bound = gflops * 1e9 / actor_flops
        net_bound = gflops * 1e9 / network_flops_per_agent_step(cfg)
        phases = _window_phases(algo)
        row = {"preset": name, "agent_steps_per_s": sps, "actor_bound": bound, "network_bound": net_bound}
        rows.append({**row, "window_s": window_s, **{f"{k}_s": v for k, v in phases.items()}})
        print(
            f"{name:>6}: {sps:9.0f} agent-steps/s ({cfg.task.num_agents} agents, actor "
            f"{f'GRU {cfg.actor_memory_dim} + ' if cfg.actor_memory_dim else ''}"
            f"{'x'.join(map(str, cfg.actor_hidden))}); actor-matmul bound {bound:9.0f} -> "
            f"{100 * sps / bound:4.1f} % of it; bound of all networks (actor + critics) "
            f"{net_bound:9.0f} -> {100 * sps / net_bound:4.1f} %",
            flush=True,
        )
        print(
            f"        one window {window_s:.3f} s: rollout {phases['rollout']:.3f} s, backward "
            f"{phases['backward']:.3f} s, critic regression {phases['critic']:.3f} s, rest "
            f"{max(window_s - phases['rollout'] - phases['backward'] - phases['critic'], 0.0):.3f} s; "
            f"the actor alone (forward + backward, no simulator) {phases['actor_alone']:.3f} s = "
            f"{100 * cfg.steps_per_window / phases['actor_alone'] / bound:.0f} % of its bound",
            flush=True,
        )
    return rows
