"""The vertical trim (evaluation/trim.py) on a trained policy and in the recipe's wiring.

On the shipped policy with its trim taken off: the calibration removes the offset it measures
(residual of a few mm at every d), and the flight moves down by exactly the trim, because the
closed loop is invariant to a shift in height. In the recipe: ``train`` with ``trim=true`` keeps the
trainer's policy as ``policy_untrimmed.pt``, trims ``policy.pt`` once, records the cost in the
summary, and trims again after a resume; the sweep checks trimmed snapshots; the CLI.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.cli import main
from stabletracker.evaluation.policies import task_config_for
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.suites import TRIM_DISTANCES_M, trim_specs
from stabletracker.evaluation.trim import SETTLE_S, UNTRIMMED, measure_offsets, trim_policy
from stabletracker.sweep import run_sweep
from stabletracker.training import finish_recipe, plan_training

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "shac_quick" / "policy.pt"


def _untrimmed_copy(src: Path, dst: Path) -> Path:
    data = load_checkpoint(src, expect_kind="policy")
    save_atomic({k: v for k, v in data.items() if k not in ("format_version", "trim")}, dst)
    return dst


def _mean_height_above_target_m(policy_file: Path, distance_m: float) -> float:
    policy = LearnedPolicy.load(policy_file)
    result = evaluate(policy, trim_specs((distance_m,)), task_config_for(["p"], [policy]), seed=0)
    first = int(round(SETTLE_S / result.dt_s))
    return float((result.drone_pos_w[:, first:, 2] - result.target_pos_w[:, first:, 2]).mean())


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("trim")
    raw = _untrimmed_copy(SHIPPED, folder / "raw.pt")
    record = trim_policy(raw, folder / "trimmed.pt")
    return {"raw": raw, "trimmed": folder / "trimmed.pt", "record": record,
            "after": measure_offsets(LearnedPolicy.load(folder / "trimmed.pt"))}  # fmt: skip


def test_the_calibration_removes_the_offset_it_measures(calibrated: dict) -> None:
    before = calibrated["record"]["before"]["distances"]
    after = calibrated["after"]["distances"]
    assert [r["distance_m"] for r in before] == list(TRIM_DISTANCES_M) == calibrated["record"]["trim"]["distance_m"]
    # The trim is the offset measured, point by point.
    assert calibrated["record"]["trim"]["shift_m"] == pytest.approx([r["down_m"] for r in before], abs=1e-6)
    assert max(abs(r["down_m"]) for r in before) > 0.02  # there was an offset to remove
    for b, a in zip(before, after, strict=True):
        assert abs(a["down_m"]) <= 0.005, (b, a)  # what is left is millimetres
        assert abs(a["signed_e_v"]) <= 0.005
        assert a["abs_e_v"] <= b["abs_e_v"] + 0.002
        assert a["lost_fraction"] == 0.0


def test_the_flight_moves_down_by_the_trim(calibrated: dict) -> None:
    trim = calibrated["record"]["trim"]
    trim_3m = float(np.interp(3.0, trim["distance_m"], trim["shift_m"]))
    height = _mean_height_above_target_m
    moved = height(calibrated["trimmed"], 3.0) - height(calibrated["raw"], 3.0)
    assert moved == pytest.approx(-trim_3m, abs=0.003)


@pytest.mark.slow  # 15 s; make test-all (the default run keeps the calibration and flight tests)
def test_calibrating_a_trimmed_policy_again_only_refines_it(calibrated: dict, tmp_path: Path) -> None:
    again = trim_policy(calibrated["trimmed"], tmp_path / "again.pt")
    first = calibrated["record"]["trim"]["shift_m"]
    assert again["trim"]["shift_m"] == pytest.approx(first, abs=0.005)
    assert again["trim"]["shift_m"] != first  # the residual was added, not the offset again


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    from stabletracker.runtime import configure_process

    configure_process()
    run = tmp_path_factory.mktemp("recipe") / "run"
    plan_training("shac", "tiny", run, 0, "test", overrides=["total_steps=64", "trim=true"]).run(progress=False)
    return run


def test_train_keeps_the_trainers_policy_and_trims_once(tiny_run: Path) -> None:
    last_snapshot = sorted((tiny_run / "snapshots").glob("policy_*.pt"))[-1]
    assert (tiny_run / UNTRIMMED).read_bytes() == last_snapshot.read_bytes()  # the trainer's own policy.pt
    trimmed = load_checkpoint(tiny_run / "policy.pt", expect_kind="policy")
    untrimmed = load_checkpoint(tiny_run / UNTRIMMED, expect_kind="policy")
    assert "trim" in trimmed and "trim" not in untrimmed
    assert trimmed["trim"]["distance_m"] == [3.0]  # the tiny preset observes no d: one point at its d
    assert all(torch.equal(trimmed["state_dict"][k], v) for k, v in untrimmed["state_dict"].items())
    record = json.loads((tiny_run / "trim.json").read_text())
    assert record["trim"] == trimmed["trim"]
    summary = json.loads((tiny_run / "summary.json").read_text())
    assert summary["recipe_wall_time_s"] == pytest.approx(summary["wall_time_s"] + summary["trim_wall_time_s"])
    # Finished: a second pass (the sweep re-checking a trial) does not trim again.
    cfg = plan_training("shac", "tiny", tiny_run, 0, "test", resume=True).cfg
    before = (tiny_run / "policy.pt").read_bytes()
    assert finish_recipe(cfg, tiny_run, summary) == summary
    assert (tiny_run / "policy.pt").read_bytes() == before


@pytest.mark.slow  # 13 s; make test-all (the default run keeps the trim of a fresh run)
def test_a_resumed_run_is_trimmed_again_from_the_new_policy(tiny_run: Path) -> None:
    plan = plan_training("shac", "tiny", tiny_run, 0, "resume", overrides=["total_steps=128"], resume=True)
    summary = plan.run(progress=False)
    assert summary["global_steps"] == 128 and "recipe_wall_time_s" in summary
    last_snapshot = sorted((tiny_run / "snapshots").glob("policy_*.pt"))[-1]
    assert last_snapshot.name.endswith("0000000128.pt")
    assert (tiny_run / UNTRIMMED).read_bytes() == last_snapshot.read_bytes()
    assert "trim" in load_checkpoint(tiny_run / "policy.pt", expect_kind="policy")


@pytest.mark.slow  # end to end, ~30-50 s here; make test-all runs it
def test_a_sweep_of_a_trimming_recipe_checks_trimmed_snapshots(tmp_path: Path) -> None:
    doc = run_sweep("tiny", [0], tmp_path / "sweep", {"total_steps": 64, "trim": True}, snapshots=True,
                    bar_duration_s=0.6)  # fmt: skip
    row = doc["trials"][0]
    run = Path(row["run"])
    summary = json.loads((run / "summary.json").read_text())
    assert row["wall_time_s"] == summary["recipe_wall_time_s"]  # the recipe's time, trim included
    trimmed = sorted((run / "snapshots_trimmed").glob("policy_*.pt"))
    assert [p.name for p in trimmed] == [p.name for p in sorted((run / "snapshots").glob("policy_*.pt"))]
    assert all("trim" in load_checkpoint(p, expect_kind="policy") for p in trimmed)
    for snap in row["snapshots"]:
        meta = load_checkpoint(run / "snapshots" / snap["snapshot"], expect_kind="policy")["meta"]
        assert snap["wall_time_s"] > meta["wall_time_s"]  # the trim's seconds are counted


def test_the_trim_command(tiny_run: Path, tmp_path: Path, capsys) -> None:
    src = tiny_run / UNTRIMMED
    assert main(["trim", str(src), "--output", str(tmp_path / "t.pt")]) == 0
    assert "trim" in load_checkpoint(tmp_path / "t.pt", expect_kind="policy")
    assert "offset down m" in capsys.readouterr().err
    assert main(["trim", str(tmp_path / "missing.pt")]) == 2
    assert capsys.readouterr().err.strip() == f"error: policy not found: {tmp_path / 'missing.pt'}"
    assert main(["trim", str(tiny_run), "--output", str(tmp_path / "x.pt")]) == 2
    assert "trimmed in place" in capsys.readouterr().err
    # The range trim of a policy that does not observe d was silently skipped; now refused before
    # anything is flown or written (the tiny preset observes no d).
    before = (tiny_run / "policy.pt").read_bytes()
    for args in ([str(src), "--output", str(tmp_path / "r.pt")], [str(tiny_run)]):
        assert main(["trim", *args, "--range"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: trim --range: ") and "does not observe the desired distance" in err
        assert "\n" not in err
    assert not (tmp_path / "r.pt").exists() and (tiny_run / "policy.pt").read_bytes() == before


def test_distances_never_in_view_are_left_out_of_the_trim(tiny_run: Path, tmp_path: Path, monkeypatch) -> None:
    # A policy early in training may never hold the target at some d: nothing to measure there.
    import stabletracker.evaluation.trim as trim_module

    def offsets(down_by_d: dict) -> dict:
        rows = [{"distance_m": d, "down_m": v, "signed_e_v": None if v is None else 0.1, "abs_e_v": 1.0,
                 "lost_fraction": 1.0 if v is None else 0.0} for d, v in down_by_d.items()]  # fmt: skip
        return {"runs": 60, "settle_s": SETTLE_S, "seed": 0, "distances": rows}

    src = tiny_run / UNTRIMMED
    monkeypatch.setattr(trim_module, "measure_offsets", lambda p, seed=0: offsets({1.0: None, 3.0: 0.2, 6.0: 0.5}))
    record = trim_policy(src, tmp_path / "part.pt")
    assert record["trim"]["distance_m"] == [3.0, 6.0] and record["trim"]["shift_m"] == pytest.approx([0.2, 0.5])
    assert load_checkpoint(tmp_path / "part.pt", expect_kind="policy")["trim"] == record["trim"]
    monkeypatch.setattr(trim_module, "measure_offsets", lambda p, seed=0: offsets({1.0: None, 3.0: None}))
    record = trim_policy(src, tmp_path / "none.pt")
    assert record["trim"] is None
    assert "trim" not in load_checkpoint(tmp_path / "none.pt", expect_kind="policy")


def test_the_range_trim_corrects_what_each_pass_measures_within_the_trained_range(tmp_path, monkeypatch) -> None:
    """Calibration arithmetic (measurements given): pass 1 asks for d - e_d, pass 2 adds what is
    left; d + r stays in the trained 1-6 m; a policy that does not observe d gets no range trim."""
    import stabletracker.evaluation.trim as trim_module

    passes = iter([{1.0: 0.5, 3.0: -0.1, 4.5: -0.3, 6.0: -0.6}, {1.0: 0.5, 3.0: -0.02, 4.5: -0.07, 6.0: -0.6}])

    def offsets(policy, seed=0) -> dict:
        rows = [{"distance_m": d, "down_m": 0.0, "signed_e_v": 0.0, "abs_e_v": 0.0, "lost_fraction": 0.0,
                 "signed_e_d_m": e} for d, e in next(passes).items()]  # fmt: skip
        return {"runs": 60, "settle_s": SETTLE_S, "seed": 0, "distances": rows}

    monkeypatch.setattr(trim_module, "measure_offsets", offsets)
    raw = _untrimmed_copy(SHIPPED, tmp_path / "raw.pt")
    record = trim_policy(raw, tmp_path / "ranged.pt", range_trim=True)
    # d = 1 m (too far) and 6 m (too short) would ask for d outside 1-6 m: held at the bound.
    assert record["trim"]["range_m"] == pytest.approx([0.0, 0.12, 0.37, 0.0])
    assert [r["signed_e_d_m"] for r in record["after"]["distances"]] == [0.5, -0.02, -0.07, -0.6]
    assert load_checkpoint(tmp_path / "ranged.pt", expect_kind="policy")["trim"] == record["trim"]
    passes = iter([{1.0: 0.5, 3.0: -0.1, 4.5: -0.3, 6.0: -0.6}])
    assert "range_m" not in trim_policy(raw, tmp_path / "plain.pt")["trim"]  # not asked for: one pass, no range


@pytest.mark.slow  # ~2 min; make test-all
def test_the_range_trim_brings_the_flown_range_to_d(tmp_path: Path) -> None:
    """On the shipped quick policy (trim off), which settles 0.10-0.16 m short at 2-4.5 m on the trim
    loops: with the range trim the measured signed range error at 2, 3 and 4.5 m is within 3 cm
    (measured 2026-12-24: within 1 mm)."""
    raw = _untrimmed_copy(SHIPPED, tmp_path / "raw.pt")
    record = trim_policy(raw, tmp_path / "ranged.pt", range_trim=True)
    before = {r["distance_m"]: r["signed_e_d_m"] for r in record["before"]["distances"]}
    flown = measure_offsets(LearnedPolicy.load(tmp_path / "ranged.pt"))["distances"]
    after = {r["distance_m"]: r["signed_e_d_m"] for r in flown}
    assert before[4.5] < -0.08
    for d in (2.0, 3.0, 4.5):
        assert abs(after[d]) < 0.03, (d, before[d], after[d])
