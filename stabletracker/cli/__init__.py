"""Command line: ``stabletracker eval|train|sweep|select|trim|ship|export|bench|demo|reproduce|report|fly|...``.

Every user mistake (bad argument, missing or malformed file, invalid config) prints one line
``error: ...`` and exits with code 2; no traceback.

One module per command, each with ``add_parser(sub)`` and ``run(args) -> int``: it parses, calls
the library, prints (``_common`` holds what several share). The numbers, the bar, the model card
and the suite list live in the library.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from stabletracker.errors import StableTrackerError, one_line


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own code)
        print(f"error: {one_line(message)}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from stabletracker.cli import (
        bench,
        demo,
        evaluate,
        export,
        fly,
        flylog,
        report,
        reproduce,
        select,
        ship,
        sim_vehicle,
        sweep,
        train,
        trim,
    )  # fmt: skip

    p = _Parser(prog="stabletracker", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    commands = (evaluate, train, sweep, bench, select, trim, ship, export, demo, reproduce, report, fly, sim_vehicle,
                flylog)  # fmt: skip
    for command in commands:  # help order
        command.add_parser(sub)
    return p


def _check_at_the_door(args: argparse.Namespace) -> None:
    """A device that does not exist here and an output folder that cannot be written are one-line
    errors before any work starts (not a traceback minutes later)."""
    from stabletracker.runtime import check_device, check_output_dir, check_output_file

    if getattr(args, "device", None):
        check_device(args.device)
    if getattr(args, "out", None):
        check_output_dir(args.out)
    for dest, flag in getattr(args, "output_files", {}).items():  # each command names its file outputs
        if getattr(args, dest, None):
            check_output_file(getattr(args, dest), flag, force=getattr(args, "force", False))


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _check_at_the_door(args)
        return args.func(args)
    except StableTrackerError as exc:
        print(f"error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not a user mistake: one line here, the traceback in a file
        print(f"internal error: {type(exc).__name__}: {one_line(_first_line(exc))} ({_write_crash_log()})",
              file=sys.stderr)  # fmt: skip
        return 1


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else "(no message)"


def crash_dir() -> Path:
    """Where tracebacks of internal errors go: $XDG_CACHE_HOME/stabletracker (~/.cache/stabletracker)."""
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache) / "stabletracker"


def _write_crash_log() -> str:
    """Write the traceback being handled to crash-<time>-<pid>.log; what the one line says of it."""
    import time
    import traceback

    text = f"stabletracker {' '.join(sys.argv[1:])}\n{traceback.format_exc()}"
    try:
        folder = crash_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"crash-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.log"
        path.write_text(text)
    except OSError as exc:
        return f"the traceback could not be written: {exc.strerror or exc}"
    return f"traceback in {path}"


__all__ = ["build_parser", "crash_dir", "main"]
