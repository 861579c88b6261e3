"""benchmarks/throughput_ratio.py refuses what it cannot measure in one line, before any work."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "throughput_ratio.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_an_unknown_revision_is_one_line_and_a_nonzero_exit() -> None:
    out = _run("no-such-revision-xyz")
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert out.stderr.strip().startswith("error: no package at revision 'no-such-revision-xyz'")
    assert len(out.stderr.strip().splitlines()) == 1


def test_rounds_and_windows_must_be_positive() -> None:
    out = _run("HEAD", "--rounds", "0")
    assert out.returncode == 2 and out.stderr.strip() == "error: --rounds and --windows must be >= 1"
