"""PPO / SAC baselines: Stable-Baselines3's own ``learn()`` on the tracking task, in our run folder.

Use (what ``stabletracker train --algo ppo|sac`` calls)::

    from stabletracker.algorithms.sb3 import train_sb3
    summary = train_sb3("ppo", "quick", Path("runs/ppo_quick_s0"), seed=0, command="...",
                        overrides={"learning_rate": 2e-4}, resume=False)
    summary = train_sb3("ppo", "quick", Path("runs/ppo_quick_s0"), seed=0, command="...",
                        overrides={"total_steps": 8_000_000}, resume=True)   # continue / extend

The run folder matches SHAC's: ``config.yaml`` (algo, seed, command + the resolved config),
``metrics.csv`` and ``tb/`` (SHAC's tags where they apply: ``reward/mean_per_step``,
``reward/<term>``, ``eval/*`` from :func:`~stabletracker.algorithms.runner.test_mode` on the
held-out paths with the deterministic action, ``charts/agent_steps_per_s``, ``losses/actor``,
``losses/critic``, ``charts/lr``), ``policy.pt`` (readable by ``LearnedPolicy.load``),
``checkpoint.pt`` and ``summary.json``. ``sb3/`` holds SB3's files for resuming: the model zip,
the ``VecNormalize`` statistics and, for SAC, the replay buffer (SB3 pickles: load only your own
runs). Each is written to a temporary file and renamed; ``checkpoint.pt`` (atomic, written last)
names the set to resume from, so a crash at any moment leaves a consistent checkpoint.

Resume restores weights, optimisers, normaliser, replay buffer and the step count, and continues
``learn(reset_num_timesteps=False)``; episodes restart from fresh random starts (SB3 keeps no env
state in its files) with generators re-seeded from (seed, steps), so no start sequence repeats.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
from torch import nn

from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import SQUASH_ACTORS, save_policy
from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.algorithms.runner import test_mode
from stabletracker.algorithms.sb3.config import CONFIGS, PPOConfig, SACConfig, preset, replace_nested
from stabletracker.algorithms.sb3.vec_env import TrackingVecEnv
from stabletracker.algorithms.session import Session, run_metadata
from stabletracker.atomic import write_atomic
from stabletracker.config import to_dict
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.task import ACT_DIM, TrackingTask

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
SQUASH = {"ppo": "clip", "sac": "tanh"}  # SB3's deterministic action: clipped mean / tanh(mean)
OBS_CLIP = 10.0  # VecNormalize's clip_obs; must equal RunningNorm's clip for an exact export
_RENAMED = {"train/policy_gradient_loss": "losses/actor", "train/actor_loss": "losses/actor",
            "train/value_loss": "losses/critic", "train/critic_loss": "losses/critic",
            "train/learning_rate": "charts/lr", "train/std": "charts/policy_std",
            "train/ent_coef": "charts/ent_coef", "train/n_updates": "charts/n_updates"}


# ---------------------------------------------------------------------- environment and model
def make_env(cfg: PPOConfig | SACConfig, seed: int, device: str) -> tuple[TrackingVecEnv, VecNormalize]:
    """The raw adapter (for its statistics) and the normalised env SB3 trains on."""
    task = TrackingTask(cfg.task, generator=torch.Generator(device=device).manual_seed(seed), device=device)
    raw = TrackingVecEnv(task)
    env = VecNormalize(VecMonitor(raw), norm_obs=True, norm_reward=cfg.normalize_reward,
                       clip_obs=OBS_CLIP, gamma=cfg.gamma)
    return raw, env


def build_model(algo: str, cfg: PPOConfig | SACConfig, env: VecNormalize, seed: int,
                device: str) -> BaseAlgorithm:
    """SB3's PPO or SAC with the paper's 3 x 512 ELU networks; mean head at hover if asked."""
    hidden = list(cfg.hidden)
    if isinstance(cfg, PPOConfig):
        model: BaseAlgorithm = PPO(
            "MlpPolicy", env, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
            batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
            vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm, seed=seed, device=device,
            policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}, "activation_fn": nn.ELU,
                           "log_std_init": math.log(cfg.init_std)})
    else:
        model = SAC(
            "MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
            learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau,
            gamma=cfg.gamma, train_freq=(cfg.train_freq, "step"), gradient_steps=cfg.gradient_steps,
            ent_coef=f"auto_{cfg.ent_coef_init}", target_entropy=cfg.target_entropy, seed=seed,
            device=device, policy_kwargs={"net_arch": {"pi": hidden, "qf": hidden}, "activation_fn": nn.ELU})
    if cfg.hover_init:
        raw = env.unwrapped
        assert isinstance(raw, TrackingVecEnv)
        _init_hover(model, raw.task.quad.hover_action.detach().cpu().float())
    return model


@torch.no_grad()
def _init_hover(model: BaseAlgorithm, hover: torch.Tensor) -> None:
    """Start the mean action at the hover command, as SHAC's actor does (same head start):
    PPO's mean is the action itself (its output layer is already ~0, SB3's gain-0.01 init);
    SAC's is tanh(mu), so mu's bias is atanh(hover) with its weights shrunk as in GaussianActor."""
    if isinstance(model, PPO):
        head = model.policy.action_net
        head.bias.copy_(hover.to(head.bias))
    else:
        head = model.actor.mu
        head.weight.uniform_(-1e-3, 1e-3)
        head.bias.copy_(torch.atanh(hover.clamp(-0.999, 0.999)).to(head.bias))


def _linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


@torch.no_grad()
def actor_from_sb3(model: BaseAlgorithm, env: VecNormalize) -> GaussianActor:
    """Our actor module computing SB3's deterministic action from the raw observation.

    ``actor(obs)`` equals ``model.predict(env.normalize_obs(obs), deterministic=True)``: the
    normaliser is VecNormalize's statistics, the MLP SB3's (ELU, no LayerNorm), the output
    tanh(mu) for SAC and clip(mean, -1, 1) for PPO (SB3 clips an unsquashed Gaussian's action).
    """
    if isinstance(model, PPO):
        body, head, squash = model.policy.mlp_extractor.policy_net, model.policy.action_net, "clip"
    elif isinstance(model, SAC):
        body, head, squash = model.actor.latent_pi, model.actor.mu, "tanh"
    else:
        raise TypeError(f"no export for {type(model).__name__}")
    src = _linears(body) + [head]
    obs_dim = src[0].in_features
    actor = SQUASH_ACTORS[squash](obs_dim, ACT_DIM, tuple(m.out_features for m in src[:-1]), layer_norm=False)
    dst = _linears(actor.net)
    for s, d in zip(src, dst, strict=True):
        d.weight.copy_(s.weight.detach().cpu())
        d.bias.copy_(s.bias.detach().cpu())
    actor.action_bias.zero_()  # SB3's bias already sits in its head
    if isinstance(model, PPO):
        actor.log_std.copy_(model.policy.log_std.detach().cpu())
    rms = env.obs_rms
    actor.norm.mean.copy_(torch.as_tensor(rms.mean, dtype=torch.float64))
    actor.norm.var.copy_(torch.as_tensor(rms.var, dtype=torch.float64))
    actor.norm.count.copy_(torch.tensor(float(rms.count), dtype=torch.float64))
    if actor.norm.clip != env.clip_obs:
        raise StableTrackerError(f"VecNormalize clip {env.clip_obs} != RunningNorm clip {actor.norm.clip}")
    return actor.eval()


# ---------------------------------------------------------------------- files
class _Run:
    """What the callback does after each SB3 update, on the session every algorithm uses
    (:class:`~stabletracker.algorithms.session.Session`: schedule, logger, progress bar)."""

    def __init__(self, algo: str, cfg: PPOConfig | SACConfig, session: Session, raw: TrackingVecEnv,
                 env: VecNormalize, device: str) -> None:
        self.algo, self.cfg, self.session, self.raw, self.env = algo, cfg, session, raw, env
        self.run_dir, self.device = session.folder.path, device

    def after_update(self, model: BaseAlgorithm, final: bool = False) -> None:
        n, session = model.num_timesteps, self.session
        session.advance(n)
        if final or session.log.due(n) or session.test.due(n):
            self._log(model, evaluate=final or session.test.due(n))
        if final or session.checkpoint.due(n):
            self.save(model)
            session.checkpoint.done(n)

    def _log(self, model: BaseAlgorithm, evaluate: bool) -> None:
        n = model.num_timesteps
        scalars = self.raw.stats.pop()
        for key, value in model.logger.name_to_value.items():
            if key.startswith("train/") and isinstance(value, (int, float, np.floating, np.integer)):
                scalars[_RENAMED.get(key, "losses/" + key.removeprefix("train/"))] = float(value)
        if model.ep_info_buffer:
            scalars["charts/episode_return"] = float(np.mean([e["r"] for e in model.ep_info_buffer]))
            scalars["charts/episode_length"] = float(np.mean([e["l"] for e in model.ep_info_buffer]))
        scalars["charts/agent_steps_per_s"] = self.session.steps_per_s(n)
        if evaluate:
            actor = actor_from_sb3(model, self.env).to(self.device)
            scalars.update(test_mode(actor, self.cfg.task, self.cfg.test_steps, torch.device(self.device)))
        self.session.record(n, scalars)

    def save(self, model: BaseAlgorithm) -> None:
        """SB3 files under new names, then policy.pt, then checkpoint.pt naming them; then the
        previous set is deleted (it is no longer referenced)."""
        n, sb3_dir = model.num_timesteps, self.run_dir / "sb3"
        sb3_dir.mkdir(exist_ok=True)
        files = {"model": f"sb3/model_{n}.zip", "vec_normalize": f"sb3/vec_normalize_{n}.pkl"}
        write_atomic(self.run_dir / files["model"], lambda p: model.save(p))
        write_atomic(self.run_dir / files["vec_normalize"], lambda p: self.env.save(str(p)))
        if isinstance(model, SAC):
            files["replay_buffer"] = f"sb3/replay_buffer_{n}.pkl"
            write_atomic(self.run_dir / files["replay_buffer"], lambda p: model.save_replay_buffer(p))
        meta = {**self.session.meta_now(), "global_steps": n}
        save_policy(self.run_dir / "policy.pt", actor_from_sb3(model, self.env), self.algo,
                    self.cfg.hidden, False, self.cfg.task, meta, squash=SQUASH[self.algo])
        save_atomic({"kind": "training", "algo": self.algo, "config": to_dict(self.cfg),
                     "policy": load_checkpoint(self.run_dir / "policy.pt"), "sb3": files,
                     "counters": {"global_steps": n}, "meta": meta}, self.run_dir / "checkpoint.pt")
        keep = {Path(f).name for f in files.values()}
        for old in sb3_dir.iterdir():
            if old.name not in keep:
                old.unlink(missing_ok=True)


class _Callback(BaseCallback):
    """SB3 hook: after each update (= the start of the next rollout) hand over to :class:`_Run`."""

    def __init__(self, run: _Run) -> None:
        super().__init__()
        self.run = run

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        self.run.after_update(self.model)


# ---------------------------------------------------------------------- entry point
def _resolve(algo: str, preset_name: str, run_dir: Path, seed: int, command: str,
             overrides: dict[str, Any], resume: bool) -> tuple[PPOConfig | SACConfig, int, str]:
    """Config, seed and command to record: the preset's, or on resume the run's own (the
    command that started it, with how it was continued, as the SHAC runner records it)."""
    if algo not in ALGOS:
        raise ConfigError(f"unknown SB3 algorithm '{algo}' (choose from {', '.join(ALGOS)})")
    if not resume:
        cfg = preset(algo, preset_name)
        return (replace_nested(cfg, overrides) if overrides else cfg), seed, command
    cfg, seed, first = RunFolder(run_dir).resumed_config(CONFIGS[algo], overrides, algo=algo)
    return cfg, seed, f"{first} [resumed: {command}]"


def _load(algo: str, run_dir: Path, raw: TrackingVecEnv, device: str) -> tuple[BaseAlgorithm, VecNormalize]:
    ckpt = load_checkpoint(run_dir / "checkpoint.pt", expect_kind="training")
    if ckpt.get("algo") != algo:
        raise StableTrackerError(f"{run_dir}: checkpoint is '{ckpt.get('algo')}', expected '{algo}'")
    files = ckpt["sb3"]
    try:
        env = VecNormalize.load(str(run_dir / files["vec_normalize"]), VecMonitor(raw))
        model = ALGOS[algo].load(run_dir / files["model"], env=env, device=device)
        if "replay_buffer" in files:
            model.load_replay_buffer(run_dir / files["replay_buffer"])
    except (OSError, ValueError, KeyError) as exc:
        raise StableTrackerError(f"{run_dir}: cannot resume from its SB3 files ({type(exc).__name__})") from None
    return model, env


def train_sb3(algo_name: str, preset: str, run_dir: Path, seed: int, command: str,
              overrides: dict[str, Any] | None = None, resume: bool = False, device: str = "cpu",
              progress: bool = False, stop_at_steps: int | None = None) -> dict[str, Any]:
    """Train SB3's ``algo_name`` ("ppo" | "sac") from ``preset`` (+ nested ``overrides``) into
    ``run_dir``, or continue the run there (``resume``: its saved config and seed; only
    interval/budget keys may be overridden). ``stop_at_steps`` ends early, checkpointed.
    Returns the summary (also written to ``summary.json``)."""
    RunFolder(run_dir).check(resume)  # before the lock creates the folder
    with RunFolder(run_dir).writing():  # one writer per folder
        return _train_sb3(algo_name, preset, run_dir, seed, command, overrides, resume, device, progress,
                          stop_at_steps)  # fmt: skip


def _train_sb3(algo_name: str, preset: str, run_dir: Path, seed: int, command: str, overrides: dict[str, Any] | None,
               resume: bool, device: str, progress: bool, stop_at_steps: int | None) -> dict[str, Any]:  # fmt: skip
    run_dir, folder = Path(run_dir), RunFolder(run_dir)
    folder.check(resume)
    cfg, seed, command = _resolve(algo_name, preset, run_dir, seed, command, overrides or {}, resume)
    folder.create()
    folder.write_config(cfg, seed, command, algo=algo_name)
    if resume:
        raw = TrackingVecEnv(TrackingTask(cfg.task, device=device))
        model, env = _load(algo_name, run_dir, raw, device)
        folder.truncate_metrics(model.num_timesteps)  # rows after the checkpoint
        # SB3's load re-seeds with the run's seed; move on from (seed, steps) instead.
        model.set_random_seed((seed * 1_000_003 + model.num_timesteps) % 2**31)
    else:
        raw, env = make_env(cfg, seed, device)
        model = build_model(algo_name, cfg, env, seed, device)
    model.set_logger(Logger(folder=None, output_formats=[]))  # our logger writes; SB3's collects
    start = model.num_timesteps
    session = Session(folder, cfg, run_metadata(command, seed, sb3=_sb3_version()), start, progress)
    run = _Run(algo_name, cfg, session, raw, env, device)
    end = min(cfg.total_steps, stop_at_steps or cfg.total_steps)
    try:
        if end > start:
            model.learn(end - start, callback=_Callback(run), reset_num_timesteps=False)
        run.after_update(model, final=True)
    finally:
        session.close()
    env.close()
    return session.finish(model.num_timesteps)


def _sb3_version() -> str:
    import stable_baselines3

    return str(stable_baselines3.__version__)
