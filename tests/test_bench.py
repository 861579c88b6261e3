"""Benchmark helpers: FLOP counts against hand-computed numbers, and a tiny training benchmark
that reports every phase (the numbers themselves are not asserted: speed lives in benchmarks)."""

import dataclasses

import pytest

from stabletracker.algorithms.shac import preset
from stabletracker.bench import actor_flops_per_agent_step, network_flops_per_agent_step, run_training_benchmark


def test_flop_counts_by_hand():
    # 16 -> 512 -> 512 -> 512 -> 4: 2 * (8192 + 262144 + 262144 + 2048) = 1,069,056 forward,
    # x3 with the backward: the ~1.1 MFLOP per forward of a 3 x 512 MLP (docs/sources.md).
    assert actor_flops_per_agent_step((512, 512, 512)) == 3 * 1_069_056
    cfg = dataclasses.replace(preset("paper"), critic_hidden=(256, 256), critic_iterations=4)
    critic = 2 * (16 * 256 + 256 * 256 + 256)  # 16 -> 256 -> 256 -> 1, 4 regression passes
    # The target critic: one forward over every next observation, forward + input gradient on
    # the window's last step's (1 in 32 of the agent-steps).
    assert network_flops_per_agent_step(cfg) == 3 * 1_069_056 + critic * (1 + 2 / 32) + 4 * 3 * critic
    # The quick preset observes 18 numbers: actor 18 -> 256 -> 256 -> 4 = 2 * (4608 + 65536 + 1024)
    # = 142,336 forward; critic 18 -> 128 -> 128 -> 1 = 2 * (2304 + 16384 + 128) = 37,632; 1 pass.
    quick = preset("quick")
    assert network_flops_per_agent_step(quick) == 3 * 142_336 + 37_632 * (1 + 2 / 32) + 3 * 37_632
    no_critic = dataclasses.replace(preset("tiny"), use_critic=False)
    assert network_flops_per_agent_step(no_critic) == actor_flops_per_agent_step(no_critic.actor_hidden)


def test_training_benchmark_reports_each_phase(capsys):
    (row,) = run_training_benchmark(presets=("tiny",), windows=1)
    for key in ("agent_steps_per_s", "actor_bound", "network_bound", "window_s", "rollout_s", "backward_s",
                "critic_s", "actor_alone_s"):  # fmt: skip
        assert row[key] > 0, key
    assert row["network_bound"] < row["actor_bound"]
    # The derived numbers follow from the measured window time and the FLOP counts: agent-steps/s
    # = steps per window (8 x 4 agents) / window time; the two bounds stand in the FLOP ratio.
    tiny = preset("tiny")
    assert row["agent_steps_per_s"] * row["window_s"] == pytest.approx(tiny.steps_per_window, rel=1e-9)
    flop_ratio = network_flops_per_agent_step(tiny) / actor_flops_per_agent_step(tiny.actor_hidden, tiny.task.obs_dim)
    assert row["actor_bound"] / row["network_bound"] == pytest.approx(flop_ratio, rel=1e-9)
    out = capsys.readouterr().out
    assert "tiny:" in out and "critic regression" in out and "the actor alone" in out



def test_a_recurrent_actors_flops_count_its_gru_cell_by_hand() -> None:
    from stabletracker.bench import actor_flops_per_agent_step

    # GRU of 3 units on 2 inputs: 3 gates x 3 x (2 + 3) multiply-adds = 45, 90 FLOPs; the MLP
    # (2 + 3) -> 8 -> 1: 2 (5 x 8 + 8 x 1) = 96; forward + backward = 3 x (96 + 90).
    assert actor_flops_per_agent_step((8,), 2, 1, memory_dim=3) == 3 * (96 + 90)
    assert actor_flops_per_agent_step((8,), 2, 1) == 3 * 2 * (2 * 8 + 8 * 1)
