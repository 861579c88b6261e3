"""Drone-like target manoeuvres (targets/agile.py): within their limits, closed, reproducible, held out."""

import numpy as np
import torch

from stabletracker.evaluation.spec import RunSpec, build_target
from stabletracker.targets.agile import AgileConfig, agile_paths, heldout_agile_path, random_agile_paths


def test_paths_keep_their_acceleration_and_jerk_limits_and_close_smoothly() -> None:
    cfg = AgileConfig()
    path = agile_paths(3, 4, cfg, dtype=torch.float64)
    acc = path.acc_w.numpy()
    assert np.linalg.norm(acc, axis=-1).max() <= cfg.acc_max_mps2[1] + 1e-9
    # Jerk: consecutive accelerations differ by at most jerk_max dt (the retrace reverses time, same bound).
    jerk = np.linalg.norm(np.diff(acc, axis=1), axis=-1) / cfg.dt_s
    assert jerk.max() <= cfg.jerk_max_mps3 + 1e-6
    speed = np.linalg.norm(path.vel_w.numpy()[..., :2], axis=-1)
    assert speed.max() <= cfg.speed_max_mps + 1e-9 and speed.max() > 3.0
    z = path.pos_w.numpy()[..., 2]
    assert z.min() > cfg.height_m[0] - 0.5 and z.max() < cfg.height_m[1] + 0.5
    # Periodic: the first and the wrapped-around sample agree (the retrace ends where it began).
    t = torch.tensor([0.0, path.duration_s[0].item()], dtype=torch.float64).expand(4, 2)
    for k in range(2):
        st = path.state(t[:, k])
        assert torch.allclose(st.pos_w, path.pos_w[:, 0], atol=1e-9)
    # Stops: somewhere the target stands still.
    assert (speed < 0.05).mean() > 0.02


def test_the_same_seed_gives_the_same_path_and_training_never_draws_a_heldout_one() -> None:
    a, b = heldout_agile_path(2, 4.0), heldout_agile_path(2, 4.0)
    assert torch.equal(a.pos_w, b.pos_w) and a.names == ("agile2",)
    train = random_agile_paths(3, torch.Generator().manual_seed(0))
    assert all(n.startswith("agile_train") for n in train.names)
    assert not any(torch.allclose(train.pos_w[i, : a.pos_w.shape[1]], a.pos_w[0]) for i in range(3))
    assert torch.equal(build_target(RunSpec("agile2", 4.0)).pos_w, a.pos_w)
