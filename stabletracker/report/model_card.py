"""The model card of a shipped policy: where it came from, its bar on the unseen shapes at every
distance, its training curve, and (when it came from a sweep) every seed's result.

:func:`ship_policy` is what ``stabletracker ship`` calls: it evaluates the policy on the ``bar``
suite, copies it with its training record into the shipped folder (new or empty; ``--force``
replaces an occupied one whole) and writes ``MODEL_CARD.md``.
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import yaml

from stabletracker.algorithms.common.checkpoint import load_checkpoint
from stabletracker.atomic import write_folder_atomic
from stabletracker.errors import StableTrackerError
from stabletracker.evaluation.bar import check_bar
from stabletracker.evaluation.output import aggregate, results_json
from stabletracker.evaluation.policies import load_policy
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.suites import suite_runs

# The policies shipped in the repository: folders under checkpoints/, in table order.
SHIPPED = ("shac_quick", "ppo_quick", "sac_quick")
CHECKPOINTS_DIR = Path(__file__).resolve().parents[2] / "checkpoints"


def shipped_policies() -> tuple[list[Path], list[str]]:
    """(the folders of :data:`SHIPPED` that hold a ``policy.pt``, the names of those that do not)."""
    found = [CHECKPOINTS_DIR / name for name in SHIPPED if (CHECKPOINTS_DIR / name / "policy.pt").is_file()]
    return found, [name for name in SHIPPED if CHECKPOINTS_DIR / name not in found]


def _selection_words(selection: dict) -> str:
    """The suites of a selection record in words (records before the recovery suite name one)."""
    suites = selection.get("suites", [selection.get("suite", "validation")])
    per = selection["best"].get("suites", {})
    parts = [
        name + (f" ({per[name]['runs']} runs, lost {100 * per[name]['lost_fraction']:.2f} %)" if name in per else "")
        for name in suites
    ]
    return " and ".join(parts) + " (held-out random loops, never 8/B/D)"


def _speed_table(runs: list[dict[str, Any]], distance_m: float) -> list[str]:
    at_d = [r for r in runs if abs(r["distance"] - distance_m) < 1e-9]
    lines = [
        "| speed m/s | mean abs e_H | mean abs e_V | mean abs e_d (m) | std e_H | std e_V | std e_d | lost |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v, g in aggregate(at_d)["per_speed"].items():
        m, s = g["mae"], g["std"]
        lines.append(
            f"| {float(v):g} | {m['e_H']:.3f} | {m['e_V']:.3f} | {m['e_d']:.3f} | {s['e_H']:.4f} | "
            f"{s['e_V']:.4f} | {s['e_d']:.4f} | {100 * g['lost_fraction']:.2f} % |"
        )
    return lines


def training_curve_lines(metrics_csv: Path) -> list[str]:
    """Training reward (mean of the logged values in each tenth of the run) and the test-mode
    reward on held-out random paths nearest to each tenth's end."""
    if not metrics_csv.is_file():
        return []
    train, test = [], []
    with open(metrics_csv, newline="") as f:
        for row in csv.DictReader(f):
            if row["tag"] == "reward/mean_per_step":
                train.append((int(row["step"]), float(row["value"])))
            elif row["tag"] == "eval/reward_per_step":
                test.append((int(row["step"]), float(row["value"])))
    if not train:
        return []
    last = train[-1][0]
    lines = ["", "## Training curve (reward per agent-step; `metrics.csv`)", "",
             "| agent-steps | training reward | test reward (held-out paths) |", "|---|---|---|"]  # fmt: skip
    for k in range(1, 11):
        lo, hi = last * (k - 1) / 10, last * k / 10
        chunk = [v for s, v in train if lo < s <= hi]
        near = [v for s, v in test if lo < s <= hi]
        if chunk:
            tail = f"{near[-1]:.4f}" if near else "-"
            lines.append(f"| {hi / 1e6:.1f} M | {sum(chunk) / len(chunk):.4f} | {tail} |")
    return lines


def model_card(name: str, policy_file: dict[str, Any], config: dict[str, Any], summary: dict[str, Any],
               runs: list[dict[str, Any]], bar: dict[str, Any], selection: dict | None = None,
               sweep: dict | None = None, shipped_dir: str = "", why: str | None = None,
               metrics_csv: Path | None = None, timed_alone: bool = True, notes: str | None = None) -> str:  # fmt: skip
    """MODEL_CARD.md text. ``why``: how this policy was chosen among the recipe's seeds (one line);
    ``notes``: markdown of the shipper's own measurements (e.g. every seed under other conditions),
    a section of its own;
    ``metrics_csv``: the training record of the curve (default ``shipped_dir/metrics.csv``);
    ``timed_alone`` False: the trainings shared the machine, so the card gives none of their wall
    times (they would not be speed figures)."""
    meta = policy_file.get("meta", {})
    task = config["task"]
    steps = meta.get("global_steps", summary.get("global_steps", "?"))
    rng = task.get("distance_range_m")
    lines = [
        f"# Model card: {name}",
        "",
        f"- algorithm: {policy_file['algo']}, actor "
        f"{'GRU ' + str(policy_file['memory_dim']) + ' units, then ' if policy_file.get('memory_dim') else ''}"
        f"{'x'.join(map(str, policy_file['hidden']))} ELU"
        f"{' + LayerNorm' if policy_file['layer_norm'] else ''}, "
        f"{'tanh-squashed' if policy_file.get('squash', 'tanh') == 'tanh' else 'clipped'} CTBR output",
        f"- produced by: `{meta.get('command', '?')}`",
        f"- seed: {meta.get('seed', '?')}, git commit: {meta.get('git_commit', '?')}",
        f"- agent-steps: {steps:,}" if isinstance(steps, int) else f"- agent-steps: {steps}",
        (f"- wall time: {meta.get('wall_time_s', summary.get('wall_time_s', 0)) / 60:.1f} min on "
         if timed_alone else "- wall time: not given (the training shared the machine with other work; the rate "
         "alone: `stabletracker bench --what training`); trained on ")
        + f"{meta.get('machine', '?')} ({meta.get('cpu', '?')}, {meta.get('threads', '?')} torch threads, "
        f"torch {meta.get('torch', '?')})",
        f"- observation: {16 + 2 * bool(task.get('obs_distance'))} numbers (attitude in the "
        f"{task.get('obs_attitude', 'world')} frame"
        f"{'; desired distance and range error appended' if task.get('obs_distance') else ''})",
        f"- airframe: {task.get('airframe', '?')}"
        + (f" (parameters in the policy file, sha256 {policy_file['airframe']['sha256'][:16]}...)"
           if policy_file.get("airframe") else " (name only: the file predates the airframe record)"),
        f"- training task: {task['num_scenes']} scenes x {task['agents_per_scene']} agents, random closed paths "
        f"(never the test shapes; {100 * task.get('paths', {}).get('mirror_fraction', 0.0):.0f} % of them "
        "mirrored, i.e. turning right), "
        f"re-drawn every {task['redraw_every_steps']} control steps, "
        + (f"d drawn per agent from {rng[0]:g}-{rng[1]:g} m (changing {task.get('distance_changes_per_s', 0):g} "
           "times per s on average)" if rng else f"d = {task['distance_m']} m"),
    ]
    trim = policy_file.get("trim")
    if trim:
        fade = trim.get("fade_mps")
        points = ", ".join(f"{s:+.3f} m at {d:g} m" for d, s in zip(trim["distance_m"], trim["shift_m"], strict=True))
        lines.append(
            f"- vertical trim (`stabletracker trim`, on held-out slow loops, never 8/B/D): the observed target "
            f"is lowered by {points}"
            + (f", whole up to {fade[0]:g} m/s of target speed and none from {fade[1]:g} m/s" if fade else "")
            + ("; range trim (`trim --range`): the observed desired distance is moved by "
               + ", ".join(f"{r:+.3f} m at {d:g} m" for d, r in zip(trim["distance_m"], trim["range_m"], strict=True))
               if trim.get("range_m") else "")
            + (f"; {summary['trim_wall_time_s']:.1f} s, so the recipe took {summary['recipe_wall_time_s']:.0f} s"
               if "recipe_wall_time_s" in summary and timed_alone else "")
            + " (`trim.json`)"
        )
    if why:
        lines.append(f"- why this policy: {why}")
    if selection is not None:
        lines.append(
            f"- policy: snapshot `{selection['best']['snapshot']}` of the run, chosen by `stabletracker select` "
            f"on {_selection_words(selection)}: {selection['criterion']}; its lost fraction there "
            f"{100 * selection['best']['lost_fraction']:.2f} % (all snapshots: `selection.json`)"
        )
    distances = sorted({float(r["distance"]) for r in runs})
    for d in distances:
        lines += ["", f"## Unseen shapes 8, B, D at d = {d:g} m, 4 perspectives, 30 s (deterministic, seed 0)", ""]
        lines += _speed_table(runs, d)
    lines += training_curve_lines(metrics_csv or Path(shipped_dir) / "metrics.csv")
    lines += ["", f"## Acceptance bar: {'PASS' if bar['pass'] else 'NOT MET'}", ""]
    for check, c in bar["checks"].items():
        lines.append(f"- [{'x' if c['pass'] else ' '}] {check}: {c['value']:.4f} (limit {c['limit']})")
    if sweep is not None:
        lines += ["", "## Every seed of the recipe (`sweep.json`; final policies, none chosen)", ""]
        lines += sweep_table(sweep, timed_alone).splitlines()[2:]
    if notes:
        lines += ["", "## Notes (given to `ship --notes`)", "", notes.strip()]
    lines += [
        "",
        "Per-run numbers: `bar_eval.json`. Re-check: "
        f"`stabletracker eval --policy {shipped_dir}/policy.pt --suite bar --bar`.",
        "",
    ]
    return "\n".join(lines)


def check_ship_folder(out: Path, force: bool, sources: tuple[Path, ...] = ()) -> None:
    """``out`` may be shipped to: empty or absent, or, with ``force``, any folder that holds none of
    ``sources`` (the run, the policy, the sweep record), since it is replaced whole."""
    if out.exists() and not out.is_dir():
        raise StableTrackerError(f"--out {out} exists and is not a folder")
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if held and not force:
        listed = ", ".join(held[:3]) + (f" and {len(held) - 3} more" if len(held) > 3 else "")
        raise StableTrackerError(f"--out {out} is not empty ({listed}); pass --force to replace the folder "
                                 "whole")  # fmt: skip
    for source in sources:
        if source.resolve().is_relative_to(out.resolve()):
            raise StableTrackerError(f"--out {out} holds {source}, which is being shipped; --force would delete it: "
                                     "ship to another folder")  # fmt: skip


def ship_policy(run: Path, out: Path, policy_path: Path | None = None, duration_s: float = 30.0,
                sweep_json: Path | None = None, why: str | None = None,
                force: bool = False, timed_alone: bool = True, notes: str | None = None,
                ) -> tuple[dict[str, Any], str]:  # fmt: skip
    """Evaluate ``policy_path`` (default ``run/policy.pt``) on the ``bar`` suite, copy it and the
    run's record to ``out`` and write the model card (``why``: how the policy was chosen, a line
    of the card); returns (bar, card text). An ``out`` that holds anything is refused unless
    ``force``, which replaces it whole: the new folder is written beside it and swapped in
    (:func:`~stabletracker.atomic.write_folder_atomic`), so no file of an earlier shipment stays
    and a crash never leaves a half-written one."""
    policy_path = policy_path or run / "policy.pt"
    check_ship_folder(out, force, (run, policy_path) + ((sweep_json,) if sweep_json else ()))  # before the bar
    data = load_checkpoint(policy_path, expect_kind="policy")
    selection = None  # a policy chosen by `stabletracker select` carries its record
    if policy_path.name == "best_policy.pt" and (policy_path.parent / "selection.json").is_file():
        selection = json.loads((policy_path.parent / "selection.json").read_text())
    summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").is_file() else {}
    config = yaml.safe_load((run / "config.yaml").read_text())
    sweep = json.loads(sweep_json.read_text()) if sweep_json is not None else None
    specs = suite_runs("bar", duration_s=duration_s)
    print(f"evaluating {policy_path} on the bar suite ({len(specs)} runs of {duration_s:g} s: 8/B/D at "
          "1.5, 3 and 4.5 m)...", file=sys.stderr)  # fmt: skip
    runs = evaluate(load_policy(str(policy_path)), specs, seed=0).summary()
    bar = check_bar(runs, centring=True)
    record = {"policy": str(out / "policy.pt"), "runs": runs, "bar": bar}
    bar_eval = results_json(record, indent=1)  # a non-finite figure fails before anything is written
    # The card names the folder by its final name (its files are written at a temporary one) and
    # draws the curve from the run's metrics.csv, the one copied.
    card = model_card(out.name, data, config, summary, runs, bar, selection, sweep, str(out), why,
                      run / "metrics.csv", timed_alone, notes)  # fmt: skip

    def write(folder: Path) -> None:
        shutil.copyfile(policy_path, folder / "policy.pt")
        # The training record travels with the policy: `stabletracker report` draws its curves.
        # trim.json describes the run's own policy.pt only (a chosen snapshot is not trimmed).
        own = policy_path.resolve() == (run / "policy.pt").resolve()
        for name in ("metrics.csv", "config.yaml") + (("trim.json",) if own and "trim" in data else ()):
            if (run / name).is_file():
                shutil.copyfile(run / name, folder / name)
        if selection is not None:
            (folder / "selection.json").write_text(json.dumps(selection, indent=1))
        if sweep is not None:
            (folder / "sweep.json").write_text(json.dumps(sweep, indent=1))
        (folder / "bar_eval.json").write_text(bar_eval)
        (folder / "MODEL_CARD.md").write_text(card)

    write_folder_atomic(out, write)
    return bar, card


# The columns of the per-seed table: (header, check name, format).
TABLE_COLUMNS = (
    ("slow e_H", "slow (<=1.5 m/s) mean |e_H|", "{:.3f}"),
    ("slow e_V", "slow (<=1.5 m/s) mean |e_V|", "{:.3f}"),
    ("all e_H", "all speeds mean |e_H|", "{:.3f}"),
    ("all e_V", "all speeds mean |e_V|", "{:.3f}"),
    ("all e_d m", "all speeds mean |e_d| (m)", "{:.2f}"),
    ("lost <=2", "max lost fraction at <=2.0 m/s", "{:.1%}"),
    ("lost 3.0", "mean lost fraction at 3.0 m/s", "{:.2%}"),
    ("1.5 m: e_d / e_H / e_V / lost", "d 1.5 m: ", None),
    ("4.5 m: e_d / e_H / e_V / lost", "d 4.5 m: ", None),
)


def _cell(checks: dict[str, Any], name: str, fmt: str | None) -> str:
    if fmt is None:  # the four checks at another distance in one cell
        parts = [("slow (<=1.5 m/s) mean |e_d| (m)", "{:.2f}"), ("slow (<=1.5 m/s) mean |e_H|", "{:.3f}"),
                 ("slow (<=1.5 m/s) mean |e_V|", "{:.3f}"), ("max lost fraction at <=2.0 m/s", "{:.1%}")]  # fmt: skip
        return " / ".join(_cell(checks, name + p, f) for p, f in parts)
    c = checks.get(name)
    if c is None:
        return "-"
    return fmt.format(c["value"]) + ("" if c["pass"] else " x")


def sweep_table(doc: dict[str, Any], timed_alone: bool = True) -> str:
    """Markdown: one row per trial with the bar's figures (x marks a failed check) and pass/fail;
    ``timed_alone`` False (the trials shared the machine): no wall times."""
    heads = [h for h, _, _ in TABLE_COLUMNS]
    wall = ("Median wall time of the recipe (training, and the vertical trim where the recipe trims) "
            f"{doc['median_wall_time_s']:.0f} s." if timed_alone else
            "Wall times not given: the trials shared the machine with other work.")  # fmt: skip
    lines = [
        f"# Sweep: preset {doc['preset']}, {len(doc['trials'])} trials, {doc['passed']} pass the bar",
        "",
        f"Command: `{doc['command']}`; overrides {doc['overrides'] or 'none'}; engine {doc['engine']}, "
        f"{doc['jobs']} job(s) x {doc['threads']} thread(s). {wall} Bar: `stabletracker.evaluation.bar` on "
        "the `bar` suite (8/B/D, never used for choices), with the centring check slow |e_V| <= 0.05 at 3 m.",
        "",
        "| trial | " + ("wall s | " if timed_alone else "") + " | ".join(heads)
        + " | centred e_V | first passing snapshot | bar |",
        "|---|" + ("---|" if timed_alone else "") + "---|" * len(heads) + "---|---|---|",
    ]
    for r in doc["trials"]:
        checks = r["checks"]
        cells = [_cell(checks, name, fmt) for _, name, fmt in TABLE_COLUMNS]
        centred = _cell(checks, "centred: slow (<=1.5 m/s) mean |e_V|", "{:.3f}")
        first = r.get("first_pass")
        snap = "-" if "snapshots" not in r else (
            "none" if first is None else f"{first['agent_steps'] / 1e6:.2f} M"
            + (f", {first['wall_time_s']:.0f} s" if timed_alone else ""))
        name = Path(r["run"]).name
        lines.append(f"| {name} | " + (f"{r['wall_time_s']:.0f} | " if timed_alone else "") + " | ".join(cells) +
                     f" | {centred} | {snap} | {'PASS' if r['pass'] else 'FAIL'} |")  # fmt: skip
    return "\n".join(lines) + "\n"
