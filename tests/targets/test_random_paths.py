"""Random training loops: determinism, config validation, ranges, and never the test shapes."""

import dataclasses

import numpy as np
import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.targets import RandomPathConfig, random_closed_splines, validation_loop
from stabletracker.targets.random_paths import VALIDATION_PATHS, _rounded_polygon, polyline_self_intersects
from stabletracker.targets.shapes import shape_curve

FAST = RandomPathConfig(dt_s=0.1)  # coarse grid: the geometry checks do not need 0.01 s


def _xy(tr, i):
    n = int(tr.n_samples[i])
    return tr.pos_w[i, :n, :2].double().numpy()


def _even(xy, n=80):
    """Closed outline resampled evenly by arc length, centred, unit RMS radius (test's own)."""
    loop = np.vstack([xy, xy[:1]])
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
    q = np.arange(n) * s[-1] / n
    out = np.column_stack([np.interp(q, s, loop[:, 0]), np.interp(q, s, loop[:, 1])])
    out -= out.mean(axis=0)
    return out / np.sqrt((out**2).sum(axis=1).mean())


def _hausdorff(a, b):
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    return max(d.min(axis=0).max(), d.min(axis=1).max())


def _rot(xy, deg, mirror):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return (xy * [mirror, 1.0]) @ np.array([[c, s], [-s, c]])


def _variants(ref, degrees, scales, mirror):
    return np.array([s * _rot(ref, d, mirror) for d in degrees for s in scales])  # (V, n, 2)


def _hausdorff_many(a, refs):
    # squared distances (V, n_a, n_ref) = |a|^2 + |r|^2 - 2 a.r
    d2 = (a**2).sum(1)[None, :, None] + (refs**2).sum(2)[:, None, :] - 2 * np.einsum("ik,vjk->vij", a, refs)
    return np.sqrt(np.maximum(np.maximum(d2.min(axis=1).max(axis=1), d2.min(axis=2).max(axis=1)), 0))


def _shape_distance(xy, ref):
    """Min Hausdorff over mirror, rotation (10 deg grid refined to 1 deg), scale 0.92-1.08."""
    a = _even(xy)
    best = np.inf
    for mirror in (1.0, -1.0):
        coarse = _hausdorff_many(a, _variants(ref, range(0, 360, 10), (1.0,), mirror))
        centre = 10 * int(np.argmin(coarse))
        fine = _variants(ref, range(centre - 5, centre + 6), (0.92, 1.0, 1.08), mirror)
        best = min(best, float(_hausdorff_many(a, fine).min()))
    return best


def _ref(name):
    curve = shape_curve(name)
    return _even(curve(np.linspace(0, curve.period, 2001)[:-1])[:, :2])


def test_shape_distance_recognises_a_moved_copy_and_tells_shapes_apart():
    b, d = _ref("B"), _ref("D")
    curve_b, curve_d = shape_curve("B"), shape_curve("D")
    outline_b = curve_b(np.linspace(0, curve_b.period, 701)[:-1])[:, :2]
    outline_d = curve_d(np.linspace(0, curve_d.period, 801)[:-1])[:, :2]
    # a mirrored, rotated, scaled and shifted copy is recognised ...
    assert _shape_distance(1.7 * _rot(outline_b, 33.0, -1.0) + [4.0, -2.0], b) < 0.03
    assert _shape_distance(0.6 * _rot(outline_d, -71.0, 1.0), d) < 0.03
    # ... and B and D are far apart (0.32 in these units, see docs/targets.md)
    assert _shape_distance(outline_d, b) > 0.3 and _shape_distance(outline_b, d) > 0.3


def test_self_intersection_detector():
    eight = shape_curve("8")(np.linspace(0, shape_curve("8").period, 401)[:-1])[:, :2]
    assert polyline_self_intersects(eight)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert not polyline_self_intersects(square)
    bow_tie = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float)
    assert polyline_self_intersects(bow_tie)


@pytest.mark.parametrize("seed", range(8))  # 8 x 25 = 200 draws, split to keep tests short
def test_never_the_evaluation_shapes(seed):
    tr = random_closed_splines(25, torch.Generator().manual_seed(seed), FAST, dtype=torch.float64)
    refs = {"B": _ref("B"), "D": _ref("D")}
    for i in range(tr.num_scenes):
        xy = _xy(tr, i)
        # a simple loop can never be a figure-eight
        assert not polyline_self_intersects(xy[:: max(len(xy) // 200, 1)])
        for name, ref in refs.items():
            assert _shape_distance(xy, ref) > 0.1, f"draw {i} resembles {name}"


def test_deterministic_given_the_generator():
    a = random_closed_splines(3, torch.Generator().manual_seed(7), FAST)
    b = random_closed_splines(3, torch.Generator().manual_seed(7), FAST)
    c = random_closed_splines(3, torch.Generator().manual_seed(8), FAST)
    assert torch.equal(a.pos_w, b.pos_w) and torch.equal(a.n_samples, b.n_samples)
    assert a.pos_w.shape != c.pos_w.shape or not torch.equal(a.pos_w, c.pos_w)
    assert a.names == ("random0", "random1", "random2") and bool(a.periodic.all())


def test_ranges_tight_turns_and_speed_changes():
    cfg = RandomPathConfig(dt_s=0.02)
    tr = random_closed_splines(24, torch.Generator().manual_seed(3), cfg, dtype=torch.float64)
    speed = tr.vel_w.norm(dim=-1)
    z = tr.pos_w[..., 2]
    # PCHIP never overshoots the control speeds: within [0.2 floor, 4] m/s up to the lap
    # rounding (speed scaled by < dt / (2 lap) = 0.1 %). Heights come from the cubic spline
    # through control heights in [1, 2] m, which may overshoot by a fraction of the 1 m range.
    assert float(speed.max()) <= 4.0 * 1.001 and float(speed.min()) >= 0.2 * 0.999
    assert float(z.min()) >= 0.75 and float(z.max()) <= 2.25
    r_min = 1.0 / tr.curvature_inv_m.amax(dim=1)
    assert float(r_min.min()) >= cfg.min_turn_radius_m * 0.98  # rejected below (sparser check)
    assert float((r_min < 1.0).double().mean()) > 0.2  # tight turns are common, not rare
    # fast runs exist: some scene exceeds 3 m/s and also goes below 1 m/s
    assert bool(((speed.amax(dim=1) > 3.0) & (speed.amin(dim=1) < 1.0)).any())


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("n_points_min", 7, "n_points_min .* must not exceed n_points_max"),
        ("radius_min_m", 7.0, "radius_min_m .* must not exceed radius_max_m"),
        ("speed_min_mps", -1.0, "speed_min_mps must be >= 0"),
        ("altitude_min_m", 3.0, "altitude_min_m .* must not exceed altitude_max_m"),
        ("speed_floor_mps", 0.0, "speed_floor_mps and dt_s must be > 0"),
        ("n_points_min", 2, "n_points_min must be >= 3"),
        ("angle_jitter", 0.5, "angle_jitter must lie in"),
        ("holdout_min_distance", -0.1, "holdout_min_distance must be >= 0"),
        ("corner_fraction", 1.5, "corner_fraction must lie in"),
        ("corner_radius_min_m", 0.0, "need 0 < corner_radius_min_m <= corner_radius_max_m"),
        ("stretch_max", 0.5, "stretch_max must be >= 1"),
    ],
)
def test_config_validation(field, value, message):
    with pytest.raises(ConfigError, match=message):
        dataclasses.replace(RandomPathConfig(), **{field: value})


def test_impossible_config_reports_instead_of_looping():
    cfg = RandomPathConfig(min_turn_radius_m=50.0, max_tries=3, dt_s=0.1)
    with pytest.raises(ConfigError, match="no acceptable random loop in 3 draws"):
        random_closed_splines(1, torch.Generator().manual_seed(0), cfg)
    with pytest.raises(ConfigError, match="num_scenes must be >= 1"):
        random_closed_splines(0, torch.Generator().manual_seed(0), cfg)


def test_rounded_polygon_is_straights_and_arcs_of_the_corner_radius():
    # A 10 m square with 2 m corners: length 4 (10 - 2 r) + 2 pi r, curvature 0 on the straights
    # and 1/r on the arcs (the 0.2 m smoothing blurs only the arc ends).
    square = np.array([[5.0, 5.0, 1.5], [-5.0, 5.0, 1.5], [-5.0, -5.0, 1.5], [5.0, -5.0, 1.5]])
    loop = _rounded_polygon(square, 2.0)
    u = np.linspace(0.0, loop.period, 4001)[:-1]
    xy, c1, c2 = loop(u)[:, :2], loop(u, 1), loop(u, 2)
    kappa = np.linalg.norm(np.cross(c1, c2), axis=1) / np.linalg.norm(c1, axis=1) ** 3
    length = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1).sum()
    assert length == pytest.approx(4 * (10 - 4) + 2 * np.pi * 2, rel=2e-3)
    assert np.percentile(kappa, 99) == pytest.approx(0.5, rel=0.03)
    mid_edge = np.abs(xy[:, 0]) < 2.0  # the middle of the top and bottom straights
    assert kappa[mid_edge].max() < 1e-3
    assert np.allclose(loop(u)[:, 2], 1.5)
    # A corner radius too large for the edges is shrunk so that the straights remain.
    assert _rounded_polygon(square, 50.0).period > 0


def test_corner_and_stretch_options_draw_elongated_polygons():
    cfg = dataclasses.replace(FAST, corner_fraction=1.0, stretch_max=2.5)
    tr = random_closed_splines(12, torch.Generator().manual_seed(0), cfg, dtype=torch.float64)
    plain = random_closed_splines(12, torch.Generator().manual_seed(0), FAST, dtype=torch.float64)
    kappa = tr.curvature_inv_m
    # Straights: a good part of every polygon loop is (nearly) straight; spline loops never are.
    straight = [(kappa[i, : int(tr.n_samples[i])] < 0.02).double().mean() for i in range(12)]
    assert min(straight) > 0.2
    plain_kappa = plain.curvature_inv_m
    assert max((plain_kappa[i, : int(plain.n_samples[i])] < 0.02).double().mean() for i in range(12)) < 0.2
    aspect = []
    for i in range(12):
        xy = _xy(tr, i)
        ev = np.linalg.eigvalsh(np.cov(xy.T))
        aspect.append(np.sqrt(ev[1] / ev[0]))
    assert max(aspect) > 1.8  # stretched up to 2.5x


def test_validation_loops_are_fixed_held_out_and_at_constant_speed():
    a, b = validation_loop(3, 2.0), validation_loop(3, 2.0)
    assert torch.equal(a.pos_w, b.pos_w) and a.names == ("val3",)
    speed = a.vel_w[0, : int(a.n_samples[0])].norm(dim=-1)
    assert float(speed.min()) == pytest.approx(2.0, rel=2e-3) and float(speed.max()) == pytest.approx(2.0, rel=2e-3)
    assert not torch.equal(validation_loop(4, 2.0).pos_w[:, :10], a.pos_w[:, :10])
    # They come from their own seed: none is among the first training draws of seeds 0-3.
    train_starts = [
        random_closed_splines(8, torch.Generator().manual_seed(s), VALIDATION_PATHS).pos_w[:, 0] for s in range(4)
    ]
    starts = torch.cat(train_starts)
    for k in range(8):
        assert torch.cdist(validation_loop(k, 2.0).pos_w[:, 0], starts).min() > 1e-3
    with pytest.raises(ConfigError, match="index must be >= 0"):
        validation_loop(-1, 2.0)
    with pytest.raises(ConfigError, match="speed_mps must be > 0"):
        validation_loop(0, 0.0)


def _left_right_share(tr, i):
    """Shares of time turning left / right (sign of the vertical component of v x a)."""
    n = int(tr.n_samples[i])
    v, a = tr.vel_w[i, :n].double().numpy(), tr.acc_w[i, :n].double().numpy()
    turn = v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]
    return float(np.mean(turn > 0.05)), float(np.mean(turn < -0.05))


def test_mirrored_loops_turn_the_other_way_and_unmirrored_draws_are_unchanged():
    # Without mirroring every loop goes round by increasing angle: mostly left turns.
    plain = random_closed_splines(16, torch.Generator().manual_seed(3), dataclasses.replace(FAST, mirror_fraction=0.0))
    shares = np.array([_left_right_share(plain, i) for i in range(16)])
    assert (shares[:, 0] > shares[:, 1]).all()
    # mirror_fraction 1: the same loops (the extra draw comes after a loop's own draws, so the
    # first loop is the y-mirror of the unmirrored first loop), all turning right.
    always = dataclasses.replace(FAST, mirror_fraction=1.0)
    mirrored = random_closed_splines(16, torch.Generator().manual_seed(3), always)
    m_shares = np.array([_left_right_share(mirrored, i) for i in range(16)])
    assert (m_shares[:, 1] > m_shares[:, 0]).all()
    n = int(plain.n_samples[0])
    flip = torch.tensor([1.0, -1.0, 1.0])
    assert torch.allclose(mirrored.pos_w[0, :n], plain.pos_w[0, :n] * flip, atol=1e-5)
    # The default mirrors about half: both senses of turning are trained.
    both = random_closed_splines(32, torch.Generator().manual_seed(3), FAST)
    lefts = sum(a > b for a, b in (_left_right_share(both, i) for i in range(32)))
    assert 8 <= lefts <= 24
    with pytest.raises(ConfigError, match="mirror_fraction"):
        RandomPathConfig(mirror_fraction=1.5)


def test_tight_loops_alternate_their_sense_of_turning_and_are_compact():
    for k in range(4):
        loop = validation_loop(k, 2.0, tight=True)
        assert loop.names == (f"tight{k}",)
        left, right = _left_right_share(loop, 0)
        assert (right > left) == (k % 2 == 1), (k, left, right)
        # Compact: mostly turning, and unlike the validation loop of the same number.
        assert max(left, right) > 0.5
        assert not torch.equal(loop.pos_w[0, :5], validation_loop(k, 2.0).pos_w[0, :5])
