"""SHAC: TD(lambda) by hand, gradients through the simulator, learning, resume, checkpoints, CLI."""

from __future__ import annotations

import copy
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.algorithms.runner import train
from stabletracker.algorithms.shac import SHAC, preset, td_lambda_targets
from stabletracker.errors import StableTrackerError


def test_td_lambda_hand_example_with_termination_and_truncation() -> None:
    # One agent, 4 steps, gamma 0.5, lambda 0.5. Step 1 terminates (next value already 0),
    # step 3 is the window end (cut). Step 2's next value 4 continues into step 3.
    r = torch.tensor([[1.0], [2.0], [3.0], [4.0]])
    v = torch.tensor([[10.0], [0.0], [4.0], [8.0]])
    cut = torch.tensor([[False], [True], [False], [True]])
    g = td_lambda_targets(r, v, cut, gamma=0.5, lam=0.5)
    # G3 = 4 + 0.5*8 = 8 (cut: bootstrap only)
    # G2 = 3 + 0.5*((1-0.5)*4 + 0.5*G3) = 3 + 0.5*(2 + 4) = 6
    # G1 = 2 + 0.5*0 = 2 (terminated: no bootstrap, no continuation)
    # G0 = 1 + 0.5*(0.5*10 + 0.5*G1) = 1 + 0.5*(5 + 1) = 4
    assert g.squeeze(-1).tolist() == pytest.approx([4.0, 2.0, 6.0, 8.0])
    # A truncation inside the window: cut but with its bootstrap value kept.
    cut_tr = torch.tensor([[True], [False], [False], [True]])
    g_tr = td_lambda_targets(r, v, cut_tr, gamma=0.5, lam=0.5)
    # G0 = 1 + 0.5*10 = 6 (truncated: bootstrap V'=10, no continuation into the next episode)
    assert float(g_tr[0, 0]) == pytest.approx(6.0)
    # lambda = 1 gives discounted Monte Carlo returns with bootstrap at cuts.
    g1 = td_lambda_targets(r, v, cut, gamma=0.5, lam=1.0)
    assert g1.squeeze(-1).tolist() == pytest.approx([1 + 0.5 * 2, 2.0, 3 + 0.5 * 8, 8.0])


def _tiny(**kw) -> SHAC:
    cfg = dataclasses.replace(preset("tiny"), **kw)
    return SHAC(cfg, seed=0)


def test_gradients_reach_every_actor_parameter_through_the_dynamics() -> None:
    algo = _tiny()
    loss, _ = algo.rollout_loss()
    loss.backward()
    for name, p in algo.actor.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_plain_bptt_ablation_has_no_critic_bootstrap() -> None:
    algo = _tiny(use_critic=False)
    _, buf = algo.rollout_loss()
    assert all(float(v.abs().sum()) == 0.0 for v in buf.val)


def test_one_update_lowers_the_actor_loss_on_the_same_rollout() -> None:
    # The same objective before and after: same start state, noise, targets, target critic and
    # observation normaliser; only the actor's weights differ by one update.
    algo = _tiny()
    snapshot = copy.deepcopy(algo.state_dict())  # state_dict() holds live references
    loss_before, _ = algo.rollout_loss()
    algo.load_state_dict(copy.deepcopy(snapshot))
    algo.window()  # one actor + critic update on this very rollout
    new_weights = {k: v.clone() for k, v in algo.actor.state_dict().items() if not k.startswith("norm.")}
    algo.load_state_dict(copy.deepcopy(snapshot))
    algo.actor.load_state_dict({**algo.actor.state_dict(), **new_weights})
    loss_after, _ = algo.rollout_loss()
    assert float(loss_after.detach()) < float(loss_before.detach())


def _params(algo: SHAC) -> torch.Tensor:
    return torch.cat(
        [p.detach().flatten() for p in algo.actor.parameters()]
        + [p.detach().flatten() for p in algo.critic.parameters()]
    )


def test_resume_halfway_ends_with_the_same_parameters(tmp_path: Path) -> None:
    cfg = dataclasses.replace(preset("tiny"), total_steps=4 * 32)  # 4 windows of 8 steps x 4 agents
    straight = SHAC(cfg, seed=3)
    train(straight, cfg, tmp_path / "a", 3, "test", progress=False)

    first = SHAC(cfg, seed=3)  # interrupted after 2 of the 4 windows (checkpoint written)
    train(first, cfg, tmp_path / "b", 3, "test", progress=False, stop_at_steps=2 * 32)
    assert first.global_steps == 64
    resumed = SHAC(cfg, seed=3)
    train(resumed, cfg, tmp_path / "b", 3, "test", resume=True, progress=False)
    assert resumed.global_steps == straight.global_steps == 128
    assert torch.equal(_params(resumed), _params(straight))


def test_gradient_spike_rejection_skips_outliers_and_adapts_to_a_new_scale() -> None:
    algo = _tiny(grad_spike_factor=5.0, spike_max_skips=3)
    assert not any(algo._is_spike(1.0) for _ in range(20))  # warm-up: the mean becomes 1
    assert algo.grad_norm_mean == pytest.approx(1.0)
    assert not algo._is_spike(4.9)  # below 5x the mean: taken, the mean moves by 1/20 of 3.9
    assert algo.grad_norm_mean == pytest.approx(1.0 + 3.9 / 20)
    assert algo._is_spike(100.0) and algo._is_spike(100.0)  # skipped, mean unchanged
    assert algo.grad_norm_mean == pytest.approx(1.0 + 3.9 / 20)
    assert not algo._is_spike(100.0)  # the 3rd in a row is taken: the scale has changed
    assert algo.grad_norm_mean == pytest.approx(100.0) and algo.spike_skips == 0
    # Off by default: nothing is ever skipped, and a spiking window still updates the actor.
    off = _tiny()
    assert not any(off._is_spike(x) for x in [1.0] * 25 + [1e6])
    spiky = _tiny(grad_spike_factor=5.0)
    spiky.grad_norm_mean, spiky.accepted_updates = 1e-12, 50  # any real gradient is a "spike"
    actor = lambda: torch.cat([p.detach().flatten() for p in spiky.actor.parameters()])  # noqa: E731
    before = actor()
    out = spiky.window()
    assert out["charts/spike_skipped_update"] == 1.0 and torch.equal(actor(), before)  # the critic still learns
    assert spiky.state_dict()["counters"]["spike_skips"] == 1


def test_corrupt_and_mismatched_checkpoints_give_one_line_errors(tmp_path: Path) -> None:
    bad = tmp_path / "checkpoint.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(StableTrackerError, match="not a readable checkpoint") as e:
        load_checkpoint(bad)
    assert "\n" not in str(e.value)
    with pytest.raises(StableTrackerError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")
    # A policy whose weights do not fit the network it declares.
    algo = _tiny()
    algo.save(tmp_path, {})
    data = torch.load(tmp_path / "policy.pt", weights_only=True)
    data["hidden"] = [64, 64]
    save_atomic({k: v for k, v in data.items() if k != "format_version"}, tmp_path / "wrong.pt")
    with pytest.raises(StableTrackerError, match="do not match"):
        LearnedPolicy.load(tmp_path / "wrong.pt")
    # A truncated file (as after a crash mid-write without the atomic rename).
    raw = (tmp_path / "policy.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(StableTrackerError):
        LearnedPolicy.load(tmp_path / "cut.pt")


def test_nonfinite_update_is_skipped_not_applied() -> None:
    algo = _tiny()
    before = _params(algo)[: sum(p.numel() for p in algo.actor.parameters())].clone()
    with torch.no_grad():  # poison the observation normaliser: every action becomes NaN
        algo.actor.norm.mean.fill_(float("nan"))
    out = algo.window()
    assert out["charts/skipped_update"] == 1.0
    after = _params(algo)[: before.numel()]
    assert torch.equal(before, after)


def _with_nan_agent(algo: SHAC, agent: int) -> None:
    """Poison one agent's velocity: its first step goes non-finite."""
    vel = algo.state.quad.vel_w.clone()
    vel[agent] = float("nan")
    algo.state = algo.state._replace(quad=algo.state.quad._replace(vel_w=vel))


def test_a_nan_agent_is_excluded_by_selection_and_the_update_is_taken() -> None:
    # One agent's state is NaN at the start of the window. It is reset, contributes nothing, and
    # no NaN reaches a gradient (0 * NaN through a masked term would poison the shared weights).
    algo = _tiny()
    _with_nan_agent(algo, agent=1)
    loss, buf = algo.rollout_loss()
    assert torch.isfinite(loss)
    loss.backward()
    for name, p in algo.actor.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert torch.isfinite(torch.stack(buf.rew)).all() and torch.isfinite(torch.stack(buf.val)).all()
    assert buf.state.quad.is_finite().all()  # the NaN agent was reset
    # The whole update goes through (not skipped) and changes the actor.
    algo = _tiny()
    _with_nan_agent(algo, agent=1)
    before = _params(algo)[: sum(p.numel() for p in algo.actor.parameters())].clone()
    out = algo.window()
    assert out["charts/skipped_update"] == 0.0 and algo.bad_updates == 0
    assert not torch.equal(before, _params(algo)[: before.numel()])
    assert all(torch.isfinite(torch.tensor(v)) for v in out.values())


@pytest.mark.slow  # 47 s in the suite; the Ctrl-C test (tests/algorithms/test_ctrl_c.py) trains the CLI end to end
def test_cli_tiny_preset_end_to_end(tmp_path: Path) -> None:
    exe = Path(sys.executable).parent / "stabletracker"
    run = tmp_path / "run"
    out = subprocess.run(
        [str(exe), "train", "--preset", "tiny", "--out", str(run), "--quiet"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    for name in ("checkpoint.pt", "policy.pt", "config.yaml", "metrics.csv", "summary.json"):
        assert (run / name).is_file(), name
    tags = {line.split(",")[1] for line in (run / "metrics.csv").read_text().splitlines()[1:]}
    assert {"reward/mean_per_step", "eval/reward_per_step", "losses/actor", "charts/lr"} <= tags
    ev = subprocess.run(
        [
            str(exe),
            "eval",
            "--policy",
            str(run / "policy.pt"),
            "--trajectory",
            "circle",
            "--duration",
            "2",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ev.returncode == 0, ev.stderr
    doc = json.loads(ev.stdout)
    assert doc["policy"].startswith("shac") and len(doc["runs"]) == 1
    again = subprocess.run(
        [str(exe), "train", "--preset", "tiny", "--out", str(run), "--quiet"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert again.returncode == 2 and again.stderr.startswith("error:")
    shipped = tmp_path / "shipped"
    ship = subprocess.run([str(exe), "ship", str(run), "--out", str(shipped), "--duration", "1",
                           "--why", "the lowest seed passing validation_bar"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert ship.returncode == 0, ship.stderr
    for name in ("policy.pt", "metrics.csv", "config.yaml", "bar_eval.json", "MODEL_CARD.md"):
        assert (shipped / name).is_file(), name
    card = (shipped / "MODEL_CARD.md").read_text()
    assert "## Training curve" in card and "## Acceptance bar" in card and "stabletracker train --preset tiny" in card
    bar_runs = json.loads((shipped / "bar_eval.json").read_text())["runs"]
    assert len(bar_runs) == 168 and {r["distance"] for r in bar_runs} == {1.5, 3.0, 4.5}  # the bar suite
    assert "at d = 1.5 m" in card and "at d = 4.5 m" in card and "centred: slow" in card
    assert "- why this policy: the lowest seed passing validation_bar" in card
    # Snapshots at every checkpoint (tiny: every 32 agent-steps of 64) and selection on them.
    snaps = sorted(p.name for p in (run / "snapshots").glob("policy_*.pt"))
    assert snaps == ["policy_0000000032.pt", "policy_0000000064.pt"]
    sel = subprocess.run([str(exe), "select", str(run), "--max-runs", "3", "--duration", "1", "--threads", "1"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert sel.returncode == 0, sel.stderr
    record = json.loads((run / "selection.json").read_text())
    assert [r["snapshot"] for r in record["snapshots"]] == snaps and record["runs"] == 6  # 3 of each suite
    assert record["suites"] == ["validation", "recovery"]
    for row in record["snapshots"]:  # the score is the mean of the two suites' lost fractions
        per = row["suites"]
        assert set(per) == {"validation", "recovery"} and per["recovery"]["runs"] == 3
        mean_lost = (per["validation"]["lost_fraction"] + per["recovery"]["lost_fraction"]) / 2
        assert abs(row["lost_fraction"] - mean_lost) < 1e-12
    best = min(record["snapshots"], key=lambda r: (round(r["lost_fraction"], 4), r["abs_e_h"] + r["abs_e_v"]))
    assert record["best"] == best
    assert (run / "best_policy.pt").read_bytes() == (run / "snapshots" / best["snapshot"]).read_bytes()
    ship_cmd = [str(exe), "ship", str(run), "--policy", str(run / "best_policy.pt"), "--out",
                str(tmp_path / "shipped2"), "--duration", "1"]  # fmt: skip
    ship2 = subprocess.run(ship_cmd, capture_output=True, text=True, timeout=120)
    assert ship2.returncode == 0, ship2.stderr
    assert "chosen by `stabletracker select`" in (tmp_path / "shipped2" / "MODEL_CARD.md").read_text()
    assert (tmp_path / "shipped2" / "selection.json").is_file()
    empty = subprocess.run([str(exe), "select", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert empty.returncode == 2 and empty.stderr.startswith("error: no snapshots in")


def test_quick_preset_spends_its_time_at_speed() -> None:
    # A loop spends its time on its slow parts: with control speeds drawn from 0-4 m/s only about
    # 10 % of the time is at >= 3 m/s, the bar's top speed. The quick preset draws 0.5-5 m/s.
    from stabletracker.targets import RandomPathConfig, random_closed_splines

    quick = preset("quick").task.paths
    share = {}
    for name, cfg in (("quick", quick), ("default", RandomPathConfig())):
        cfg = dataclasses.replace(cfg, holdout_min_distance=0.0)  # the slow part of a draw; speeds unchanged
        loops = random_closed_splines(32, torch.Generator().manual_seed(0), cfg)
        share[name] = float(loops.time_share(min_speed_mps=3.0).mean())
    # Over 32 loops the share varies by about +-0.03 from draw to draw (0.26-0.33 and 0.08-0.12
    # measured over six seeds).
    assert share["default"] < 0.15 and share["quick"] > 0.22 and share["quick"] > 2 * share["default"], share
    assert quick.speed_min_mps == 0.5 and quick.speed_max_mps == 5.0
    # ... and starts banked up to 90 deg (recovery practice); the paper preset starts level.
    assert preset("quick").task.start_tilt_max_deg == 90.0 and preset("paper").task.start_tilt_max_deg == 0.0


def test_test_mode_starts_level_whatever_the_training_starts() -> None:
    # Test mode is the bar's proxy, and the bar starts level: a training task with banked starts
    # gives the same test-mode numbers as one without.
    from stabletracker.algorithms.runner import test_mode

    torch.manual_seed(0)
    from stabletracker.algorithms.common.networks import GaussianActor

    actor = GaussianActor(16, 4, (8,))
    cfg = preset("tiny").task
    level = test_mode(actor, cfg, 20, torch.device("cpu"))
    banked = test_mode(actor, dataclasses.replace(cfg, start_tilt_max_deg=90.0), 20, torch.device("cpu"))
    assert level == banked and all(v == v for v in level.values())  # equal and not NaN


def test_scheduled_policy_std_follows_the_cosine_and_is_not_learned() -> None:
    # final_std 0.05 from init_std 0.2 over 4 windows of 32 agent-steps (tiny: 4 agents x 8):
    # std = 0.05 + 0.15 * (1 + cos(pi k / 4)) / 2 at the start of window k.
    import math

    cfg = dataclasses.replace(preset("tiny"), total_steps=128, final_std=0.05)
    algo = SHAC(cfg, seed=0)
    assert not algo.actor.log_std.requires_grad
    stds = []
    for _ in range(4):
        algo.window()
        stds.append(float(algo.actor.log_std.exp()[0]))
    want = [0.05 + 0.15 * 0.5 * (1 + math.cos(math.pi * k / 4)) for k in range(4)]
    assert stds == pytest.approx(want, rel=1e-6)
    learned = SHAC(preset("tiny"), seed=0)
    assert learned.actor.log_std.requires_grad  # the default: SHAC's learned std
    with pytest.raises(Exception, match="final_std"):
        dataclasses.replace(preset("tiny"), final_std=0.5)


def test_quick_preset_is_the_distance_conditioned_recipe() -> None:
    cfg = preset("quick")
    t = cfg.task
    assert t.obs_dim == 18 and t.obs_attitude == "heading" and t.distance_range_m == (1.0, 6.0)
    assert t.num_agents == 1024 and cfg.actor_hidden == (256, 256) and cfg.total_steps == 4_000_000
    assert t.paths.mirror_fraction == 0.5 and t.reward.image == 0.45 and t.reward.image_smooth_rad == 0.005
    paper = preset("paper")
    assert paper.task.obs_dim == 16 and paper.task.obs_attitude == "world" and paper.actor_hidden == (512, 512, 512)
    assert paper.task.distance_range_m is None and paper.task.distance_m == 3.0


def test_resume_applies_the_allowed_overrides_and_rejects_the_others(tmp_path: Path) -> None:
    # The one resume rule of the runner, for SHAC as for PPO and SAC: the budget and the schedule
    # may change; anything else is a one-line error naming the key.
    from stabletracker.algorithms.shac.run import resumed, train_shac
    from stabletracker.errors import ConfigError

    cfg = preset("tiny")
    train_shac(cfg, tmp_path, 5, "pytest", progress=False)
    longer, seed, first = resumed(tmp_path, {"total_steps": 96, "checkpoint_every_steps": 64})
    assert longer.total_steps == 96 and longer.checkpoint_every_steps == 64 and seed == 5 and first == "pytest"
    assert dataclasses.replace(longer, total_steps=cfg.total_steps, checkpoint_every_steps=32) == cfg
    summary = train_shac(longer, tmp_path, seed, "pytest [resumed]", resume=True, progress=False)
    assert summary["global_steps"] == 96
    with pytest.raises(ConfigError, match="'actor_lr' cannot change on resume"):
        resumed(tmp_path, {"actor_lr": 1e-3})
    with pytest.raises(ConfigError, match="'task' cannot change on resume"):
        resumed(tmp_path, {"task": {"distance_m": 4.0}})
