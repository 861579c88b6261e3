"""SampledTrajectory: interpolation, wrap/clamp, batching, stack/select/shifted, dtypes."""

import numpy as np
import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.targets import SampledTrajectory, Target, TargetState


def _line(n: int, *, periodic: bool, slope: float, name: str, dt_s: float = 0.1):
    """x = slope * k at sample k (so x(t) = slope * t / dt), y = k^2, z = 1, curvature = k."""
    k = np.arange(n, dtype=np.float64)
    pos = np.column_stack([slope * k, k**2, np.ones(n)])
    vel = np.column_stack([np.full(n, slope / dt_s), 2 * k / dt_s, np.zeros(n)])
    acc = np.column_stack([np.zeros(n), np.full(n, 2 / dt_s**2), np.zeros(n)])
    return SampledTrajectory.from_arrays(pos, vel, acc, k, dt_s=dt_s, periodic=periodic, name=name)


def test_linear_interpolation_between_samples():
    tr = _line(5, periodic=False, slope=2.0, name="a")
    st = tr.state(torch.tensor([0.25]))  # u = 2.5: halfway between samples 2 and 3
    # x = 2 * 2.5 = 5; y linear between 4 and 9 = 6.5; curvature halfway 2 and 3 = 2.5
    assert torch.allclose(st.pos_w, torch.tensor([[5.0, 6.5, 1.0]]))
    assert torch.allclose(tr.curvature(torch.tensor([0.25])), torch.tensor([2.5]))
    assert isinstance(st, TargetState) and isinstance(tr, Target)


def test_non_periodic_clamps_before_start_and_after_end():
    tr = _line(5, periodic=False, slope=2.0, name="a")
    assert torch.allclose(tr.duration_s, torch.tensor([0.4]))  # (5 - 1) * 0.1
    late = tr.state(torch.tensor([7.0]))
    early = tr.state(torch.tensor([-3.0]))
    assert torch.allclose(late.pos_w, torch.tensor([[8.0, 16.0, 1.0]]))  # last sample k = 4
    assert torch.allclose(early.pos_w, torch.tensor([[0.0, 0.0, 1.0]]))


def test_periodic_wraps_seamlessly_to_sample_zero():
    tr = _line(5, periodic=True, slope=2.0, name="p")
    assert torch.allclose(tr.duration_s, torch.tensor([0.5]))  # 5 samples * 0.1 s
    # t = 0.45 s: u = 4.5, halfway between sample 4 (x=8) and sample 5 == sample 0 (x=0).
    assert torch.allclose(tr.state(torch.tensor([0.45])).pos_w[0, 0], torch.tensor(4.0))
    for t in (0.0, 0.13, 0.37, 0.499):
        a = tr.state(torch.tensor([t], dtype=torch.float64))
        b = tr.state(torch.tensor([t + 0.5 * 3], dtype=torch.float64))  # three periods later
        c = tr.state(torch.tensor([t - 0.5], dtype=torch.float64))  # one period earlier
        assert torch.allclose(a.pos_w, b.pos_w, atol=1e-5)
        assert torch.allclose(a.pos_w, c.pos_w, atol=1e-5)


def test_batched_lookup_equals_per_scene_lookup():
    scenes = [
        _line(5, periodic=True, slope=2.0, name="a"),
        _line(9, periodic=False, slope=-1.0, name="b"),
        _line(3, periodic=True, slope=0.5, name="c"),
    ]
    batch = SampledTrajectory.stack(scenes)
    assert batch.num_scenes == 3 and batch.names == ("a", "b", "c")
    assert batch.n_samples.tolist() == [5, 9, 3] and batch.pos_w.shape == (3, 9, 3)
    t = torch.tensor([0.47, 0.33, 1.23])
    st = batch.state(t)
    for i, scene in enumerate(scenes):
        one = scene.state(t[i : i + 1])
        for got, want in zip(st, one, strict=True):
            assert torch.allclose(got[i], want[0])
        assert torch.allclose(batch.curvature(t)[i], scene.curvature(t[i : i + 1])[0])


def test_stack_pads_by_repeating_last_sample_and_select_trims():
    batch = SampledTrajectory.stack(
        [
            _line(3, periodic=False, slope=1.0, name="a"),
            _line(6, periodic=False, slope=1.0, name="b"),
        ]
    )
    assert torch.equal(batch.pos_w[0, 2:], batch.pos_w[0, 2:3].expand(4, 3))
    sub = batch.select([0])
    assert sub.names == ("a",) and sub.pos_w.shape == (1, 3, 3)
    rev = batch.select(torch.tensor([1, 0]))
    assert rev.names == ("b", "a") and torch.equal(rev.pos_w[1, :3], batch.pos_w[0, :3])


def test_shifted_translates_positions_only():
    batch = SampledTrajectory.stack(
        [
            _line(4, periodic=True, slope=1.0, name="a"),
            _line(4, periodic=False, slope=2.0, name="b"),
        ]
    )
    off = torch.tensor([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5]])
    moved = batch.shifted(off)
    t = torch.tensor([0.15, 0.22])
    a, b = batch.state(t), moved.state(t)
    assert torch.allclose(b.pos_w - a.pos_w, off)
    assert torch.equal(a.vel_w, b.vel_w) and torch.equal(a.acc_w, b.acc_w)
    with pytest.raises(ConfigError, match=r"offset_w must be \(2, 3\)"):
        batch.shifted(torch.zeros(3))


def test_float64_and_to():
    tr = _line(5, periodic=True, slope=2.0, name="a")
    assert tr.pos_w.dtype == torch.float32
    d = tr.to(dtype=torch.float64)
    assert d.pos_w.dtype == d.acc_w.dtype == d.curvature_inv_m.dtype == torch.float64
    assert d.n_samples.dtype == torch.long and d.periodic.dtype == torch.bool
    st = d.state(torch.tensor([0.123456789], dtype=torch.float64))
    assert st.pos_w.dtype == torch.float64
    # x = 2 * 1.23456789 exactly in float64 (linear in t)
    assert abs(float(st.pos_w[0, 0]) - 2.46913578) < 1e-12
    mixed = SampledTrajectory.stack([d, tr])
    assert mixed.pos_w.dtype == torch.float64


def test_invalid_construction_and_lookup_raise_config_error():
    tr = _line(5, periodic=True, slope=2.0, name="a")
    with pytest.raises(ConfigError, match="t_s must be"):
        tr.state(torch.zeros(2))
    with pytest.raises(ConfigError, match="common dt_s"):
        SampledTrajectory.stack([tr, _line(5, periodic=True, slope=1.0, name="b", dt_s=0.2)])
    with pytest.raises(ConfigError, match="n_samples"):
        SampledTrajectory.from_arrays(
            np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1),
            dt_s=0.1, periodic=False, name="x",
        )  # fmt: skip


def test_time_share_counts_time_not_padding():
    from stabletracker.targets import circle

    # A circle of radius 3 m at 1.5 m/s: speed 1.5 m/s and lateral acceleration v^2/r = 0.75 m/s^2
    # throughout; the slower, longer one (6 m at 1 m/s: 1/6 m/s^2) is padded onto the first's grid.
    both = SampledTrajectory.stack([circle(radius_m=3.0, speed_mps=1.5), circle(radius_m=6.0, speed_mps=1.0)])
    assert both.pos_w.shape[1] > int(both.n_samples[0])  # the first scene is padded
    assert torch.allclose(both.time_share(), torch.ones(2))
    assert torch.allclose(both.time_share(min_speed_mps=1.4), torch.tensor([1.0, 0.0]))
    assert torch.allclose(both.time_share(min_lateral_acc_mps2=0.7), torch.tensor([1.0, 0.0]))
    assert torch.allclose(both.time_share(min_lateral_acc_mps2=0.16), torch.ones(2))
    assert torch.allclose(both.time_share(min_speed_mps=1.4, min_lateral_acc_mps2=0.8), torch.zeros(2))
    # A line flown 1 s at 1 m/s, then 1 s at 4 m/s: half the time but 80 % of the distance is
    # fast, so a share of time must give 0.5.
    k = np.arange(20, dtype=np.float64)
    x = np.where(k < 10, 1.0 * k * 0.1, 1.0 + 4.0 * (k - 10) * 0.1)
    v = np.where(k < 10, 1.0, 4.0)
    z3 = np.zeros((20, 3))
    line = SampledTrajectory.from_arrays(np.column_stack([x, 0 * k, 0 * k]), np.column_stack([v, 0 * k, 0 * k]),
                                         z3, np.zeros(20), dt_s=0.1, periodic=False, name="two_speeds")
    assert float(line.time_share(min_speed_mps=2.0)) == pytest.approx(0.5)
