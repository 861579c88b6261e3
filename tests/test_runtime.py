"""Checks at the door: devices and output folders give one-line errors before any work starts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from stabletracker.errors import StableTrackerError
from stabletracker.runtime import check_device, check_output_dir, configure_process


def test_devices() -> None:
    assert check_device("cpu") == torch.device("cpu")
    with pytest.raises(StableTrackerError, match="unknown device 'tpu'"):
        check_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(StableTrackerError, match="CUDA is not available"):
            check_device("cuda")


def test_output_dirs(tmp_path: Path) -> None:
    assert check_output_dir(tmp_path / "a" / "b").is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(StableTrackerError, match="exists and is not a folder"):
        check_output_dir(tmp_path / "file")
    with pytest.raises(StableTrackerError, match="cannot write there"):
        check_output_dir("/proc/forbidden")


def test_process_settings() -> None:
    before = torch.get_num_threads()
    try:
        configure_process(1)
        assert torch.get_num_threads() == 1
        # Flushed: the smallest subnormal float32 times 1 is 0.
        assert float(torch.tensor(1e-45, dtype=torch.float32) * 1.0) == 0.0
    finally:
        torch.set_num_threads(before)
        torch.set_flush_denormal(False)
    with pytest.raises(StableTrackerError, match="--threads"):
        configure_process(-1)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["train", "--preset", "tiny", "--device", "tpu"], "unknown device 'tpu'"),
        (["train", "--algo", "ppo", "--preset", "tiny", "--device", "tpu"], "unknown device 'tpu'"),
        (["eval", "--out", "/proc/forbidden"], "cannot write there"),
        (["train", "--preset", "tiny", "--out", "/proc/forbidden"], "cannot write there"),
        (["sweep", "--preset", "tiny", "--out", "/proc/forbidden"], "cannot write there"),
    ]
    + ([] if torch.cuda.is_available() else [(["train", "--preset", "tiny", "--device", "cuda"], "CUDA is not")]),
)
def test_the_cli_stops_at_the_door_in_one_line(argv: list[str], words: str, tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "stabletracker", *argv], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)  # fmt: skip
    assert res.returncode == 2 and words in res.stderr, res.stderr
    assert res.stderr.startswith("error:") and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_process_settings_unflush_for_a_later_training_in_the_same_process() -> None:
    # `reproduce` trains SHAC (flushed) and then PPO and SAC (not flushed) in one process.
    try:
        configure_process(flush_denormal=True)
        configure_process(flush_denormal=False)
        assert float(torch.tensor(1e-45, dtype=torch.float32) * 1.0) > 0.0
    finally:
        torch.set_flush_denormal(False)
