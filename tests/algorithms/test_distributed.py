"""DDP on CPU: 2 gloo processes, each with its own agents; parameters identical after updates."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def _worker(rank: int, world: int, init_file: str, out_dir: str, memory_dim: int = 0) -> None:
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        torch.set_num_threads(1)
        from stabletracker.algorithms.shac import SHAC, preset

        cfg = dataclasses.replace(preset("tiny"), total_steps=10**6, actor_memory_dim=memory_dim)
        algo = SHAC(cfg, seed=7)
        algo.window()
        algo.window()
        params = torch.cat(
            [p.detach().flatten() for p in algo.actor.parameters()]
            + [p.detach().flatten() for p in algo.critic.parameters()]
        )
        torch.save(
            {
                "params": params,
                "norm_mean": algo.actor.norm.mean.clone(),
                "pos": algo.state.quad.pos_w.detach().clone(),
                "steps": algo.global_steps,
                "memory": algo.memory.clone(),
            },
            Path(out_dir) / f"rank{rank}.pt",
        )
    finally:
        dist.destroy_process_group()


@pytest.mark.parametrize("memory_dim", [0, 4], ids=["mlp", "gru"])
def test_two_gloo_ranks_keep_identical_parameters(tmp_path: Path, memory_dim: int) -> None:
    init_file = tmp_path / "init"
    mp.spawn(_worker, args=(2, str(init_file), str(tmp_path), memory_dim), nprocs=2, join=True)
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert torch.equal(r0["params"], r1["params"])  # all-reduced gradients, same updates
    assert torch.equal(r0["norm_mean"], r1["norm_mean"])  # normaliser over the union of ranks
    assert not torch.equal(r0["pos"], r1["pos"])  # but each rank flew its own agents
    assert r0["steps"] == r1["steps"] == 2 * 2 * 32  # windows x ranks x (8 steps x 4 agents)
    if memory_dim:  # a recurrent actor's memory is of each rank's own agents
        assert r0["memory"].shape == (4, memory_dim) and not torch.equal(r0["memory"], r1["memory"])
