"""Shared test helpers."""

from __future__ import annotations

import os
from collections.abc import Callable

import pytest
import torch
from hypothesis import HealthCheck, settings

from stabletracker.cli import main

# Property-based tests (tests/test_fuzz.py): a small fixed budget for `make test` (derandomized, so
# every run draws the same examples), many more under `make test-all` (HYPOTHESIS_PROFILE=thorough).
_FUZZ = {"deadline": None, "database": None, "suppress_health_check": [HealthCheck.function_scoped_fixture]}
settings.register_profile("fast", max_examples=25, derandomize=True, **_FUZZ)
settings.register_profile("thorough", max_examples=400, **_FUZZ)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fast"))


@pytest.fixture(autouse=True)
def _process_flags_restored():
    """Each test starts from the process's default float and thread settings: a command run in
    process (runtime.configure_process) flushes subnormals and sets the thread count for the whole
    process, which would leak into every later test (Hypothesis, for one, refuses to draw floats
    when subnormals are flushed)."""
    threads = torch.get_num_threads()
    yield
    torch.set_flush_denormal(False)
    torch.set_num_threads(threads)


@pytest.fixture
def cli(capsys) -> Callable[[list[str]], tuple[int, str, str]]:
    """``cli(argv)`` -> exit code, stdout, stderr of ``stabletracker ARGV`` (argparse's errors
    raise SystemExit, ours return the code)."""

    def run(argv: list[str]) -> tuple[int, str, str]:
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
        out, err = capsys.readouterr()
        return code, out, err

    return run
