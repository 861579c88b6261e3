"""The seed sweep end to end at the tiny preset: trials trained by the process pool, each final
policy and snapshot checked on the bar suite, the table, resuming a finished sweep, bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from stabletracker.errors import ConfigError
from stabletracker.sweep import Trial, expand_grid, parse_seeds, run_sweep


def test_seed_lists_and_grids_expand() -> None:
    assert parse_seeds("0-3") == [0, 1, 2, 3] and parse_seeds("5,1-2") == [1, 2, 5]
    with pytest.raises(ConfigError, match="--seeds"):
        parse_seeds("a-b")
    assert expand_grid([]) == [{}]
    grid = expand_grid(["actor_lr=1e-3,5e-4", "horizon=8,16"])
    assert grid == [{"actor_lr": "1e-3", "horizon": "8"}, {"actor_lr": "1e-3", "horizon": "16"},
                    {"actor_lr": "5e-4", "horizon": "8"}, {"actor_lr": "5e-4", "horizon": "16"}]  # fmt: skip
    with pytest.raises(ConfigError, match="--grid"):
        expand_grid(["horizon"])
    with pytest.raises(ConfigError, match="--grid: key 'horizon' is given twice"):  # was the last axis alone
        expand_grid(["horizon=8,16", "horizon=32"])
    assert Trial(3, {"task.num_scenes": 2}).name == "s3_num_scenes2"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("9-0", "--seeds: '9-0' is a descending range (write 0-9)"),  # was silently no seed at all
        ("0-3,7-5", "'7-5' is a descending range"),  # was 0-3 alone, 5-7 dropped without a word
        ("0-5,3", "seed 3 is given twice in '0-5,3'"),
        ("2,2", "seed 2 is given twice"),
        ("0-1000", "names 1001 seeds; at most 1000 in one sweep"),
        (f"0-{2**62}", "at most 1000"),  # answered at once, no list of 2**62 seeds
        (f"{2**63}", f"seed {2**63} (in '{2**63}') is outside 0 to 2**63-1 = {2**63 - 1}"),
        ("-1", "'-1' (of '-1') is not a seed"),
        ("0,", "'' (of '0,') is not a seed"),
    ],
)
def test_bad_seed_lists_are_one_line_errors_naming_the_part(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        parse_seeds(text)


def test_the_seed_limits_are_accepted() -> None:
    assert parse_seeds("0-999") == list(range(1000)) and parse_seeds(str(2**63 - 1)) == [2**63 - 1]


@pytest.mark.slow  # end to end, ~30-50 s here; make test-all runs it
def test_tiny_sweep_on_two_processes_writes_the_per_seed_table(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    doc = run_sweep("tiny", [0, 1], out, {"total_steps": 64}, grid=["horizon=8"], jobs=2, threads=1,
                    snapshots=True, bar_duration_s=0.6)  # fmt: skip
    names = [Path(r["run"]).name for r in doc["trials"]]
    assert names == ["s0_horizon8", "s1_horizon8"]  # in trial order, whatever finished first
    for r, seed in zip(doc["trials"], (0, 1), strict=True):
        run = Path(r["run"])
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        assert cfg["seed"] == seed and cfg["total_steps"] == 64 and cfg["horizon"] == 8
        assert r["agent_steps"] == 64 and r["threads"] == 1
        # The bar's checks at all three distances, the centring check, and a verdict.
        assert {"slow (<=1.5 m/s) mean |e_V|", "d 1.5 m: slow (<=1.5 m/s) mean |e_d| (m)",
                "d 4.5 m: max lost fraction at <=2.0 m/s", "centred: slow (<=1.5 m/s) mean |e_V|"} <= set(r["checks"])
        assert r["pass"] == all(c["pass"] for c in r["checks"].values())
        assert [s["agent_steps"] for s in r["snapshots"]] == [32, 64] and "first_pass" in r
        assert len(json.loads((run / "bar.json").read_text())["runs"]) == 168
    # Two seeds of one recipe are different trainings.
    w = [torch.load(Path(r["run"]) / "policy.pt", weights_only=True)["state_dict"]["net.0.weight"]
         for r in doc["trials"]]  # fmt: skip
    assert not w[0].equal(w[1])
    table = (out / "SWEEP.md").read_text()
    assert "| s0_horizon8 |" in table and "| s1_horizon8 |" in table and f"{doc['passed']} pass" in table
    saved = json.loads((out / "sweep.json").read_text())
    assert saved["passed"] == doc["passed"] and len(saved["trials"]) == 2
    # Run again: finished trials are not retrained (same recorded training time), only re-checked.
    again = run_sweep("tiny", [0], out, {"total_steps": 64}, grid=["horizon=8"], bar_duration_s=0.6)
    assert again["trials"][0]["wall_time_s"] == doc["trials"][0]["wall_time_s"]


def test_sweep_cli_rejects_bad_input_in_one_line(tmp_path: Path) -> None:
    exe = [sys.executable, "-m", "stabletracker", "sweep", "--preset", "tiny", "--out", str(tmp_path / "s")]
    for extra, words in ((["--seeds", "x"], "--seeds"), (["--grid", "nope=1", "--seeds", "0"], "nope"),
                         (["--engine", "slurm"], "invalid choice"), (["--jobs", "1000"], "--jobs must be in 1..256"),
                         (["--jobs", "0"], "got 0 and"), (["--threads", "-1"], "--threads in 0..256")):  # fmt: skip
        res = subprocess.run(exe + extra, capture_output=True, text=True, timeout=120)
        assert res.returncode == 2 and res.stderr.startswith("error:") and words in res.stderr, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1


def test_a_trained_trial_with_another_config_is_refused_naming_it_and_the_keys(tmp_path) -> None:
    from stabletracker.errors import ConfigError
    from stabletracker.training import plan_training

    out = tmp_path / "sweep"
    plan_training("shac", "tiny", out / "s0", 0, "stabletracker train", None, ["total_steps=32"]).run(progress=False)
    before = (out / "s0" / "checkpoint.pt").read_bytes()
    with pytest.raises(ConfigError) as info:
        run_sweep("tiny", [0], out, {"actor_lr": 0.01, "total_steps": 64}, bar_duration_s=1.0)
    assert str(info.value) == (f"sweep trial s0 ({out / 's0'}) was trained with another config: actor_lr (0.0005 "
                               "there, 0.01 now); choose another --out, or remove the trial's folder to train it anew")
    assert (out / "s0" / "checkpoint.pt").read_bytes() == before  # nothing trained, nothing overwritten
