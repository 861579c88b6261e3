"""User-facing errors.

Anything a user can cause (bad argument, malformed file, invalid parameter) raises a
:class:`StableTrackerError` with a one-line message naming the problem. The CLI prints it as
``error: <message>`` and exits with code 2; it never shows a traceback for these.
"""


class StableTrackerError(Exception):
    """A user mistake: the message is one line, names the problem, and is shown as is."""


class ConfigError(StableTrackerError):
    """Invalid configuration value or file."""


class DataError(StableTrackerError):
    """Malformed input data file (e.g. a recorded target path)."""


class NonFiniteError(StableTrackerError):
    """NaN or Inf detected where finite values are required."""
