"""Checkpoint loads, by exact hand values (stabletracker/algorithms/common/checkpoint.py): a run folder
given for its checkpoint, a GPU-written checkpoint read onto the CPU, the safe load (no arbitrary
objects, even when the environment asks torch for unsafe loads), and the one line of every
refusal: not found, unreadable (with what the file looks like: empty, ONNX, damaged, text, other
bytes), unknown format, and the wrong kind."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

import pytest
import torch
import torch.serialization

from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.errors import StableTrackerError


def _refusal(path: Path, **kw) -> str:
    with pytest.raises(StableTrackerError) as info:
        load_checkpoint(path, **kw)
    return str(info.value)


def test_a_run_folder_is_read_through_its_checkpoint(tmp_path: Path) -> None:
    save_atomic({"kind": "training", "counters": {"global_steps": 64}}, tmp_path / "checkpoint.pt")
    assert load_checkpoint(tmp_path) == {"format_version": 1, "kind": "training", "counters": {"global_steps": 64}}
    assert _refusal(tmp_path / "sub") == f"checkpoint not found: {tmp_path / 'sub'}"
    (tmp_path / "empty").mkdir()
    assert _refusal(tmp_path / "empty") == f"checkpoint not found: {tmp_path / 'empty' / 'checkpoint.pt'}"


def test_a_checkpoint_written_on_a_gpu_loads_onto_the_cpu(tmp_path: Path, monkeypatch) -> None:
    """Its tensors are tagged "cuda:0" in the file (what torch.save writes for GPU tensors)."""
    with monkeypatch.context() as m:
        m.setattr(torch.serialization, "location_tag", lambda storage: "cuda:0")
        save_atomic({"kind": "training", "w": torch.tensor([1.5, -2.0])}, tmp_path / "checkpoint.pt")
    data = load_checkpoint(tmp_path / "checkpoint.pt", expect_kind="training")
    assert data["w"].device == torch.device("cpu") and data["w"].tolist() == [1.5, -2.0]


@pytest.mark.parametrize("force_unsafe", ["0", "1"])
def test_a_checkpoint_holding_an_arbitrary_object_is_refused(tmp_path: Path, monkeypatch, force_unsafe) -> None:
    """Tensors and plain data only; torch's TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1 (which turns the
    default unsafe) cannot turn it off, because the load asks for weights_only explicitly."""
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", force_unsafe)
    path = tmp_path / "checkpoint.pt"
    torch.save({"format_version": 1, "kind": "training", "where": PurePosixPath("/x")}, path)
    assert _refusal(path) == (f"{path}: not a readable checkpoint (a PyTorch file holding objects other than "
                              "tensors and plain data, which the safe load refuses)")  # fmt: skip


# ---------------------------------------------------------------------- what an unreadable file looks like


def test_an_empty_file_is_named_empty(tmp_path: Path) -> None:
    path = tmp_path / "policy.pt"
    path.write_bytes(b"")
    assert _refusal(path) == f"{path}: not a readable checkpoint (an empty file)"


@pytest.mark.parametrize("name", ["policy.onnx", "POLICY.ONNX"])
def test_an_onnx_model_is_named_with_what_to_give_instead(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(b"\x08\x07\x12\x07pytorch")  # an ONNX protobuf's first bytes
    assert _refusal(path) == (f"{path}: not a readable checkpoint (an ONNX model; give the policy.pt it was "
                              "exported from)")  # fmt: skip


def test_a_truncated_torch_file_is_named_damaged_with_the_error(tmp_path: Path) -> None:
    whole = tmp_path / "whole.pt"
    save_atomic({"kind": "training", "w": torch.zeros(64)}, whole)
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(whole.read_bytes()[:200])  # starts with the zip's "PK\x03\x04"
    assert _refusal(path) == f"{path}: not a readable checkpoint (a damaged PyTorch file: RuntimeError)"


def test_a_text_file_is_named_text(tmp_path: Path) -> None:
    """Printable ASCII (space included) with tabs, carriage returns and newlines."""
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(b"step,tag,value\r\n10 a\t1\n~")
    assert _refusal(path) == f"{path}: not a readable checkpoint (a text file, not a PyTorch file)"


def test_only_the_first_64_bytes_decide_text(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(b"a" * 64 + b"\x00\x01\x02")
    assert _refusal(path) == f"{path}: not a readable checkpoint (a text file, not a PyTorch file)"


@pytest.mark.parametrize("head", [b"abc\x7fdef", b"abc\x00def", bytes([0x80, 0x02, 0x00, 0xFF])])
def test_other_bytes_are_named_with_the_error(tmp_path: Path, head: bytes) -> None:
    """DEL (127), NUL and high bytes are not text."""
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(head)
    error = type(_load_error(path)).__name__
    assert error in ("IndexError", "UnpicklingError")
    assert _refusal(path) == f"{path}: not a readable checkpoint (not a PyTorch file: {error})"


def _load_error(path: Path) -> Exception:
    try:
        torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # what torch itself raises for these bytes
        return exc
    raise AssertionError(f"{path} loaded")


# ---------------------------------------------------------------------- format and kind


@pytest.mark.parametrize("content", [{"kind": "training"}, {"format_version": 2}, torch.zeros(2), [1, 2]])
def test_a_torch_file_this_program_did_not_write_is_an_unknown_format(tmp_path: Path, content) -> None:
    path = tmp_path / "checkpoint.pt"
    torch.save(content, path)
    assert _refusal(path) == f"{path}: unknown checkpoint format (a PyTorch file this program did not write)"


def test_the_wrong_kind_names_what_was_given_and_what_is_needed(tmp_path: Path) -> None:
    policy, training, other = tmp_path / "policy.pt", tmp_path / "checkpoint.pt", tmp_path / "other.pt"
    save_atomic({"kind": "policy"}, policy)
    save_atomic({"kind": "training"}, training)
    save_atomic({"kind": "sb3-zip"}, other)
    assert _refusal(policy, expect_kind="training") == (f"{policy}: is a policy file (policy.pt); this needs a "
                                                        "training checkpoint (checkpoint.pt)")  # fmt: skip
    assert _refusal(training, expect_kind="policy") == (f"{training}: is a training checkpoint (checkpoint.pt); this "
                                                        "needs a policy file (policy.pt)")  # fmt: skip
    assert _refusal(other, expect_kind="policy") == (f"{other}: is a 'sb3-zip' checkpoint; this needs a policy file "
                                                     "(policy.pt)")  # fmt: skip
    assert load_checkpoint(other)["kind"] == "sb3-zip"  # no kind asked for: any kind loads


def test_a_kind_of_no_known_name_is_named_as_given(tmp_path: Path) -> None:
    """The public loader names any wanted kind, also one without a user's name in KIND_NAMES."""
    path = tmp_path / "checkpoint.pt"
    save_atomic({"kind": "training"}, path)
    assert _refusal(path, expect_kind="replay") == (f"{path}: is a training checkpoint (checkpoint.pt); this needs a "
                                                    "replay")  # fmt: skip
