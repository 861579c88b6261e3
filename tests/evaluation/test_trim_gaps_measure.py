"""The trim's measurement and bookkeeping (evaluation/trim.py) with the flights replaced by hand-made
results: which frames and runs each figure is taken over, where it is measured, how a trim in
force is added to, and how ``trim_run`` keeps the trainer's policy. No flight, so each mutant of
these functions is judged in well under a second (the flying tests in test_trim.py stay)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import stabletracker.evaluation.trim as trim_module
from stabletracker.algorithms.common.checkpoint import load_checkpoint
from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
from stabletracker.errors import StableTrackerError
from stabletracker.evaluation.suites import TRIM_DISTANCES_M, trim_specs
from stabletracker.evaluation.trim import FADE_MPS, SETTLE_S, UNTRIMMED, calibration_distances, measure_offsets
from stabletracker.task import ACT_DIM, OBS_DESIRED_DISTANCE, TaskConfig
from stabletracker.task.camera import CameraConfig

DT_S = 0.5  # the fake flights' frame: SETTLE_S = 5 s is frame 10, so frames 10 and 11 count
FRAMES = 12


def _policy_file(path: Path, cfg: TaskConfig, trim: tuple | None = None) -> Path:
    torch.manual_seed(0)
    actor = GaussianActor(cfg.obs_dim, ACT_DIM, (8,))
    if trim is not None:
        actor.set_trim(*trim)
    save_policy(path, actor, "shac", (8,), True, cfg)
    return path


def _flight(specs, unseen: tuple[float, ...] = ()) -> SimpleNamespace:
    """Per run of distance index k: frames before SETTLE_S hold 99 (must not count); frame 10 is
    seen with down 0.1 (k+1) m, e_V -0.2 (k+1), e_d 0.05 (k+1) m (in the first run of each d lost,
    with down 8, e_V -3, e_d 8);
    frame 11 is lost with down 5, e_V 0.6, e_d 9. Distances in ``unseen``: every frame lost."""
    distances = sorted({s.distance_m for s in specs})
    r = len(specs)
    lost = np.zeros((r, FRAMES), bool)
    e_v, e_d = np.full((r, FRAMES), 99.0), np.full((r, FRAMES), 99.0)
    cam = np.full((r, FRAMES, 3), 99.0)
    first_of_d: set[float] = set()
    for i, s in enumerate(specs):
        k = distances.index(s.distance_m)
        cam[i, 10] = (7.0, 0.1 * (k + 1), -7.0)
        e_v[i, 10], e_d[i, 10] = -0.2 * (k + 1), 0.05 * (k + 1)
        if s.distance_m not in first_of_d:  # the first run of each d: frame 10 lost, other values
            lost[i, 10], cam[i, 10, 1], e_v[i, 10], e_d[i, 10] = True, 8.0, -3.0, 8.0
        first_of_d.add(s.distance_m)
        cam[i, 11], e_v[i, 11], e_d[i, 11], lost[i, 11] = (7.0, 5.0, -7.0), 0.6, 9.0, True
        if s.distance_m in unseen:
            lost[i] = True
    return SimpleNamespace(dt_s=DT_S, lost=lost, e_v=e_v, e_d=e_d, target_cam=cam)


@pytest.fixture
def flights(monkeypatch):
    """Replace the evaluator: record what was asked for and answer with :func:`_flight`."""
    calls = []

    def fake(policy, specs, cfg, seed=0):
        calls.append({"policy": policy, "specs": specs, "cfg": cfg, "seed": seed})
        return _flight(specs, calls_unseen[0])

    calls_unseen = [()]
    monkeypatch.setattr(trim_module, "evaluate", fake)
    return SimpleNamespace(calls=calls, unseen=calls_unseen)


def test_the_offsets_are_means_over_the_seen_frames_after_settling_per_distance(tmp_path, flights) -> None:
    policy = LearnedPolicy.load(_policy_file(tmp_path / "p.pt", TaskConfig(obs_distance=True,
                                                                          distance_range_m=(1.0, 6.0))))  # fmt: skip
    out = measure_offsets(policy, seed=7)
    (call,) = flights.calls
    assert call["policy"] is policy and call["seed"] == 7
    assert [(s.distance_m, s.trajectory, s.speed_mps) for s in call["specs"]] == [
        (s.distance_m, s.trajectory, s.speed_mps) for s in trim_specs(TRIM_DISTANCES_M)]  # fmt: skip
    runs_per_d = len(call["specs"]) // len(TRIM_DISTANCES_M)
    assert out["runs"] == len(call["specs"]) and out["settle_s"] == SETTLE_S and out["seed"] == 7
    assert [r["distance_m"] for r in out["distances"]] == list(TRIM_DISTANCES_M)
    for k, row in enumerate(out["distances"]):
        m = k + 1
        assert row["down_m"] == pytest.approx(0.1 * m)  # the camera's second axis, seen frames only
        assert row["signed_e_v"] == pytest.approx(-0.2 * m)
        assert row["signed_e_d_m"] == pytest.approx(0.05 * m)
        # |e_V| over every frame after settling, lost ones too; the lost fraction of those frames
        lost_frames = runs_per_d + 1
        want_abs = ((runs_per_d - 1) * 0.2 * m + 3.0 + runs_per_d * 0.6) / (2 * runs_per_d)
        assert row["abs_e_v"] == pytest.approx(want_abs)
        assert row["lost_fraction"] == pytest.approx(lost_frames / (2 * runs_per_d))
        assert all(isinstance(v, float) for v in row.values())


def test_the_trim_is_flown_on_the_policys_own_camera(tmp_path, flights) -> None:
    cfg = TaskConfig(camera=CameraConfig(mount_pitch_deg=12.0))
    measure_offsets(LearnedPolicy.load(_policy_file(tmp_path / "p.pt", cfg)))
    assert flights.calls[0]["cfg"].camera.mount_pitch_deg == 12.0


def test_a_distance_never_in_view_has_no_offset_but_its_error_and_lost_fraction(tmp_path, flights) -> None:
    policy = LearnedPolicy.load(_policy_file(tmp_path / "p.pt", TaskConfig(obs_distance=True,
                                                                          distance_range_m=(1.0, 6.0))))  # fmt: skip
    flights.unseen[0] = (2.0,)
    rows = {r["distance_m"]: r for r in measure_offsets(policy)["distances"]}
    assert flights.calls[0]["seed"] == 0
    assert rows[2.0]["down_m"] is None and rows[2.0]["signed_e_v"] is None and rows[2.0]["signed_e_d_m"] is None
    assert rows[2.0]["lost_fraction"] == 1.0
    runs = len(flights.calls[0]["specs"]) // len(TRIM_DISTANCES_M)
    assert rows[2.0]["abs_e_v"] == pytest.approx(((runs - 1) * 0.4 + 3.0 + runs * 0.6) / (2 * runs))
    assert rows[3.0]["down_m"] == pytest.approx(0.3)  # the others measured as before


@pytest.mark.parametrize(("cfg", "want"), [
    (TaskConfig(obs_distance=True, distance_range_m=(1.0, 6.0)), TRIM_DISTANCES_M),
    (TaskConfig(distance_m=4.0), (4.0,)),
])  # fmt: skip
def test_the_calibration_distances(tmp_path, cfg: TaskConfig, want: tuple) -> None:
    policy = LearnedPolicy.load(_policy_file(tmp_path / "p.pt", cfg))
    assert calibration_distances(policy) == want
    policy.task.pop("distance_m")  # a file without the key: the paper's 3 m
    policy.obs_keys["obs_distance"] = False
    assert calibration_distances(policy) == (3.0,)


def _measured(down: dict, e_d: dict | None = None):
    def offsets(policy, seed=0):
        rows = [{"distance_m": d, "down_m": v, "signed_e_v": 0.0, "abs_e_v": 0.0, "lost_fraction": 0.0,
                 "signed_e_d_m": (e_d or {}).get(d, 0.0)} for d, v in down.items()]  # fmt: skip
        return {"runs": 12, "settle_s": SETTLE_S, "seed": seed, "distances": rows}

    return offsets


def test_a_trim_in_force_is_added_to_at_each_measured_distance(tmp_path, monkeypatch) -> None:
    """A trimmed policy calibrated again: the new trim is the old one, read at each measured d
    (interpolated where the old points differ), plus the offset measured now; the fade is FADE_MPS."""
    cfg = TaskConfig(obs_distance=True, distance_range_m=(1.0, 6.0))
    src = _policy_file(tmp_path / "p.pt", cfg, trim=([2.0, 4.0], [0.1, 0.3], [1.5, 2.5], [0.02, 0.06]))
    monkeypatch.setattr(trim_module, "measure_offsets", _measured({1.0: 0.01, 3.0: 0.02, 6.0: -0.05}))
    record = trim_module.trim_policy(src, tmp_path / "t.pt", seed=3)
    assert record["before"]["seed"] == 3 and 0.0 <= record["wall_time_s"] < 60.0 and "after" not in record
    # old trim at 1, 3, 6 m: 0.1 (held below 2 m), 0.2, 0.3 (held above 4 m)
    assert record["trim"]["distance_m"] == [1.0, 3.0, 6.0]
    assert record["trim"]["shift_m"] == pytest.approx([0.11, 0.22, 0.25])
    assert record["trim"]["fade_mps"] == list(FADE_MPS)
    assert "range_m" not in record["trim"]  # a vertical trim only: the old range trim is dropped
    written = load_checkpoint(tmp_path / "t.pt", expect_kind="policy")
    original = load_checkpoint(src, expect_kind="policy")
    assert written["trim"] == record["trim"]
    assert {k: v for k, v in written.items() if k != "trim"}.keys() == {k for k in original if k != "trim"}
    assert all(torch.equal(written["state_dict"][k], v) for k, v in original["state_dict"].items())


def test_the_range_trim_adds_to_the_range_trim_in_force(tmp_path, monkeypatch) -> None:
    cfg = TaskConfig(obs_distance=True, distance_range_m=(1.0, 6.0))
    src = _policy_file(tmp_path / "p.pt", cfg, trim=([2.0, 4.0], [0.0, 0.0], [1.5, 2.5], [0.02, 0.06]))
    monkeypatch.setattr(trim_module, "measure_offsets", _measured({3.0: 0.0}, {3.0: -0.1}))
    record = trim_module.trim_policy(src, tmp_path / "t.pt", range_trim=True)
    assert record["before"]["seed"] == 0 and record["after"]["seed"] == 0  # the default seed
    # pass 1: 0.04 in force + 0.1 short = 0.14; pass 2 measures the same again: 0.24
    assert record["trim"]["range_m"] == pytest.approx([0.24])
    assert record["after"]["distances"][0]["signed_e_d_m"] == -0.1


def test_the_trims_in_force_read_at_given_distances(tmp_path) -> None:
    cfg = TaskConfig(obs_distance=True, distance_range_m=(1.0, 6.0))
    plain = LearnedPolicy.load(_policy_file(tmp_path / "a.pt", cfg))
    assert trim_module._trims_in_force(plain, (1.0, 2.0)) == ([0.0, 0.0], [0.0, 0.0])
    trimmed = LearnedPolicy.load(_policy_file(tmp_path / "b.pt", cfg, trim=([2.0, 4.0], [0.1, 0.3], [1.5, 2.5],
                                                                              [0.02, 0.06])))  # fmt: skip
    shift, ranges = trim_module._trims_in_force(trimmed, (1.0, 3.0, 5.0))
    assert shift == pytest.approx([0.1, 0.2, 0.3]) and ranges == pytest.approx([0.02, 0.04, 0.06])
    fixed = LearnedPolicy.load(_policy_file(tmp_path / "c.pt", TaskConfig(), trim=([3.0], [0.07], [1.5, 2.5])))
    assert fixed.actor.norm.mean.shape[0] <= OBS_DESIRED_DISTANCE  # no d in its observation: one constant
    shift, ranges = trim_module._trims_in_force(fixed, (3.0,))
    assert shift == pytest.approx([0.07]) and ranges == [0.0]


def test_a_range_trim_of_a_policy_without_a_trained_range_is_refused_by_name(tmp_path) -> None:
    for cfg in (TaskConfig(), TaskConfig(obs_distance=True), TaskConfig(distance_range_m=(1.0, 6.0))):
        src = _policy_file(tmp_path / "p.pt", cfg)
        policy = LearnedPolicy.load(src)
        assert trim_module._trained_range(policy, src, False) is None
        with pytest.raises(StableTrackerError) as err:
            trim_module._trained_range(policy, src, True)
        assert str(err.value) == (f"trim --range: {src} does not observe the desired distance over a trained range "
                                  "of it (task.obs_distance and distance_range_m); only its vertical trim applies")
    ranged = LearnedPolicy.load(_policy_file(tmp_path / "r.pt", TaskConfig(obs_distance=True,
                                                                         distance_range_m=(1.0, 6.0))))  # fmt: skip
    assert list(trim_module._trained_range(ranged, "r.pt", True)) == [1.0, 6.0]
    with pytest.raises(StableTrackerError, match=f"^trim --range: {src} does not observe"):
        trim_module.trim_policy(src, tmp_path / "t.pt", range_trim=True)  # the file named
    assert not (tmp_path / "t.pt").exists()


def test_trim_policy_and_trim_run_refuse_what_is_not_a_policy_before_writing(tmp_path) -> None:
    """A training checkpoint (which LearnedPolicy.load would read the policy part of) is refused by
    its kind: trimmed, it would be written back as a training checkpoint with a trim."""
    from stabletracker.algorithms.common.checkpoint import save_atomic

    data = load_checkpoint(_policy_file(tmp_path / "p.pt", TaskConfig()), expect_kind="policy")
    run = tmp_path / "run"
    run.mkdir()
    save_atomic({"kind": "training", "policy": {k: v for k, v in data.items() if k != "format_version"}},
                run / "policy.pt")  # fmt: skip
    for call in (lambda: trim_module.trim_policy(run / "policy.pt", tmp_path / "t.pt"),
                 lambda: trim_module.trim_run(run)):  # fmt: skip
        with pytest.raises(StableTrackerError, match="this needs a policy"):
            call()
    assert not (tmp_path / "t.pt").exists() and not (run / UNTRIMMED).exists()


def test_trim_run_keeps_the_trainers_policy_once_and_records_the_calibration(tmp_path, monkeypatch) -> None:
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(StableTrackerError, match=r"^trim: no policy.pt in .*run \(train the run first\)$"):
        trim_module.trim_run(run)
    _policy_file(run / "policy.pt", TaskConfig())
    trainers = (run / "policy.pt").read_bytes()
    monkeypatch.setattr(trim_module, "measure_offsets", _measured({3.0: 0.05}))
    record = trim_module.trim_run(run, seed=4)
    assert (run / UNTRIMMED).read_bytes() == trainers
    assert load_checkpoint(run / "policy.pt", expect_kind="policy")["trim"] == record["trim"]
    assert json.loads((run / "trim.json").read_text())["trim"] == record["trim"]
    assert record["before"]["seed"] == 4 and record["trim"]["shift_m"] == pytest.approx([0.05])
    # Trimmed already: refined in place, the trainer's copy kept as it was.
    record = trim_module.trim_run(run)
    assert (run / UNTRIMMED).read_bytes() == trainers
    assert record["trim"]["shift_m"] == pytest.approx([0.1]) and record["before"]["seed"] == 0


def test_trim_run_takes_a_range_trim_and_refuses_one_before_copying(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(trim_module, "measure_offsets", _measured({3.0: 0.05}, {3.0: -0.1}))
    fixed, ranged = tmp_path / "fixed", tmp_path / "ranged"
    fixed.mkdir(), ranged.mkdir()
    _policy_file(fixed / "policy.pt", TaskConfig())
    with pytest.raises(StableTrackerError) as err:
        trim_module.trim_run(fixed, range_trim=True)
    assert str(err.value).startswith(f"trim --range: {fixed / 'policy.pt'} does not observe")
    assert not (fixed / UNTRIMMED).exists() and not (fixed / "trim.json").exists()
    _policy_file(ranged / "policy.pt", TaskConfig(obs_distance=True, distance_range_m=(1.0, 6.0)))
    record = trim_module.trim_run(ranged, range_trim=True)
    assert record["trim"]["range_m"] == pytest.approx([0.2])  # two passes of 0.1 short
    assert load_checkpoint(ranged / "policy.pt", expect_kind="policy")["trim"]["range_m"] == record["trim"]["range_m"]
