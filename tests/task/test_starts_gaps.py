"""The task's start and target draws (task/starts.py) where the task group's tests did not reach
(found by mutation testing, docs/testing.md): the agile scenes of the training targets, the
draws' dtype in a float64 task, and the spread of the target tables' seeds."""

from __future__ import annotations

import dataclasses

import torch

from stabletracker.targets.agile import random_agile_paths
from stabletracker.targets.random_paths import random_closed_splines
from stabletracker.task import TaskConfig, starts

CPU = torch.device("cpu")


def test_the_agile_scenes_come_last_and_the_loops_keep_their_stream() -> None:
    """A quarter of 8 scenes agile: scenes 0-5 are the loops a task without agile scenes draws,
    6-7 the agile generator's paths drawn after the loops, on the loops' grid step."""
    # Off the defaults: the agile paths take the agile settings and the loops' grid step.
    paths = dataclasses.replace(TaskConfig().paths, dt_s=0.04)
    plain_cfg = TaskConfig(num_scenes=8, agents_per_scene=1, paths=paths)
    cfg = dataclasses.replace(plain_cfg, agile_fraction=0.25, agile=dataclasses.replace(TaskConfig().agile,
                                                                                        speed_max_mps=8.0))  # fmt: skip
    plain = starts.training_targets(plain_cfg, torch.Generator().manual_seed(5), CPU, torch.float32)
    mixed = starts.training_targets(cfg, torch.Generator().manual_seed(5), CPU, torch.float64)
    assert mixed.pos_w.dtype == torch.float64 and mixed.pos_w.shape[0] == 8
    for s in range(6):
        n = int(plain.n_samples[s])
        assert int(mixed.n_samples[s]) == n
        assert torch.equal(mixed.pos_w[s, :n], plain.pos_w[s, :n].double())
    seed = int(torch.randint(0, 2**62, (1,), generator=torch.Generator().manual_seed(5)).item())
    cpu_gen = torch.Generator().manual_seed(seed)
    random_closed_splines(8, cpu_gen, cfg.paths)  # the loops' draw comes first
    agile = random_agile_paths(2, cpu_gen, dataclasses.replace(cfg.agile, dt_s=cfg.paths.dt_s))
    assert mixed.dt_s == plain.dt_s == agile.dt_s == 0.04
    for s in range(2):
        n = int(agile.n_samples[s])
        assert int(mixed.n_samples[6 + s]) == n
        assert torch.equal(mixed.pos_w[6 + s, :n], agile.pos_w[s, :n].double())


def test_each_target_table_is_seeded_over_62_bits(monkeypatch) -> None:
    """Each re-draw seeds its paths from the task's generator over [0, 2^62): 200 draws, 200 seeds,
    reaching far above 2^40 (a narrow range would repeat whole tables of paths)."""
    seeds = []

    class _Table:
        def to(self, device, dtype):
            return self

    def record(num_scenes, generator, cfg):
        seeds.append(generator.initial_seed())
        return _Table()

    monkeypatch.setattr(starts, "random_closed_splines", record)
    cfg = TaskConfig(num_scenes=1, agents_per_scene=1)
    gen = torch.Generator().manual_seed(0)
    for _ in range(200):
        starts.training_targets(cfg, gen, CPU, torch.float64)
    assert len(set(seeds)) == 200 and max(seeds) > 2**40 and max(seeds) < 2**62


def test_a_float64_task_draws_its_starts_and_distances_in_float64() -> None:
    cfg = TaskConfig(num_scenes=4, agents_per_scene=8, start_tilt_max_deg=20.0, distance_range_m=(1.0, 6.0),
                     distance_changes_per_s=20.0)  # fmt: skip
    start = starts.random_start(cfg, torch.Generator().manual_seed(1), torch.float64)
    assert len(start) == 6 and all(x.dtype == torch.float64 for x in start)
    drawn = starts.random_distance(cfg, torch.Generator().manual_seed(1), torch.float64)
    assert drawn.dtype == torch.float64
    assert (drawn.float().double() != drawn).all()  # drawn in float64, not rounded from float32
    before = torch.full((32,), 3.0, dtype=torch.float64)
    after = starts.changed_distance(cfg, torch.Generator().manual_seed(2), before)
    changed = after != before
    assert changed.any() and (after[changed].float().double() != after[changed]).all()
