"""The figures' shared look: a fixed colour per policy and the metric labels, in a module of
their own so that the series figures (figures_series.py) need not import figures.py, which
lists them."""

from __future__ import annotations

BASE_COLORS = {"shac": "tab:blue", "ppo": "tab:orange", "sac": "tab:green", "planner": "tab:red",
               "follower": "tab:purple"}  # fmt: skip
EXTRA_COLORS = ("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
METRIC_LABEL = {"e_H": "$e_H$", "e_V": "$e_V$", "e_d": "$e_d$ [m]"}


def color_of(label: str, index: int = 0) -> str:
    """A fixed colour per known policy/algorithm name (by prefix), others cycle."""
    low = label.lower()
    for name, color in BASE_COLORS.items():
        if low.startswith(name):
            return color
    return EXTRA_COLORS[index % len(EXTRA_COLORS)]
