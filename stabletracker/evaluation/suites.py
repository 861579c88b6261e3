"""Named evaluation suites: the paper's grid, a quick subset, the two scenario tests, and a
validation suite of held-out random loops (for model selection without the test shapes), and a
recovery suite on the same loops from banked starts.

Each suite is a list of :class:`RunSpec` of one duration, so that it runs as one batch (one agent
per run). The paper's grid follows its Experiments section
(Table "Experimental Configuration"; docs/sources.md): trajectories D, B, 8
x speeds 0.5 ... 3.0 m/s x start perspectives 0/90/180/270 deg x distances 1.5/3.0/4.5 m, 30 s.
"""

from __future__ import annotations

import dataclasses

from stabletracker.errors import ConfigError
from stabletracker.evaluation.spec import RunSpec
from stabletracker.targets import accel_decel, maneuver_sequence

PAPER_TRAJECTORIES = ("D", "B", "8")
PAPER_SPEEDS_MPS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
PAPER_PERSPECTIVES_DEG = (0.0, 90.0, 180.0, 270.0)
PAPER_DISTANCES_M = (1.5, 3.0, 4.5)
PAPER_DURATION_S = 30.0


def _paper() -> list[RunSpec]:
    return [
        RunSpec(t, v, d, p, PAPER_DURATION_S)
        for t in PAPER_TRAJECTORIES
        for v in PAPER_SPEEDS_MPS
        for p in PAPER_PERSPECTIVES_DEG
        for d in PAPER_DISTANCES_M
    ]


def _quick() -> list[RunSpec]:
    # One run per question the report asks, 12 in all: every shape at a slow and the top speed
    # from the front (the error-curve figure), the other three perspectives on 8 at 1.5 m/s (the
    # perspective figure) and the two other distances there (distance robustness).
    front = [RunSpec(t, v, 3.0, 0.0, PAPER_DURATION_S) for t in PAPER_TRAJECTORIES for v in (1.5, 3.0)]
    persp = [RunSpec("8", 1.5, 3.0, p, PAPER_DURATION_S) for p in PAPER_PERSPECTIVES_DEG[1:]]
    dist = [RunSpec("8", 1.5, d, 0.0, PAPER_DURATION_S) for d in (1.5, 4.5)]
    return front + persp + dist + [RunSpec("D", 2.0, 3.0, 0.0, PAPER_DURATION_S)]


def _scenario_duration_s(name: str) -> float:
    target = accel_decel() if name == "accel" else maneuver_sequence()
    # Whole control steps inside the tabulated path (it clamps after its end).
    return float(target.duration_s[0])


def _accel() -> list[RunSpec]:
    # 0.5 -> 4.0 m/s within 0.2 m and back (the paper's test); from the front and from behind.
    dur = _scenario_duration_s("accel")
    return [RunSpec("accel", 0.5, 3.0, p, dur) for p in (0.0, 180.0)]


def _maneuver() -> list[RunSpec]:
    dur = _scenario_duration_s("maneuver")
    return [RunSpec("maneuver", 1.5, 3.0, p, dur) for p in (0.0, 180.0)]


VALIDATION_LOOPS = 16
VALIDATION_SPEEDS_MPS = (1.0, 2.0, 3.0, 4.0)


def _validation() -> list[RunSpec]:
    # Held-out random loops (never trained on, never the test shapes) for choosing models and
    # hyperparameters: 16 loops x 4 speeds x the 4 perspectives, d = 3 m, 30 s; 256 runs. The
    # speeds go to 4 m/s, beyond the test grid, so that the suite still separates policies that
    # all hold 3 m/s on these loops.
    return [
        RunSpec(f"val{k}", v, 3.0, p, PAPER_DURATION_S)
        for k in range(VALIDATION_LOOPS)
        for v in VALIDATION_SPEEDS_MPS
        for p in PAPER_PERSPECTIVES_DEG
    ]


RECOVERY_TILTS_DEG = (45.0, 75.0)
RECOVERY_DURATION_S = 10.0


def _recovery() -> list[RunSpec]:
    # Disturbance recovery, not in the paper: on the held-out validation loops, the drone starts
    # banked 45 or 75 deg (right side down) at 1 or 3 m/s, in front of and behind the target; 10 s
    # each, 128 runs. Scored like any suite: the lost fraction counts the time until the target
    # is back in view, and a drone that crashes or falls behind by 12 m loses the rest of the run.
    return [
        RunSpec(f"val{k}", v, 3.0, p, RECOVERY_DURATION_S, start_tilt_deg=tilt)
        for k in range(VALIDATION_LOOPS)
        for v in (1.0, 3.0)
        for p in (0.0, 180.0)
        for tilt in RECOVERY_TILTS_DEG
    ]


BAR_SPEEDS_MPS = PAPER_SPEEDS_MPS
BAR_OTHER_DISTANCES_M = (1.5, 4.5)
BAR_OTHER_SPEEDS_MPS = (0.5, 1.0, 1.5, 2.0)


def _bar_grid(trajectories: tuple[str, ...]) -> list[RunSpec]:
    # The bar's grid on the given loops: at d = 3 m every paper speed from the four perspectives;
    # at 1.5 and 4.5 m the speeds the bar's checks read, up to 2 m/s.
    at3 = [
        RunSpec(t, v, 3.0, p, PAPER_DURATION_S)
        for t in trajectories for v in BAR_SPEEDS_MPS for p in PAPER_PERSPECTIVES_DEG
    ]  # fmt: skip
    other = [
        RunSpec(t, v, d, p, PAPER_DURATION_S)
        for d in BAR_OTHER_DISTANCES_M for t in trajectories for v in BAR_OTHER_SPEEDS_MPS
        for p in PAPER_PERSPECTIVES_DEG
    ]  # fmt: skip
    return at3 + other


def _bar() -> list[RunSpec]:
    # The acceptance bar (evaluation/bar.py) on the unseen shapes 8, B, D: 72 runs at 3 m and 48
    # at each of 1.5 and 4.5 m; 168 runs of 30 s.
    return _bar_grid(PAPER_TRAJECTORIES)


VALIDATION_BAR_LOOPS = ("val0", "val5", "tight0", "tight1", "tight3", "tight5")


def _validation_bar() -> list[RunSpec]:
    # The bar's grid on held-out loops (never 8/B/D), so that recipes and snapshots can be judged
    # by the bar's own checks without the test shapes: two validation loops (corners between
    # straights, turning left), tight0 (left) and three mirrored tight loops (right), so that both
    # senses of turning count equally; 336 runs of 30 s.
    return _bar_grid(VALIDATION_BAR_LOOPS)


DISTANCE_STEP_SCHEDULE = ((10.0, 1.5), (20.0, 5.0))


def _distance_step() -> list[RunSpec]:
    # A change of the desired distance in flight (not in the paper): 3 m, then 1.5 m at 10 s and
    # 5 m at 20 s, on held-out validation loops at 1 and 2 m/s from the front and from behind
    # (never 8/B/D, so it can guide choices); 32 runs of 30 s. Response times: metrics.py.
    return [
        RunSpec(f"val{k}", v, 3.0, p, PAPER_DURATION_S, distance_schedule=DISTANCE_STEP_SCHEDULE)
        for k in range(0, VALIDATION_LOOPS, 2) for v in (1.0, 2.0) for p in (0.0, 180.0)
    ]  # fmt: skip


def _perception() -> list[RunSpec]:
    # The bar's d = 3 m grid on 8, B, D (72 runs of 30 s), run with the realistic camera sensor and
    # estimators by default (SUITE_SENSORS): how a policy fares on a detector's estimate.
    return [s for s in _bar() if s.distance_m == 3.0]


def _robust() -> list[RunSpec]:
    # The robustness bar's runs (evaluation/robust.py; each is flown under every condition there):
    # the bar's d = 3 m grid on 8, B, D, 72 runs of 30 s.
    return [s for s in _bar() if s.distance_m == 3.0]


def _robust_validation() -> list[RunSpec]:
    # The same grid on validation_bar's held-out loops turning both ways (never 8/B/D), for
    # choosing robust recipes: 144 runs of 30 s per condition.
    return [s for s in _validation_bar() if s.distance_m == 3.0]


AGILE_PATHS = 12
AGILE_SPEED_MPS = 4.0


def _agile() -> list[RunSpec]:
    # Held-out drone-like manoeuvres (targets/agile.py, their own seed, never trained on): stops,
    # reversals and sharp turns at 5-10 m/s^2, commanded speeds up to 4 m/s; 12 paths from the
    # front and from behind, d = 3 m, 30 s; 24 runs.
    return [RunSpec(f"agile{k}", AGILE_SPEED_MPS, 3.0, p, PAPER_DURATION_S)
            for k in range(AGILE_PATHS) for p in (0.0, 180.0)]  # fmt: skip


TRIM_LOOPS = ("val1", "val2", "val3", "val4")
TRIM_SPEEDS_MPS = (0.5, 1.0, 1.5)
TRIM_DISTANCES_M = (1.0, 2.0, 3.0, 4.5, 6.0)
TRIM_DURATION_S = 20.0


def trim_specs(distances_m: tuple[float, ...] = TRIM_DISTANCES_M) -> list[RunSpec]:
    """The runs the vertical trim is calibrated on (evaluation/trim.py) at ``distances_m``."""
    # Slow targets (the speeds of the bar's centring check) on four held-out loops that are in
    # neither validation_bar nor 8/B/D, from the front, across the trained range of d: 60 runs of
    # 20 s (about 5 s of CPU time), so that the trim adds little to the recipe's two minutes.
    return [
        RunSpec(loop, v, d, 0.0, TRIM_DURATION_S) for d in distances_m for loop in TRIM_LOOPS for v in TRIM_SPEEDS_MPS
    ]


SUITES = {
    "paper": _paper,
    "bar": _bar,
    "validation_bar": _validation_bar,
    "distance_step": _distance_step,
    "quick": _quick,
    "accel": _accel,
    "maneuver": _maneuver,
    "validation": _validation,
    "recovery": _recovery,
    "perception": _perception,
    "trim": trim_specs,
    "robust": _robust,
    "robust_validation": _robust_validation,
    "agile": _agile,
}
# Suites flown once per robustness condition (evaluation/robust.py) rather than once.
CONDITION_SUITES = ("robust", "robust_validation")

# The sensor a suite runs with unless the command names one (`eval --sensor`); every other suite: "ideal".
SUITE_SENSORS = {"perception": "realistic"}


def suite_sensor(name: str | None) -> str:
    """The default sensor spec of suite ``name`` (None: a custom grid) for `eval --sensor`."""
    return SUITE_SENSORS.get(name or "", "ideal")


def suite_specs(name: str) -> list[RunSpec]:
    """The runs of suite ``name`` (one of :data:`SUITES`)."""
    if name not in SUITES:
        raise ConfigError(f"unknown suite '{name}' (available: {', '.join(SUITES)})")
    return SUITES[name]()


def suite_runs(suite: str, max_runs: int | None = None, duration_s: float | None = None) -> list[RunSpec]:
    """The suite's runs, optionally cut to the first ``max_runs`` and to ``duration_s`` s (smoke
    tests; the defaults are the whole suite)."""
    specs = suite_specs(suite)
    if max_runs:
        specs = specs[:max_runs]
    if duration_s:
        specs = [dataclasses.replace(s, duration_s=duration_s) for s in specs]
    return specs
