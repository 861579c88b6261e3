"""Ctrl-C during `train`: the window under way ends, is checkpointed, the exact resume command is
printed, and that command continues the run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from stabletracker.algorithms.common.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[2]


def _train(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "stabletracker", "train", "--preset", "tiny", "--quiet", *argv],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)})  # fmt: skip


def test_ctrl_c_checkpoints_prints_the_resume_command_and_the_run_resumes(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = _train("--out", str(run), "total_steps=10000000")  # far more than the test waits for
    deadline = time.monotonic() + 120
    while not (run / "checkpoint.pt").exists():  # tiny checkpoints every window: training is under way
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    steps = load_checkpoint(run / "checkpoint.pt")["counters"]["global_steps"]
    assert f"resume with: stabletracker train --resume {run}\n" in err and "Traceback" not in err, err
    assert "interrupted: checkpoint at " in err
    done = int(err.split("interrupted: checkpoint at ")[1].split(" ")[0].replace(",", ""))
    assert done >= 32 and steps == done  # the checkpoint is the window's end the message names
    again = _train("--resume", str(run), f"total_steps={done + 32}")
    _, err = again.communicate(timeout=120)
    assert again.returncode == 0, err
    assert load_checkpoint(run / "checkpoint.pt")["counters"]["global_steps"] == done + 32
