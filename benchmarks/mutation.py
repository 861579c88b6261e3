"""Mutation testing of the core modules with mutmut, one group of modules at a time (``make mutation``).

mutmut takes its configuration from ``pyproject.toml`` in the working directory and runs, for each
mutant, the selected tests that cover the mutated function. One selection for every module lets a
slow test of another layer run for every survivor (a trainer test for each surviving task
mutant): the whole run then takes hours on 2 cores. So each group below gets its own copy of the
repository under ``build/mutation/<group>`` with a ``[tool.mutmut]`` section that mutates the
group's modules and selects the group's matching test files only; the groups run one after the
other, and ``benchmarks/mutation_score.py build/mutation`` prints the score per module.

Usage: python benchmarks/mutation.py [GROUP ...] [--children 2]   (default: every group)
A survivor's diff: cd build/mutation/GROUP && ../../../.venv/bin/mutmut show NAME
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "build" / "mutation"

# Left out of every selection (docs/testing.md): the compiled-vs-eager test runs the same mutated
# source both ways, so it cannot tell a mutant apart; the CLI end-to-end run (22 s) would be
# re-run for every surviving trainer mutant; the plain halfway resume (3.7 s) is a subset of
# test_resume_wiring.py's (which also crosses target re-draws and truncations).
DESELECT = [
    "--deselect=tests/dynamics/test_quadrotor_physics.py::test_compiled_substep_forward_and_backward_equal_eager",
    "--deselect=tests/algorithms/test_shac.py::test_cli_tiny_preset_end_to_end",
    "--deselect=tests/algorithms/test_shac.py::test_resume_halfway_ends_with_the_same_parameters",
]

# group -> (modules to mutate, matching test files)
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    "dynamics": (
        ["stabletracker/dynamics/quadrotor.py", "stabletracker/dynamics/rotations.py"],
        ["tests/dynamics"],
    ),
    # The compile warm-up: when a child starts and what it runs (with stand-ins; the real builds
    # run only in a slow test).
    "warmup": (["stabletracker/dynamics/warmup.py"], ["tests/dynamics/test_warmup.py"]),
    "task": (
        ["stabletracker/task/reward.py", "stabletracker/task/tracking.py", "stabletracker/task/starts.py",
         "stabletracker/task/observation.py", "stabletracker/task/config.py", "stabletracker/task/camera.py"],
        ["tests/task"],
    ),
    "shac": (
        ["stabletracker/algorithms/shac/trainer.py", "stabletracker/algorithms/shac/returns.py",
         "stabletracker/algorithms/shac/window_start.py"],
        [
            "tests/algorithms/test_shac.py",
            "tests/algorithms/test_shac_wiring.py",
            "tests/algorithms/test_shac_bookkeeping.py",
            "tests/algorithms/test_shac_critic_update.py",
            "tests/algorithms/test_resume_wiring.py",
            "tests/algorithms/test_terminal_value.py",
            "tests/algorithms/test_window_start.py",
            "tests/algorithms/test_privileged_critic.py",
            "tests/algorithms/test_recurrent_actor.py",
        ],
    ),
    "evaluation": (
        ["stabletracker/evaluation/metrics.py", "stabletracker/evaluation/bar.py", "stabletracker/targets/csv_path.py"],
        [
            "tests/evaluation/test_metrics.py",
            "tests/evaluation/test_distance.py",
            "tests/evaluation/test_bar.py",
            "tests/targets/test_csv_path.py",
        ],
    ),
    "deploy": (
        ["stabletracker/deploy/policy.py", "stabletracker/deploy/node.py", "stabletracker/deploy/log.py",
         "stabletracker/deploy/frames.py", "stabletracker/deploy/thrust.py"],
        ["tests/deploy"],
    ),
    # The groups below cover the rest of the package (issue 23, item 5). Their test selections
    # are the files that import the group's modules, minus the slow CLI and training runs.
    "sensing": (
        ["stabletracker/task/sensing.py", "stabletracker/task/estimator.py", "stabletracker/task/perception.py",
         "stabletracker/task/noise.py"],
        ["tests/task/test_sensing.py", "tests/task/test_estimator.py", "tests/task/test_sensor_draw.py",
         "tests/task/test_task_perception.py", "tests/task/test_noise.py", "tests/evaluation/test_perception_eval.py",
         "tests/task/test_sensing_gaps.py", "tests/task/test_sensing_gaps_estimator.py",
         "tests/task/test_sensing_gaps_perception.py", "tests/task/test_sensing_gaps_noise.py"],
    ),
    "perturb": (
        ["stabletracker/evaluation/perturb.py", "stabletracker/task/randomisation.py", "stabletracker/task/wind.py"],
        ["tests/evaluation/test_perturb.py", "tests/task/test_randomisation.py", "tests/task/test_sensor_draw.py",
         "tests/dynamics/test_agent_plant.py", "tests/dynamics/test_plant_wind.py", "tests/test_value_bounds.py",
         "tests/evaluation/test_perturb_gaps.py", "tests/task/test_perturb_gaps_randomisation.py",
         "tests/task/test_perturb_gaps_wind.py"],
    ),
    # The trim's calibration is its own group: its tests fly the policy (4.5 and 10.8 s), and in
    # one group with the networks every surviving network mutant re-ran them.
    "policy": (
        ["stabletracker/algorithms/common/networks.py", "stabletracker/algorithms/common/policy.py",
         "stabletracker/task/history.py"],
        ["tests/algorithms/test_policy_files.py", "tests/algorithms/test_trim_actor.py", "tests/task/test_history.py",
         "tests/deploy/test_policy_memory.py", "tests/deploy/test_policy_inputs.py", "tests/test_export.py",
         "tests/algorithms/test_policyfile_gaps.py", "tests/algorithms/test_networks_gaps.py",
         "tests/algorithms/test_networks_gaps_trim.py", "tests/task/test_networks_gaps_history.py",
         "tests/algorithms/test_recurrent_actor.py", "tests/deploy/test_policy_recurrent.py",
         "tests/algorithms/test_networks_gaps_recurrent.py"],
    ),
    "trim": (["stabletracker/evaluation/trim.py"],
             ["tests/evaluation/test_trim.py", "tests/evaluation/test_trim_gaps_print.py",
              "tests/evaluation/test_trim_gaps_measure.py"]),
    "runs": (
        ["stabletracker/sweep.py", "stabletracker/algorithms/run_folder.py", "stabletracker/algorithms/session.py",
         "stabletracker/algorithms/common/checkpoint.py"],
        ["tests/test_sweep.py", "tests/algorithms/test_run_folder.py", "tests/algorithms/test_run_folder_safety.py",
         "tests/algorithms/test_ctrl_c.py", "tests/test_atomic.py", "tests/test_sweep_gaps.py",
         "tests/test_sweep_gaps_trial.py", "tests/test_sweep_gaps_ray.py", "tests/algorithms/test_runs_gaps_folder.py",
         "tests/algorithms/test_runs_gaps_session.py", "tests/algorithms/test_runs_gaps_checkpoint.py"],
    ),
    # The evaluation loop, and the planner in two parts: in one group (3,574 mutants) every
    # surviving numeric mutant re-flew the planner's line runs. The numeric modules are judged by
    # their unit tests alone (closed forms, finite differences, Wolfe conditions); what only a
    # flight would catch counts as surviving there, and the planner's policy keeps the flights.
    "rollout": (
        ["stabletracker/evaluation/rollout.py"],
        ["tests/evaluation/test_rollout.py", "tests/evaluation/test_robust.py",
         "tests/evaluation/test_rollout_gaps.py", "tests/evaluation/test_rollout_gaps_world.py"],
    ),
    "planner": (
        ["stabletracker/baselines/planner/cost.py", "stabletracker/baselines/planner/minco.py",
         "stabletracker/baselines/planner/optimizer.py", "stabletracker/baselines/planner/prediction.py"],
        ["tests/baselines/test_planner.py", "tests/baselines/test_planner_gaps_numeric.py",
         "tests/baselines/test_planner_gaps_linesearch.py", "tests/baselines/test_planner_gaps_lbfgs.py",
         "--deselect=tests/baselines/test_planner.py::test_keeps_a_constant_velocity_target_inside_the_band",
         "--deselect=tests/baselines/test_planner.py::test_flies_at_the_planned_height_above_the_target"],
    ),
    "planner-policy": (
        ["stabletracker/baselines/planner/policy.py"],
        ["tests/baselines/test_planner.py", "tests/baselines/test_follower.py",
         "tests/baselines/test_planner_gaps_policy.py"],
    ),
}


def _toml_list(items: list[str]) -> str:
    return "[\n" + "".join(f'    "{x}",\n' for x in items) + "]"


def _group_pyproject(modules: list[str], tests: list[str]) -> str:
    """The repository's pyproject.toml with a ``[tool.mutmut]`` section for one group."""
    text = (ROOT / "pyproject.toml").read_text()
    text = re.sub(r"(?ms)^\[tool\.mutmut\].*?(?=^\[|\Z)", "", text)
    section = (
        "[tool.mutmut]\n"
        f"source_paths = {_toml_list(modules)}\n"
        f"pytest_add_cli_args_test_selection = {_toml_list(tests + DESELECT)}\n"
        'also_copy = ["stabletracker", "tests", "checkpoints", "requirements.lock"]\n'
    )
    return text.rstrip() + "\n\n" + section


def _copy_repo(dest: Path) -> None:
    """The tracked and untracked-but-not-ignored files of the repository (what a clone has)."""
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.split("\n")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file() and not rel.startswith(("build/", "mutants/")):
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def mutant_env(base: dict[str, str]) -> dict[str, str]:
    """The environment mutmut runs in: ``base`` with one intra-op thread per mutant (mutmut forks
    its test workers, and a child forked from a process whose OpenMP pool is running hangs: every
    such mutant would end as a false timeout), and the gap tests first in each mutant's run
    (benchmarks/mutation_order.py: mutmut stops at the first failing test, so a mutant a gap test
    kills does not wait for a flight's fixture)."""
    env = {**base, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "benchmarks"), base.get("PYTHONPATH")]))
    env["PYTEST_ADDOPTS"] = " ".join(filter(None, [base.get("PYTEST_ADDOPTS"), "-p mutation_order"]))
    return env


def run_group(name: str, children: int) -> float:
    """Run mutmut on one group in a fresh copy; returns the wall time in s."""
    modules, tests = GROUPS[name]
    work = OUT / name
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    _copy_repo(work)
    (work / "pyproject.toml").write_text(_group_pyproject(modules, tests))
    env = mutant_env(os.environ)
    mutmut = Path(sys.executable).with_name("mutmut")
    print(f"[{name}] mutating {', '.join(modules)}; tests: {', '.join(tests)}", flush=True)
    t0 = time.monotonic()
    with open(work / "mutmut.log", "w") as log:
        code = subprocess.run([str(mutmut), "run", "--max-children", str(children)], cwd=work, env=env,
                              stdout=log, stderr=subprocess.STDOUT).returncode  # fmt: skip
    wall = time.monotonic() - t0
    tail = (work / "mutmut.log").read_text(errors="replace").replace("\r", "\n").strip().splitlines()[-1:]
    print(f"[{name}] done in {wall / 60:.1f} min (exit {code}): {' '.join(tail)}", flush=True)
    if code != 0:
        raise SystemExit(f"error: mutmut failed on group {name}; see {work / 'mutmut.log'}")
    return wall


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("groups", nargs="*", default=list(GROUPS), help=f"any of {', '.join(GROUPS)}")
    ap.add_argument("--children", type=int, default=2, help="mutants tested at once (default 2: the cores)")
    args = ap.parse_args(argv)
    unknown = [g for g in args.groups if g not in GROUPS]
    if unknown:
        print(f"error: unknown group(s) {', '.join(unknown)}; choose from {', '.join(GROUPS)}", file=sys.stderr)
        return 2
    total = sum(run_group(g, args.children) for g in args.groups)
    print(f"all groups: {total / 60:.1f} min", flush=True)
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / "mutation_score.py"), str(OUT)]).returncode


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
