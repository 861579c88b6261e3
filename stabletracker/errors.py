"""User-facing errors.

Anything a user can cause (bad argument, malformed file, invalid parameter) raises a
:class:`StableTrackerError` with a one-line message naming the problem. The CLI prints it as
``error: <message>`` and exits with code 2; it never shows a traceback for these.
"""


import re

# Every character str.splitlines() breaks at: what a user typed may hold them (a pasted newline).
_LINE_BREAKS = re.compile("[\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029]")


def one_line(message: str) -> str:
    """``message`` with its line breaks escaped as Python writes them (a newline as \\n): the CLI's
    errors stay one line even when they quote text a user typed with a line break in it."""
    return _LINE_BREAKS.sub(lambda m: repr(m.group())[1:-1], message)


class StableTrackerError(Exception):
    """A user mistake: the message is one line, names the problem, and is shown as is."""


class ConfigError(StableTrackerError):
    """Invalid configuration value or file."""


class DataError(StableTrackerError):
    """Malformed input data file (e.g. a recorded target path)."""


class NonFiniteError(StableTrackerError):
    """NaN or Inf detected where finite values are required."""
