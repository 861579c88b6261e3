"""DDP arithmetic on 2 gloo ranks on 127.0.0.1: the all-reduced gradient is the AVERAGE of the
ranks' gradients, i.e. (equal local batch sizes, mean losses) the gradient of one process on the
union of both ranks' data; and broadcast_parameters overwrites rank 1's different initial
parameters and buffers with rank 0's. The union gradient is computed here in one process.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

BATCH = 5  # samples per rank


def _model(seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 2))
    net.register_buffer("stat", torch.full((3,), float(seed) + 0.5))  # a buffer, like the normaliser's
    return net.double()


def _data(rank: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(100 + rank)
    x = torch.randn(BATCH, 3, generator=g, dtype=torch.float64)
    return x, torch.randn(BATCH, 2, generator=g, dtype=torch.float64)


def _loss(net: torch.nn.Module, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (net(x) - y).pow(2).mean()


def _grads(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.grad.detach().clone() for p in net.parameters()]


def _worker(rank: int, world: int, port: int, out_dir: str) -> None:
    os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    try:
        torch.set_num_threads(1)
        from stabletracker.algorithms.common import distributed as ddp

        # Different initial parameters on each rank; rank 0's win.
        net = _model(seed=rank)
        ddp.broadcast_parameters(net)
        params = [p.detach().clone() for p in net.parameters()]
        stat = net.stat.clone()
        # Each rank its own data; then the averaged gradient.
        x, y = _data(rank)
        _loss(net, x, y).backward()
        local = _grads(net)
        ddp.average_gradients(net.parameters())
        torch.save({"params": params, "stat": stat, "local": local, "averaged": _grads(net),
                    "world": ddp.world_size(), "rank": ddp.rank()}, Path(out_dir) / f"rank{rank}.pt")  # fmt: skip
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_gradients_are_averaged_over_ranks_and_rank0_parameters_broadcast(tmp_path: Path) -> None:
    # fork: the children need no fresh interpreter (importing torch twice costs seconds on 2 cores)
    mp.start_processes(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True, start_method="fork")
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert (r0["rank"], r1["rank"], r0["world"], r1["world"]) == (0, 1, 2, 2)
    # Broadcast: both ranks hold rank 0's initial parameters and buffers (rank 1 started elsewhere).
    ref = _model(seed=0)
    other = _model(seed=1)
    for p0, p1, want, theirs in zip(r0["params"], r1["params"], ref.parameters(), other.parameters(), strict=True):
        assert torch.equal(p0, want.detach()) and torch.equal(p1, want.detach())
        assert not torch.equal(theirs.detach(), want.detach())  # they really were different
    assert torch.equal(r0["stat"], ref.stat) and torch.equal(r1["stat"], ref.stat)
    # Average: one process on the union of both ranks' data (mean over 2 x BATCH samples).
    x0, y0 = _data(0)
    x1, y1 = _data(1)
    _loss(ref, torch.cat((x0, x1)), torch.cat((y0, y1))).backward()
    union = _grads(ref)
    for g0, g1, l0, l1, want in zip(r0["averaged"], r1["averaged"], r0["local"], r1["local"], union, strict=True):
        assert torch.allclose(g0, want, rtol=1e-12, atol=1e-14) and torch.equal(g0, g1)
        assert torch.allclose((l0 + l1) / 2, want, rtol=1e-12, atol=1e-14)  # the local ones differ
        assert not torch.allclose(l0, l1)
