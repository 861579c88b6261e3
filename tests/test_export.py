"""ONNX export: onnxruntime reproduces the torch policy (normaliser included) within 1e-5."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import save_policy
from stabletracker.cli import main
from stabletracker.export import _random_obs, export_onnx, inference_latency
from stabletracker.task import ACT_DIM, OBS_DIM, TaskConfig


@pytest.fixture()
def policy_file(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    actor = GaussianActor(OBS_DIM, ACT_DIM, (64, 64), action_bias=torch.tensor([-1 / 3, 0, 0, 0]))
    with torch.no_grad():  # a non-trivial normaliser and output layer, as after training
        actor.norm.update(torch.randn(500, OBS_DIM) * 3 + 1)
        actor.net[-1].weight.normal_(0, 0.3)
    path = tmp_path / "policy.pt"
    save_policy(path, actor, "shac", (64, 64), True, TaskConfig())
    return path


def test_onnx_matches_torch_on_random_observations(policy_file: Path, tmp_path: Path) -> None:
    onnx_path = tmp_path / "p.onnx"
    err = export_onnx(policy_file, onnx_path)
    assert err <= 1e-5
    # Independent re-check with a fresh session and a batch size unseen at export time.
    from stabletracker.algorithms.common.policy import LearnedPolicy

    actor = LearnedPolicy.load(policy_file).actor
    obs = _random_obs(33, 16, seed=5)
    out = ort.InferenceSession(str(onnx_path)).run(None, {"obs": obs.numpy()})[0]
    with torch.no_grad():
        ref = actor(obs).numpy()
    assert out.shape == (33, ACT_DIM)
    assert np.abs(out - ref).max() <= 1e-5
    assert np.abs(ref).max() <= 1.0 and np.abs(ref).std() > 1e-3  # not a constant output


def test_latency_report_has_both_runtimes(policy_file: Path, tmp_path: Path) -> None:
    onnx_path = tmp_path / "p.onnx"
    export_onnx(policy_file, onnx_path)
    res = inference_latency(policy_file, onnx_path, reps=20)
    assert set(res) == {"torch", "onnxruntime"}
    assert all(r["p99_us"] >= r["median_us"] > 0 for r in res.values())


def test_export_cli_and_its_errors(policy_file: Path, tmp_path: Path, capsys) -> None:
    assert main(["export", "--checkpoint", str(policy_file), "--onnx", str(tmp_path / "a.onnx")]) == 0
    assert (tmp_path / "a.onnx").is_file()
    assert (
        main(["export", "--checkpoint", str(tmp_path / "none.pt"), "--onnx", str(tmp_path / "b.onnx")]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


def test_a_trimmed_distance_policy_exports_with_its_trim(tmp_path: Path) -> None:
    # The trim (evaluation/trim.py) is part of the actor's forward, so the exported graph carries it:
    # onnxruntime matches torch, and both differ from the same weights without the trim.
    from stabletracker.algorithms.common.policy import LearnedPolicy

    torch.manual_seed(1)
    actor = GaussianActor(18, ACT_DIM, (32, 32))
    with torch.no_grad():
        actor.norm.update(torch.randn(500, 18) * 2 + 1)
        actor.net[-1].weight.normal_(0, 0.3)
    cfg = TaskConfig(obs_distance=True, obs_attitude="heading")
    save_policy(tmp_path / "plain.pt", actor, "shac", (32, 32), True, cfg)
    actor.set_trim([1.0, 3.0, 6.0], [0.05, 0.2, 0.6], [1.5, 2.5], [-0.3, 0.1, 0.4])  # with a range trim
    save_policy(tmp_path / "trimmed.pt", actor, "shac", (32, 32), True, cfg)
    assert export_onnx(tmp_path / "trimmed.pt", tmp_path / "t.onnx") <= 1e-5
    obs = _random_obs(40, 18, seed=2) * 0.3  # slow targets (the trim acts) and some faster
    obs[:, 16] = torch.linspace(0.5, 7.0, 40)
    out = ort.InferenceSession(str(tmp_path / "t.onnx")).run(None, {"obs": obs.numpy()})[0]
    with torch.no_grad():
        ref = LearnedPolicy.load(tmp_path / "trimmed.pt").actor(obs).numpy()
        plain = LearnedPolicy.load(tmp_path / "plain.pt").actor(obs).numpy()
    assert np.abs(out - ref).max() <= 1e-5
    assert np.abs(ref - plain).max() > 1e-3
