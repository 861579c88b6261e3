"""Files given where a policy is wanted (eval --policy, export --checkpoint, fly --policy): a run
folder resolves to its policy.pt, a training checkpoint to its policy part, and any other file is
one line saying what the file is; never a traceback."""

import shutil
from pathlib import Path

import pytest
import torch

from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.errors import StableTrackerError

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "shac_quick" / "policy.pt"


@pytest.fixture(autouse=True)
def _process_flags_untouched(monkeypatch):
    """fly/train in process would set the thread count and flush subnormals for the whole test
    process (runtime.configure_process); what these tests check comes before either matters."""
    monkeypatch.setattr("stabletracker.runtime.configure_process", lambda *a, **k: None)


def _policy_dict() -> dict:
    return {k: v for k, v in torch.load(SHIPPED, weights_only=True).items() if k != "format_version"}


def test_a_run_folder_and_a_training_checkpoint_resolve_to_the_policy(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(SHIPPED, run / "policy.pt")
    save_atomic({"kind": "training", "policy": _policy_dict()}, run / "checkpoint.pt")
    ref = LearnedPolicy.load(SHIPPED).actor.state_dict()
    for given in (run, run / "checkpoint.pt"):
        got = LearnedPolicy.load(given).actor.state_dict()
        assert all(torch.equal(got[k], ref[k]) for k in ref)


def test_export_takes_a_run_folder_as_its_help_says(tmp_path, cli):
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(SHIPPED, run / "policy.pt")
    code, out, err = cli(["export", "--checkpoint", str(run), "--onnx", str(tmp_path / "p.onnx")])
    assert code == 0 and (tmp_path / "p.onnx").is_file(), err


BAD_FILES = {  # name: (bytes, what the one line says the file is)
    "empty.pt": (b"", "an empty file"),
    "notes.pt": (b"hello, not weights\n", "a text file, not a PyTorch file"),
    "model.onnx": (b"\x08\x07\x12\x07pytorch\x1a", "an ONNX model; give the policy.pt it was exported from"),
    "cut.pt": (b"PK\x03\x04" + bytes(40), "a damaged PyTorch file"),
    "noise.pt": (bytes(range(200, 256)), "not a PyTorch file"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
@pytest.mark.parametrize("command", ["eval", "export", "fly"])
def test_a_file_that_is_no_policy_is_one_line_exit_2(tmp_path, cli, name, command):
    data, what = BAD_FILES[name]
    path = tmp_path / name
    path.write_bytes(data)
    argv = {"eval": ["eval", "--policy", str(path), "--duration", "1"],
            "export": ["export", "--checkpoint", str(path), "--onnx", str(tmp_path / "o.onnx")],
            "fly": ["fly", "--policy", str(path), "--connect", "udpin:127.0.0.1:9", "--wait-s", "0.1"],
            }[command]  # fmt: skip
    code, _, err = cli(argv)
    assert code == 2 and err.count("\n") == 1 and what in err and str(path) in err, err


def test_a_torch_file_of_the_wrong_kind_says_what_it_is_and_what_is_wanted(tmp_path):
    torch.save({"weights": torch.zeros(2)}, tmp_path / "state_dict.pt")
    with pytest.raises(StableTrackerError, match="a PyTorch file this program did not write"):
        LearnedPolicy.load(tmp_path / "state_dict.pt")
    with pytest.raises(StableTrackerError) as info:
        load_checkpoint(SHIPPED, expect_kind="training")
    assert str(info.value) == (f"{SHIPPED}: is a policy file (policy.pt); this needs a training checkpoint "
                               "(checkpoint.pt)")  # fmt: skip
    save_atomic({"kind": "training"}, tmp_path / "checkpoint.pt")  # one with no policy part
    with pytest.raises(StableTrackerError, match="holds no policy"):
        LearnedPolicy.load(tmp_path / "checkpoint.pt")
    broken = _policy_dict()
    del broken["hidden"]
    save_atomic(broken, tmp_path / "hand_made.pt")
    with pytest.raises(StableTrackerError, match="lacks or has a malformed network field"):
        LearnedPolicy.load(tmp_path / "hand_made.pt")


def test_an_empty_run_folder_says_it_has_no_policy_yet(tmp_path):
    with pytest.raises(StableTrackerError, match=r"policy file not found: .*policy.pt \(a run folder holds one"):
        LearnedPolicy.load(tmp_path)
