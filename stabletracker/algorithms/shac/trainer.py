"""SHAC for the tracking task: BPTT windows through the differentiable simulator + a TD(lambda) critic.

Reads top to bottom: :meth:`SHAC.window` is one update (roll out ``horizon`` steps with the graph
live, actor loss = discounted rewards + discounted terminal value of the target critic on the
live final observation, backward, clipped AdamW step; then critic regression on TD(lambda)
targets; then Polyak target update and normaliser update). The loop around it (logging,
test-mode evaluation, checkpoints, resume) is :func:`stabletracker.algorithms.runner.train`, and
one whole training from a preset is :func:`stabletracker.algorithms.shac.run.train_shac`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from stabletracker import records
from stabletracker.algorithms.common import distributed as ddp
from stabletracker.algorithms.common.checkpoint import save_atomic
from stabletracker.algorithms.common.networks import Critic, RunningNorm, make_actor
from stabletracker.algorithms.common.policy import save_policy
from stabletracker.algorithms.shac.config import SHACConfig
from stabletracker.algorithms.shac.legacy import listed_task_state
from stabletracker.algorithms.shac.returns import td_lambda_targets
from stabletracker.algorithms.shac.window_start import decay_gradient, grad_leaves
from stabletracker.config import to_dict
from stabletracker.errors import NonFiniteError
from stabletracker.task import ACT_DIM, TaskState, TrackingTask
from stabletracker.task.privileged import critic_dim, critic_observation
from stabletracker.task.reward import RewardTerms

VALUE_BLOCK_ROWS = 4096  # rows per block of the target critic's batched pass (_target_values)


@dataclass
class Window:
    """What one BPTT window leaves for the critic and the logs (detached), per step of the
    horizon: the observation acted on, the reward, the bootstrap value V'(s_{t+1}) (0 after a
    termination) and whether the return is cut there; and the window's end state."""

    obs: list[Tensor] = field(default_factory=list)  # (N, obs_dim) each
    critic_in: list[Tensor] = field(default_factory=list)  # (N, critic input) each; privileged critic only
    rew: list[Tensor] = field(default_factory=list)  # (N,)
    val: list[Tensor] = field(default_factory=list)  # (N,)
    cut: list[Tensor] = field(default_factory=list)  # (N,) bool: episode end or window end
    terms: Tensor | None = None  # (terms,) sums over the window of the per-step means
    done: int = 0  # episode ends in the window
    state: TaskState | None = None  # after the last step (graph live)
    last_obs: Tensor | None = None
    memory: Tensor | None = None  # the actor's memory after the last step (graph live)


class SHAC:
    def __init__(self, cfg: SHACConfig, seed: int = 0, device: str = "cpu") -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        # Process settings (threads, flushing subnormal floats, which BPTT produces and x86 runs
        # 10-100x slower) are the caller's: stabletracker.runtime.configure_process, which every
        # command that trains calls. The constructor changes no process-wide state.
        # Under torch.distributed each rank simulates its own agents and scenes.
        self.rank = ddp.rank()
        seed_r = seed + 1000 * self.rank
        env_gen = torch.Generator(device=self.device).manual_seed(seed_r)
        self.task = TrackingTask(
            cfg.task, generator=env_gen, device=self.device, compile_dynamics=cfg.compile_dynamics
        )
        hover = self.task.quad.hover_action.cpu()
        # Network initialisation from the seed (the same on every rank), without moving the
        # caller's global random state.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.actor = make_actor(
                cfg.task.obs_dim, ACT_DIM, cfg.actor_hidden, cfg.actor_memory_dim,
                init_std=cfg.init_std, action_bias=hover, layer_norm=cfg.layer_norm,
            ).to(self.device)  # fmt: skip
            critic_in = critic_dim(cfg.task) if cfg.privileged_critic else cfg.task.obs_dim
            self.critic = Critic(critic_in, cfg.critic_hidden, cfg.layer_norm).to(self.device)
        # The critic's normaliser: the actor's (SHAC's), or its own over the privileged input.
        self.critic_norm = RunningNorm(critic_in).to(self.device) if cfg.privileged_critic else self.actor.norm
        if cfg.final_std > 0:  # scheduled, not learned (_set_lr)
            self.actor.log_std.requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.AdamW(
            self.actor.parameters(), cfg.actor_lr, betas=cfg.betas, weight_decay=cfg.weight_decay
        )
        self.critic_opt = torch.optim.AdamW(
            self.critic.parameters(), cfg.critic_lr, betas=cfg.betas, weight_decay=cfg.weight_decay
        )
        ddp.broadcast_parameters(self.actor)
        ddp.broadcast_parameters(self.critic)
        self.target_critic.load_state_dict(self.critic.state_dict())
        self.policy_gen = torch.Generator(device=self.device).manual_seed(seed_r + 1)
        self.shuffle_gen = torch.Generator(device=self.device).manual_seed(seed_r + 2)
        self.state, self.obs = self.task.reset()
        # The actor's memory per agent (a recurrent actor's hidden state; (N, 0) without one).
        self.memory = self.actor.initial_memory(self.task.num_agents)
        self.actor.norm.update(self.obs)
        if cfg.privileged_critic:
            self.critic_norm.update(self._critic_in(self.state, self.obs))
        self.global_steps = 0
        self.bad_updates = 0
        self.grad_norm_mean = 0.0  # EMA of accepted actor gradient norms (spike rejection)
        self.accepted_updates = 0
        self.spike_skips = 0  # consecutive

    # ------------------------------------------------------------------ schedule
    def _set_lr(self) -> float:
        """Cosine decay from the initial rates to ``lr_final_fraction`` of them (and of the
        policy std from ``init_std`` to ``final_std`` when that is set)."""
        cfg = self.cfg
        frac = min(1.0, self.global_steps / cfg.total_steps)
        cosine = 0.5 * (1 + math.cos(math.pi * frac))  # 1 -> 0
        scale = cfg.lr_final_fraction + (1 - cfg.lr_final_fraction) * cosine
        for opt, lr in ((self.actor_opt, cfg.actor_lr), (self.critic_opt, cfg.critic_lr)):
            for group in opt.param_groups:
                group["lr"] = lr * scale
        if cfg.final_std > 0:
            with torch.no_grad():
                self.actor.log_std.fill_(math.log(cfg.final_std + (cfg.init_std - cfg.final_std) * cosine))
        return cfg.actor_lr * scale

    # ------------------------------------------------------------------ one update
    def rollout_loss(self) -> tuple[Tensor, Window]:
        """Roll out one window from the current (detached) state with the graph live.

        Returns the actor loss -(sum_t gamma^t r_t + gamma^h V'(s_h)) / (h N), with episodes that
        end inside the window closed at their end (0 after termination, V' after truncation), and
        the detached buffers for the critic. Does not change parameters.
        """
        cfg, task, n = self.cfg, self.task, self.task.num_agents
        gamma = cfg.gamma
        state, obs = grad_leaves(task.cut(self.state)), self.obs.detach()
        memory = self.memory.detach()  # the window's graph begins here, as the state's does
        rew_acc = torch.zeros(n, device=self.device)
        discount = torch.ones(n, device=self.device)
        loss = torch.zeros((), device=self.device)
        buf = Window()
        final_in: list[Tensor] = []  # the critic's input at every next state (detached)
        terminated: list[Tensor] = []
        for t in range(cfg.horizon):
            action, memory = self.actor.sample_step(obs, memory, self.policy_gen)
            res = task.step(state, action)
            done = res.terminated | res.truncated
            cut = done | torch.full_like(done, t == cfg.horizon - 1)
            # V'(s_{t+1}) enters the loss only where the return is cut and the episode did not
            # terminate: every agent at the window's end, the truncated ones before it. Only those
            # rows run the target critic with the graph live (it ran forward and backward over all
            # N rows at every step); the values for the critic's targets come from one batched
            # pass without a graph after the loop (tests/algorithms/test_terminal_value.py).
            next_in = self._critic_in(res.final_state, res.final_obs)
            next_v = self._live_terminal_value(next_in, cut & ~res.terminated)
            rew_acc = rew_acc + discount * res.reward
            loss = (
                loss - torch.where(cut, rew_acc + gamma * discount * next_v, torch.zeros_like(rew_acc)).sum()
            )
            rew_acc = torch.where(cut, torch.zeros_like(rew_acc), rew_acc)
            discount = torch.where(cut, torch.ones_like(discount), discount * gamma)
            buf.obs.append(obs.detach())
            if cfg.privileged_critic:  # else the critic regresses on ``obs`` itself
                with torch.no_grad():
                    buf.critic_in.append(self._critic_in(state, obs))
            final_in.append(next_in.detach())
            terminated.append(res.terminated)
            buf.rew.append(res.reward.detach())
            buf.cut.append(cut)
            term_means = torch.stack(res.terms).detach().mean(-1)
            buf.terms = term_means if buf.terms is None else buf.terms + term_means
            buf.done += int(done.sum())
            state, obs = decay_gradient(res.state, cfg.gradient_decay), res.obs
            # An agent that restarted begins its memory afresh: nothing of the last episode is its past.
            memory = self.actor.restart_memory(memory, done)
        buf.val = list(self._target_values(torch.stack(final_in), torch.stack(terminated)))
        buf.state, buf.last_obs, buf.memory = state, obs, memory
        return loss / (cfg.horizon * n), buf

    def window(self) -> dict[str, float]:
        """One SHAC update: actor step on the window loss, critic regression, target/normaliser update."""
        cfg, task, n = self.cfg, self.task, self.task.num_agents
        lr = self._set_lr()
        loss, buf = self.rollout_loss()
        state, obs = buf.state, buf.last_obs
        rew_buf, val_buf, cut_buf = buf.rew, buf.val, buf.cut
        terms_sum, done_count = buf.terms, buf.done

        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        ddp.average_gradients(self.actor.parameters())
        grad_norm = torch.nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.actor_grad_clip)
        finite = ddp.all_ranks_true(bool(torch.isfinite(loss)) and bool(torch.isfinite(grad_norm)))
        spike = finite and self._is_spike(float(grad_norm))
        if not finite:  # skip the update, keep going from a detached, re-validated state
            self.bad_updates += 1
            if self.bad_updates >= cfg.max_bad_updates:
                raise NonFiniteError(
                    f"{self.bad_updates} consecutive non-finite actor updates; "
                    "lower the learning rates or the horizon"
                )
        elif not spike:  # a spike skips the step; the environment carries on either way
            self.actor_opt.step()
            self.bad_updates = 0
        self.state, self.obs = task.cut(state), obs.detach()
        self.memory = buf.memory.detach()

        obs_all = torch.stack(buf.obs)
        critic_all = torch.stack(buf.critic_in) if cfg.privileged_critic else obs_all
        critic_loss = (
            self._update_critic(critic_all, torch.stack(rew_buf), torch.stack(val_buf), torch.stack(cut_buf))
            if cfg.use_critic
            else 0.0
        )
        self.actor.norm.update(obs_all)
        if cfg.privileged_critic:
            self.critic_norm.update(critic_all)
        self.global_steps += cfg.horizon * n * ddp.world_size()
        mean_terms = (terms_sum / cfg.horizon).tolist()
        out = {
            "losses/actor": float(loss.detach()),
            "losses/critic": critic_loss,
            "losses/actor_grad_norm": float(grad_norm),
            "charts/lr": lr,
            "charts/skipped_update": 0.0 if finite else 1.0,
            "charts/spike_skipped_update": 1.0 if spike else 0.0,
            "reward/mean_per_step": float(torch.stack(rew_buf).mean()),
            "charts/episode_ends_per_window": float(done_count),
            "charts/policy_std": float(self.actor.log_std.detach().exp().mean()),
        }
        out.update({f"reward/{k}": v for k, v in zip(RewardTerms._fields, mean_terms, strict=True)})
        return out

    def _target_value(self, critic_in: Tensor) -> Tensor:
        """V'(x) of the target critic for critic inputs (..., dim); 0 without a critic (ablation)."""
        if not self.cfg.use_critic:
            return critic_in.new_zeros(critic_in.shape[:-1])
        return self.target_critic(self.critic_norm(critic_in.reshape(-1, critic_in.shape[-1]))).reshape(
            critic_in.shape[:-1])

    def _live_terminal_value(self, next_in: Tensor, needed: Tensor) -> Tensor:
        """V'(s_{t+1}) with the graph live on the ``needed`` rows, 0 on the others."""
        zeros = torch.zeros(needed.shape[0], device=self.device)
        if not self.cfg.use_critic:  # the ablation: no critic, no rows to find
            return zeros
        rows = needed.nonzero().squeeze(1)
        return zeros.index_put((rows,), self._target_value(next_in[rows])) if rows.numel() else zeros

    @torch.no_grad()
    def _target_values(self, next_in: Tensor, terminated: Tensor) -> Tensor:
        """(h, N) bootstrap values V'(s_{t+1}) for the critic's TD(lambda) targets, 0 after a
        termination, in one pass over the window, taken in blocks of rows: each row's value is
        its own (equal to the unblocked pass bit for bit on this CPU), and a block's layers stay
        in cache where the window's 32,768 rows did not (the pass took 44 ms in one piece and
        14 ms in blocks of 4,096, a 2 x 128 critic on this 2-core CPU)."""
        flat = next_in.reshape(-1, next_in.shape[-1])
        values = torch.cat([self._target_value(block) for block in flat.split(VALUE_BLOCK_ROWS)])
        return torch.where(terminated, 0.0, values.reshape(terminated.shape))

    def _critic_in(self, state: TaskState, obs: Tensor) -> Tensor:
        """The critic's input for ``state`` observed as ``obs``: ``obs`` itself, or with
        ``privileged_critic`` what only the simulator knows appended (task/privileged.py)."""
        return critic_observation(self.task, state, obs) if self.cfg.privileged_critic else obs

    def _is_spike(self, grad_norm: float) -> bool:
        """Spike rejection (``grad_spike_factor``): True to skip this update. Same on every rank
        (the norm is of the all-reduced gradient)."""
        cfg = self.cfg
        warm = self.accepted_updates >= 20
        if cfg.grad_spike_factor > 0 and warm and grad_norm > cfg.grad_spike_factor * self.grad_norm_mean:
            self.spike_skips += 1
            if self.spike_skips < cfg.spike_max_skips:
                return True
            self.grad_norm_mean = grad_norm  # the scale has changed for good: restart from it
        self.spike_skips = 0
        self.accepted_updates += 1
        rate = 1.0 / min(self.accepted_updates, 20)  # running mean, then an EMA over ~20 windows
        self.grad_norm_mean += rate * (grad_norm - self.grad_norm_mean)
        return False

    def _update_critic(self, obs: Tensor, rew: Tensor, next_v: Tensor, cut: Tensor) -> float:
        cfg = self.cfg
        with torch.no_grad():
            targets = td_lambda_targets(rew, next_v, cut, cfg.gamma, cfg.td_lambda).reshape(-1)
            x = self.critic_norm(obs).reshape(-1, obs.shape[-1])
        total, count = 0.0, 0
        batch = max(1, x.shape[0] // cfg.critic_minibatches)
        for _ in range(cfg.critic_iterations):
            perm = torch.randperm(x.shape[0], generator=self.shuffle_gen, device=self.device)
            for i in range(cfg.critic_minibatches):
                idx = perm[i * batch : (i + 1) * batch]
                mse = (self.critic(x[idx]) - targets[idx]).pow(2).mean()
                if not ddp.all_ranks_true(bool(torch.isfinite(mse))):
                    continue  # e.g. after a non-finite window: skipped, never applied (NaN would stay)
                self.critic_opt.zero_grad(set_to_none=True)
                mse.backward()
                ddp.average_gradients(self.critic.parameters())
                torch.nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.critic_grad_clip)
                self.critic_opt.step()
                total, count = total + float(mse.detach()), count + 1
        with torch.no_grad():
            for p_t, p in zip(self.target_critic.parameters(), self.critic.parameters(), strict=True):
                p_t.copy_((1 - cfg.target_polyak) * p_t + cfg.target_polyak * p)
        return total / max(count, 1)

    # ------------------------------------------------------------------ checkpoint state
    def state_dict(self) -> dict[str, Any]:
        tgt = self.task.target
        return {
            "kind": "training",
            "algo": "shac",
            "config": to_dict(self.cfg),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            **({"critic_norm": self.critic_norm.state_dict()} if self.cfg.privileged_critic else {}),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "generators": {
                "env": self.task.generator.get_state(),
                "policy": self.policy_gen.get_state(),
                "shuffle": self.shuffle_gen.get_state(),
                "torch": torch.get_rng_state(),
            },
            # Every field of the state record, nested records as dicts (stabletracker/records.py).
            "task_state": records.to_tree(self.state),
            "obs": self.obs,
            **({"memory": self.memory} if self.actor.memory_dim else {}),
            "target": {
                "pos_w": tgt.pos_w,
                "vel_w": tgt.vel_w,
                "acc_w": tgt.acc_w,
                "curvature_inv_m": tgt.curvature_inv_m,
                "n_samples": tgt.n_samples,
                "periodic": tgt.periodic,
                "names": list(tgt.names),
                "dt_s": tgt.dt_s,
            },
            "counters": {
                "global_steps": self.global_steps,
                "bad_updates": self.bad_updates,
                "grad_norm_mean": self.grad_norm_mean,
                "accepted_updates": self.accepted_updates,
                "spike_skips": self.spike_skips,
            },
        }

    def load_state_dict(self, data: dict[str, Any]) -> None:
        from stabletracker.targets import SampledTrajectory

        self.actor.load_state_dict(data["actor"])
        self.critic.load_state_dict(data["critic"])
        self.target_critic.load_state_dict(data["target_critic"])
        if self.cfg.privileged_critic:
            self.critic_norm.load_state_dict(data["critic_norm"])
        self.actor_opt.load_state_dict(data["actor_opt"])
        self.critic_opt.load_state_dict(data["critic_opt"])
        g = data["generators"]
        self.task.generator.set_state(g["env"])
        self.policy_gen.set_state(g["policy"])
        self.shuffle_gen.set_state(g["shuffle"])
        torch.set_rng_state(g["torch"])
        ts, c = data["task_state"], data["counters"]
        self.state = records.from_tree(TaskState, ts if isinstance(ts["quad"], dict) else listed_task_state(ts, c))
        self.task.agent_keys = self.state.noise_key
        self.obs = data["obs"]
        if self.actor.memory_dim:
            self.memory = data["memory"]
        t = dict(data["target"])
        t["names"] = tuple(t["names"])
        self.task.target = SampledTrajectory(**t)
        self.global_steps, self.bad_updates = c["global_steps"], c["bad_updates"]
        # Checkpoints from before spike rejection lack these: start its statistics afresh.
        self.grad_norm_mean = float(c.get("grad_norm_mean", 0.0))
        self.accepted_updates = int(c.get("accepted_updates", 0))
        self.spike_skips = int(c.get("spike_skips", 0))

    def save(self, run_dir: Path, meta: dict[str, Any]) -> None:
        if self.rank != 0:  # rank 0 writes; the others hold identical parameters
            return
        save_atomic(self.state_dict(), run_dir / "checkpoint.pt")
        save_policy(
            run_dir / "policy.pt",
            self.actor,
            "shac",
            self.cfg.actor_hidden,
            self.cfg.layer_norm,
            self.cfg.task,
            {**meta, "global_steps": self.global_steps},
        )
