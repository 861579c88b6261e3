"""SB3 / Gymnasium adapters (contracts by hand: SB3's env_checker only takes a gym.Env and
Gymnasium's checker no vector env), the exact policy export, and tiny PPO / SAC runs with resume."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
import yaml
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecCheckNan

from stabletracker.algorithms.common.checkpoint import load_checkpoint
from stabletracker.algorithms.common.policy import ClippedMeanActor, LearnedPolicy
from stabletracker.algorithms.sb3 import (
    PPOConfig,
    SACConfig,
    TrackingVecEnv,
    TrackingVectorEnv,
    actor_from_sb3,
    build_model,
    make_env,
    preset,
    replace_nested,
    train_sb3,
)
from stabletracker.algorithms.sb3.train import _load
from stabletracker.algorithms.shac import preset as shac_preset
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task import TaskConfig, TrackingTask

CFG = TaskConfig(num_scenes=2, agents_per_scene=3, episode_steps=3)  # N = 6 agents


def _raw_task(seed: int, cfg: TaskConfig = CFG) -> TrackingTask:
    return TrackingTask(cfg, generator=torch.Generator().manual_seed(seed))


def _actions(n: int, steps: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.3, 0.3, (steps, n, 4)).astype(np.float32)


# ---------------------------------------------------------------------- SB3 VecEnv
def test_vecenv_spaces_reset_and_step_shapes() -> None:
    env = TrackingVecEnv(_raw_task(0))
    assert env.num_envs == 6
    assert env.observation_space.shape == (16,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (4,)
    assert (env.action_space.low == -1).all() and (env.action_space.high == 1).all()
    obs = env.reset()
    assert obs.shape == (6, 16) and obs.dtype == np.float32
    checked = VecCheckNan(env, raise_exception=True)  # raises on NaN/inf in obs, rewards, actions
    obs, rew, done, infos = checked.step(_actions(6, 1)[0])
    assert obs.shape == (6, 16) and obs.dtype == np.float32
    assert rew.shape == (6,) and rew.dtype == np.float32
    assert done.shape == (6,) and done.dtype == bool and not done.any()
    assert isinstance(infos, list) and len(infos) == 6 and all(i == {} for i in infos)
    assert env.get_attr("render_mode") == [None] * 6
    assert env.get_attr("num_envs", indices=[0, 2]) == [6, 6]
    assert env.env_is_wrapped(object, indices=1) == [False]  # type: ignore[arg-type]
    assert env.env_method("observe", env.state, noise=False, indices=[3])[0].shape == (6, 16)
    with pytest.raises(ValueError):
        env.set_attr("x", 1, indices=[0])  # one shared task: all agents or none


def test_vecenv_matches_raw_task_including_auto_reset_and_truncation() -> None:
    # Same seed, same actions: identical obs and rewards, over a time-limit reset (3 steps).
    env = TrackingVecEnv(_raw_task(123))  # built with another seed: seed() must override it
    env.seed(7)
    obs = env.reset()
    task = _raw_task(7)
    state, raw_obs = task.reset()
    np.testing.assert_array_equal(obs, raw_obs.numpy())
    rewards = []
    for t, act in enumerate(_actions(6, 5)):
        obs, rew, done, infos = env.step(act)
        res = task.step(state, torch.from_numpy(act))
        state = res.state
        rewards.append(rew)
        np.testing.assert_array_equal(obs, res.obs.numpy())
        np.testing.assert_array_equal(rew, res.reward.numpy())
        # episode_steps = 3: every agent is truncated (not terminated) at steps 3, 6, ...
        assert done.all() == (t == 2) and done.any() == (t == 2)
        if t == 2:
            for i in range(6):
                assert infos[i]["TimeLimit.truncated"] is True
                np.testing.assert_array_equal(infos[i]["terminal_observation"], res.final_obs[i].numpy())
            assert not np.allclose(obs, np.stack([i["terminal_observation"] for i in infos]))
    # Logging statistics: the mean over all 5 x 6 agent-steps; the terms sum to the reward;
    # one time limit ended 6 episodes.
    stats = env.stats.pop()
    assert stats["reward/mean_per_step"] == pytest.approx(float(np.mean(rewards)), rel=1e-6)
    terms = sum(v for k, v in stats.items() if k.startswith("reward/") and k != "reward/mean_per_step")
    assert terms == pytest.approx(stats["reward/mean_per_step"], rel=1e-6)
    assert stats["charts/episode_ends"] == 6.0 and env.stats.pop() == {}


def test_vecenv_forced_crash_is_a_termination_with_terminal_observation() -> None:
    env = TrackingVecEnv(_raw_task(3))
    env.reset()
    task = _raw_task(3)
    state, _ = task.reset()
    # Push agent 0 one metre below the ground (crash: z < min_height_m = 0) in both copies.
    below = torch.zeros(6, dtype=torch.bool)
    below[0] = True
    pos = state.quad.pos_w.clone()
    pos[0, 2] = -1.0
    crashed = state._replace(quad=state.quad._replace(pos_w=pos))
    env.state = crashed
    hover = np.tile(task.quad.hover_action.numpy(), (6, 1))
    obs, rew, done, infos = env.step(hover)
    res = task.step(crashed, torch.from_numpy(hover))
    assert done.tolist() == below.tolist()
    assert infos[0]["TimeLimit.truncated"] is False  # a crash must not be bootstrapped
    np.testing.assert_array_equal(infos[0]["terminal_observation"], res.final_obs[0].numpy())
    np.testing.assert_array_equal(obs, res.obs.numpy())
    # The returned obs is a fresh start: target 1-5 m away horizontally, height offset
    # -0.5..1 m, so |p_t - p| in [1, sqrt(5^2 + 1^2) = 5.10] plus 0.02 m noise.
    dist = float(np.linalg.norm(obs[0, 10:13]))
    assert 1.0 - 0.1 <= dist <= math.sqrt(26.0) + 0.1
    assert infos[1] == {}


def test_vecenv_clips_actions_to_the_box() -> None:
    env_a, env_b = TrackingVecEnv(_raw_task(5)), TrackingVecEnv(_raw_task(5))
    env_a.reset(), env_b.reset()
    act = np.full((6, 4), 0.5, np.float32)
    act[:, 1] = 7.0  # out of the box: must act as 1.0
    big, _, _, _ = env_a.step(act)
    act[:, 1] = 1.0
    clipped, _, _, _ = env_b.step(act)
    np.testing.assert_array_equal(big, clipped)


# ---------------------------------------------------------------------- Gymnasium VectorEnv
def test_gymnasium_vector_env_contract_and_same_step_autoreset() -> None:
    env = TrackingVectorEnv(_raw_task(0))
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert env.num_envs == 6 and env.single_observation_space.shape == (16,)
    assert env.observation_space.shape == (6, 16) and env.action_space.shape == (6, 4)
    obs1, info = env.reset(seed=11)
    obs2, _ = env.reset(seed=11)
    obs3, _ = env.reset(seed=12)
    np.testing.assert_array_equal(obs1, obs2)  # reset(seed) is deterministic
    assert not np.allclose(obs1, obs3) and info == {}
    assert env.observation_space.contains(obs1)
    task = _raw_task(11)
    state, raw = task.reset()
    env.reset(seed=11)
    for t, act in enumerate(_actions(6, 4)):
        obs, rew, term, trunc, infos = env.step(act)
        res = task.step(state, torch.from_numpy(act))
        state = res.state
        assert obs.shape == (6, 16) and rew.shape == (6,) and term.dtype == bool and trunc.dtype == bool
        np.testing.assert_array_equal(obs, res.obs.numpy())
        np.testing.assert_array_equal(rew, res.reward.numpy())
        if t < 2:
            assert infos == {} and not (term | trunc).any()
        elif t == 2:  # time limit: same-step reset, the ending obs in final_obs
            assert trunc.all() and not term.any()
            assert infos["_final_obs"].tolist() == [True] * 6 and infos["_final_info"].all()
            assert infos["final_obs"].dtype == object
            final = np.stack(list(infos["final_obs"]))
            np.testing.assert_array_equal(final, res.final_obs.numpy())
            assert not np.allclose(final, obs)  # obs already belongs to the new episode
    with pytest.raises(ValueError):
        env.reset(options={"x": 1})


# ---------------------------------------------------------------------- export and init
def _tiny_model(algo: str, seed: int = 0):
    cfg = preset(algo, "tiny")
    raw, env = make_env(cfg, seed, "cpu")
    return cfg, raw, env, build_model(algo, cfg, env, seed, "cpu")


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_export_matches_sb3_deterministic_predict(algo: str) -> None:
    cfg, raw, env, model = _tiny_model(algo)
    env.reset()
    for act in _actions(4, 20):  # non-trivial VecNormalize statistics
        env.step(act)
    # Random weights of order one so PPO's clip and SAC's tanh saturate for some inputs.
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        params = model.policy.parameters() if algo == "ppo" else model.actor.parameters()
        for p in params:
            p.copy_(torch.randn(p.shape, generator=gen) * 0.5)
    actor = actor_from_sb3(model, env)
    assert isinstance(actor, ClippedMeanActor) == (algo == "ppo")
    rng = np.random.default_rng(0)
    obs = np.concatenate([rng.normal(0, 3, (64, 16)), rng.normal(0, 1e3, (8, 16))]).astype(np.float32)
    ref, _ = model.predict(env.normalize_obs(obs), deterministic=True)  # beyond clip 10 too
    with torch.no_grad():
        ours = actor(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(ours, ref, atol=1e-5, rtol=0)
    assert (np.abs(ref) > 0.999).any() and (np.abs(ref) < 0.9).any()  # both regimes exercised


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_fresh_policy_starts_at_hover(algo: str) -> None:
    cfg, raw, env, model = _tiny_model(algo)
    obs = env.reset()
    act, _ = model.predict(obs, deterministic=True)
    hover = raw.task.quad.hover_action.numpy()
    # PPO: output layer weights ~0.01 (SB3's orthogonal gain) x latent O(1); SAC: mu weights
    # <= 1e-3 x 32 latents. Both stay within 0.05 of the hover command.
    assert np.abs(act - hover).max() < 0.05


# ---------------------------------------------------------------------- config
def test_quick_presets_train_on_the_paper_faithful_quick_task() -> None:
    # SHAC's quick task of 2026-12-14: the paper's observation at d = 3 m. SHAC's own quick preset
    # adds the desired distance and the heading-frame attitude on top of the same task.
    from stabletracker.task.presets import quick_task_d3

    sq = shac_preset("quick")
    ppo, sac = preset("ppo", "quick"), preset("sac", "quick")
    assert isinstance(ppo, PPOConfig) and isinstance(sac, SACConfig)
    # The baselines keep 6 M agent-steps; SHAC's recipe needs 4 M since 2026-12-15 (the baselines
    # get 1.5x SHAC's budget, which can only favour them).
    assert ppo.task == quick_task_d3() == sac.task and ppo.total_steps == sac.total_steps == 6_000_000
    assert sq.total_steps == 4_000_000
    assert ppo.task.num_agents == 256 and ppo.task.redraw_every_steps == 1000
    assert ppo.task.obs_dim == 16 and ppo.task.distance_range_m is None and ppo.task.obs_attitude == "world"
    assert sq.task.obs_dim == 18 and sq.task.start_tilt_max_deg == 90.0
    # The same paths, but SHAC's recipe mirrors half of them; the baselines keep the loops they
    # were trained on (all turning left), so that their recorded commands reproduce them.
    assert dataclasses.replace(sq.task.paths, mirror_fraction=0.0) == ppo.task.paths
    assert sq.task.paths.mirror_fraction == 0.5 and ppo.task.paths.mirror_fraction == 0.0
    assert ppo.hidden == sac.hidden == (512, 512, 512)
    assert ppo.rollout_steps == 25_600 and ppo.rollout_steps // ppo.batch_size == 4
    assert sac.updates_per_agent_step == pytest.approx(1 / 256)
    assert sac.batch_size == 512 and preset("sac", "paper").batch_size == 2048  # quick: CPU budget
    assert sac.replay_ratio == pytest.approx(2.0)  # 512 samples per 256 new transitions
    with pytest.raises(ConfigError, match="must divide"):
        dataclasses.replace(ppo, batch_size=1000)
    with pytest.raises(ConfigError, match="unknown config key 'lr'"):
        replace_nested(ppo, {"lr": 1e-3})
    assert replace_nested(sac, {"task": {"episode_steps": 50}}).task.episode_steps == 50
    with pytest.raises(ConfigError):
        preset("td3", "quick")


# ---------------------------------------------------------------------- tiny runs
@pytest.fixture(scope="module", params=["ppo", "sac"])
def tiny_run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    """Run to 64 agent-steps (stopped, checkpointed), then resume to the preset's 128."""
    algo = request.param
    run_dir = tmp_path_factory.mktemp(algo) / "run"
    first = train_sb3(algo, "tiny", run_dir, 3, "pytest", {}, False, stop_at_steps=64)
    stopped = load_checkpoint(run_dir / "checkpoint.pt", expect_kind="training")
    with (run_dir / "metrics.csv").open("a") as f:  # logged after the checkpoint, then killed
        f.write("100,reward/mean_per_step,9.99\n")
    second = train_sb3(algo, "ignored", run_dir, 99, "pytest resume", {}, True)
    return algo, run_dir, first, stopped, second


def test_tiny_run_writes_the_run_folder(tiny_run) -> None:
    algo, run_dir, first, stopped, second = tiny_run
    for name in ("config.yaml", "metrics.csv", "policy.pt", "checkpoint.pt", "summary.json"):
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "tb").iterdir())
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert saved["algo"] == algo and saved["seed"] == 3  # the resume kept the run's seed
    assert saved["command"] == "pytest [resumed: pytest resume]"
    rows = (run_dir / "metrics.csv").read_text().splitlines()
    tags = {r.split(",")[1] for r in rows[1:]}
    for tag in ("reward/mean_per_step", "reward/perception", "eval/reward_per_step",
                "eval/abs_e_h", "charts/agent_steps_per_s", "losses/actor", "losses/critic"):
        assert tag in tags, tag
    # Only the latest SB3 set survives: model, normaliser (+ replay buffer for SAC).
    names = sorted(p.name for p in (run_dir / "sb3").iterdir())
    expect = ["model_128.zip", "vec_normalize_128.pkl"] + (["replay_buffer_128.pkl"] if algo == "sac" else [])
    assert names == sorted(expect)


def test_resume_continues_the_step_count(tiny_run) -> None:
    algo, run_dir, first, stopped, second = tiny_run
    assert first["global_steps"] == 64 and stopped["counters"]["global_steps"] == 64
    assert second["global_steps"] == 128
    steps = [int(r.split(",")[0]) for r in (run_dir / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == sorted(steps) and steps[-1] == 128 and 64 in steps  # appended, not restarted
    # The orphan row was dropped. Match whole rows: a throughput such as 329.997 contains "9.99".
    assert "100,reward/mean_per_step,9.99" not in (run_dir / "metrics.csv").read_text().splitlines()
    cfg = preset(algo, "tiny")
    raw = TrackingVecEnv(TrackingTask(cfg.task))
    model, _ = _load(algo, run_dir, raw, "cpu")
    assert model.num_timesteps == 128
    if algo == "sac":  # the buffer came back across the resume: 128 / 4 agents = 32 vector steps
        assert model.replay_buffer.size() == 32
    with pytest.raises(ConfigError, match="cannot change on resume"):
        train_sb3(algo, "tiny", run_dir, 0, "x", {"learning_rate": 1.0}, True)
    with pytest.raises(StableTrackerError, match="already holds a run"):
        train_sb3(algo, "tiny", run_dir, 0, "x", {}, False)


def test_exported_policy_evaluates(tiny_run) -> None:
    algo, run_dir, *_ = tiny_run
    policy = LearnedPolicy.load(run_dir / "policy.pt")
    assert policy.name == f"{algo}:policy"
    result = evaluate(policy, [RunSpec("circle", 1.5, duration_s=2.0)])
    steps = round(2.0 / TaskConfig().sim.ctrl_dt_s)
    assert result.e_h.shape == (1, steps) and np.isfinite(result.e_h).all()
    # The run folder's checkpoint carries the same policy (what `eval --policy <run>` may load).
    via_ckpt = LearnedPolicy.load(run_dir / "checkpoint.pt")
    obs = torch.randn(5, 16)
    torch.testing.assert_close(via_ckpt.actor(obs), policy.actor(obs), rtol=0, atol=0)
