"""``stabletracker ship`` (report/model_card.py): an occupied --out is refused unless --force, which
replaces the folder whole through a sibling written first. The bar's evaluation is stubbed: these
tests are about the folder, not the numbers (tests/test_shipped_policy.py checks those)."""

from __future__ import annotations

import json
import shutil
import stat
from pathlib import Path
from types import SimpleNamespace

import pytest

import stabletracker.report.model_card as mc
from stabletracker.atomic import default_mode
from stabletracker.errors import StableTrackerError

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "shac_quick"
RUN = {"trajectory": "8", "speed": 1.5, "distance": 3.0, "perspective_deg": 0.0, "duration_s": 30.0,
       "start_tilt_deg": 0.0, "mae": {"e_H": 0.01, "e_V": 0.02, "e_d": 0.1},
       "std": {"e_H": 0.001, "e_V": 0.002, "e_d": 0.01}, "lost_fraction": 0.0}  # fmt: skip


@pytest.fixture
def run_dir(tmp_path: Path, monkeypatch) -> Path:
    """A run folder (the shipped policy's files) whose bar evaluation takes no time."""
    run = tmp_path / "run"
    run.mkdir()
    for name in ("policy.pt", "config.yaml", "metrics.csv"):
        shutil.copyfile(SHIPPED / name, run / name)
    monkeypatch.setattr(mc, "load_policy", lambda path: None)
    monkeypatch.setattr(mc, "evaluate", lambda policy, specs, seed: SimpleNamespace(summary=lambda: [dict(RUN)]))
    monkeypatch.setattr(mc, "check_bar", lambda runs, centring: {"pass": True, "checks": {}})
    return run


def test_an_occupied_folder_is_refused_without_force(run_dir: Path, tmp_path: Path, cli) -> None:
    out = tmp_path / "shipped"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, stdout, err = cli(["ship", str(run_dir), "--out", str(out)])
    assert code == 2 and stdout == "" and len(err.strip().splitlines()) == 1
    assert err.startswith(f"error: --out {out} is not empty (notes.txt); pass --force to replace the folder whole")
    assert [p.name for p in out.iterdir()] == ["notes.txt"] and (out / "notes.txt").read_text() == "mine"


def test_force_replaces_the_folder_whole(run_dir: Path, tmp_path: Path, cli) -> None:
    out = tmp_path / "shipped"
    out.mkdir()
    for stale in ("sweep.json", "trim.json", "selection.json"):  # an earlier shipment's records
        (out / stale).write_text("{}")
    code, stdout, err = cli(["ship", str(run_dir), "--out", str(out), "--force"])
    assert code == 0, err
    shipped = sorted(p.name for p in out.iterdir())
    assert shipped == ["MODEL_CARD.md", "bar_eval.json", "config.yaml", "metrics.csv", "policy.pt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "shipped"]  # no temporary left beside
    assert "## Training curve" in (out / "MODEL_CARD.md").read_text()  # drawn from the run's metrics.csv
    assert stat.S_IMODE(out.stat().st_mode) == default_mode(directory=True)  # not mkdtemp's 0700


def test_a_new_or_empty_folder_needs_no_force(run_dir: Path, tmp_path: Path) -> None:
    for out in (tmp_path / "new" / "shipped", tmp_path / "empty"):
        if out.name == "empty":
            out.mkdir()
        mc.ship_policy(run_dir, out)
        assert (out / "MODEL_CARD.md").is_file() and (out / "policy.pt").is_file()


def test_a_failed_shipment_leaves_the_old_folder_as_it_was(run_dir: Path, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "shipped"
    mc.ship_policy(run_dir, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    copy = shutil.copyfile

    def copy_until_full(src, dst):  # the disk fills up halfway through the new folder
        if Path(src).name == "metrics.csv":
            raise OSError(28, "No space left on device")
        return copy(src, dst)

    monkeypatch.setattr(mc.shutil, "copyfile", copy_until_full)
    with pytest.raises(OSError, match="No space"):
        mc.ship_policy(run_dir, out, force=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "shipped"]


def test_force_never_deletes_what_is_being_shipped(run_dir: Path, tmp_path: Path) -> None:
    for out in (run_dir, tmp_path):  # the run itself, a folder above it
        with pytest.raises(StableTrackerError, match=r"holds .*run.*which is being shipped"):
            mc.ship_policy(run_dir, out, force=True)
    assert (run_dir / "policy.pt").is_file()


def test_a_card_of_a_training_that_shared_the_machine_gives_no_wall_times(run_dir: Path, tmp_path: Path, cli) -> None:
    """Timings in a card are speed figures only when the training ran alone; ``--shared-machine``
    says it did not, and the card (its own line and the sweep's per-seed table) then gives none."""
    sweep = {"command": "stabletracker sweep --seeds 0-1", "preset": "quick", "overrides": {}, "engine": "local",
             "jobs": 2, "threads": 1, "passed": 2, "median_wall_time_s": 987.0,
             "trials": [{"run": f"runs/s{i}", "wall_time_s": 876.0 + i, "checks": {}, "pass": True} for i in (0, 1)]}
    (tmp_path / "sweep.json").write_text(json.dumps(sweep))
    for flag, timed in (([], True), (["--shared-machine"], False)):
        out = tmp_path / f"shipped{int(timed)}"
        code, _, err = cli(["ship", str(run_dir), "--out", str(out), "--sweep", str(tmp_path / "sweep.json"), *flag])
        assert code == 0, err
        card = (out / "MODEL_CARD.md").read_text()
        assert ("987 s" in card and "| s1 | 877 |" in card) == timed, card
        assert ("min on " in card) == timed and ("wall time: not given" in card) != timed
        assert "| s0 |" in card and "| s1 |" in card  # every seed's row either way


def test_notes_become_a_section_of_the_card_and_a_missing_file_is_one_line(run_dir: Path, tmp_path: Path, cli) -> None:
    (tmp_path / "notes.md").write_text("| seed | combined |\n|---|---|\n| 0 | 6.0 % |\n| 1 | 1.4 % |\n")
    out = tmp_path / "shipped"
    code, _, err = cli(["ship", str(run_dir), "--out", str(out), "--notes", str(tmp_path / "notes.md")])
    assert code == 0, err
    card = (out / "MODEL_CARD.md").read_text()
    assert "## Notes (given to `ship --notes`)\n\n| seed | combined |" in card and "| 1 | 1.4 % |" in card
    code, _, err = cli(["ship", str(run_dir), "--out", str(tmp_path / "other"), "--notes", str(tmp_path / "nope.md")])
    assert code == 2 and err.count("\n") == 1 and "No such file" in err
    assert not (tmp_path / "other" / "MODEL_CARD.md").exists()


def test_the_card_states_the_range_trim_when_the_policy_has_one() -> None:
    import yaml

    from stabletracker.algorithms.common.checkpoint import load_checkpoint
    from stabletracker.report.model_card import model_card

    shipped = Path(__file__).resolve().parents[2] / "checkpoints" / "shac_robust"
    policy = load_checkpoint(shipped / "policy.pt", expect_kind="policy")
    config = yaml.safe_load((shipped / "config.yaml").read_text())
    card = lambda p: model_card("x", p, config, {}, [], {"checks": {}, "pass": True}, shipped_dir=str(shipped))  # noqa: E731
    vertical = {k: v for k, v in policy["trim"].items() if k != "range_m"}
    assert "range trim" not in card({**policy, "trim": vertical})
    ranged = {**policy, "trim": {**vertical, "range_m": [0.0, -0.25, 0.0, 0.3, 0.0]}}
    assert "range trim (`trim --range`): the observed desired distance is moved by +0.000 m at 1 m, -0.250 m at 2 m" \
        in card(ranged)


def test_the_card_names_a_recurrent_actors_memory(run_dir: Path, tmp_path: Path, cli) -> None:
    import torch

    data = torch.load(run_dir / "policy.pt", weights_only=True)
    assert "memory_dim" not in data
    code, _, err = cli(["ship", str(run_dir), "--out", str(tmp_path / "mlp")])
    assert code == 0, err
    assert "- algorithm: shac, actor 256x256 ELU + LayerNorm" in (tmp_path / "mlp" / "MODEL_CARD.md").read_text()
    torch.save({**data, "memory_dim": 32}, run_dir / "policy.pt")  # the card reads the file's record
    code, _, err = cli(["ship", str(run_dir), "--out", str(tmp_path / "gru")])
    assert code == 0, err
    card = (tmp_path / "gru" / "MODEL_CARD.md").read_text()
    assert "- algorithm: shac, actor GRU 32 units, then 256x256 ELU + LayerNorm" in card
