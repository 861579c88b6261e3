"""Shared test helpers."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from stabletracker.cli import main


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
