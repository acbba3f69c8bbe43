"""irujax.stages.ring_contrast against the float64 loop reference, jitted and eager, and its
invariances (intensity scale, ground tilt)."""

import functools

import jax
import numpy as np
import pytest

from irujax.stages import bev
from irujax.stages import ring_contrast as rc
from irujax.types import GridSpec
from tests.reference import dense as ref

GRID = GridSpec(x_min=5.0, y_min=-12.0, cell=0.25, nx=70, ny=90)  # 40 rings, some sparse
MODES = {"eager": lambda f: f, "jit": lambda f: jax.jit(f, static_argnames=("grid",))}


def _scene(rng, grid=GRID, occupancy=0.6):
    """Asphalt falling with range, paint stripes 6x brighter, a tilted ground, a kerb step."""
    xs, ys = grid.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    r = np.hypot(X, Y)
    asphalt = 0.2 * np.exp(-r / 20.0) * np.exp(0.15 * rng.standard_normal(X.shape))
    paint = (np.abs(np.sin(Y * 1.3)) > 0.95) & (X < 20)
    mean = np.clip(np.where(paint, 6.0 * asphalt, asphalt), 0, 1).astype(np.float32)
    occ = rng.random(X.shape) < occupancy * np.exp(-r / 60.0)
    kerb = Y > 8.0
    z = (-1.7 + 0.01 * X - 0.02 * Y + np.where(kerb, 0.08, 0.0)
         + 0.005 * rng.standard_normal(X.shape)).astype(np.float32)
    return mean, occ, z, paint, kerb


def _reference(mean, occ, z, grid=GRID, level="median"):
    xs, ys = grid.cell_centers()
    return ref.ring_contrast_features(
        mean, occ, z, xs, ys, ring_width=rc.RING_WIDTH, bins=rc.BINS, floor=rc.INTENSITY_FLOOR,
        min_cells=rc.MIN_RING_CELLS, spread=rc.RING_SPREAD, contrast_range=rc.CONTRAST_RANGE,
        contrast_scale=rc.CONTRAST_SCALE, height_scale=rc.HEIGHT_SCALE,
        trims=rc.PLANE_TRIMS, seed_quantile=rc.SEED_QUANTILE, asphalt_cut=rc.ASPHALT_CUT,
        level_kind=level)


@pytest.mark.parametrize("level", rc.LEVELS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("seed", [0, 1])
def test_features_match_float64_reference(mode, seed, level):
    mean, occ, z, _, _ = _scene(np.random.default_rng(seed))
    f = MODES[mode](functools.partial(rc.ring_contrast_features, level=level))
    got = np.asarray(f(mean, occ, z, grid=GRID))
    want = _reference(mean, occ, z, level=level)
    # float32 log/bins: a value within rounding of a bin edge may fall in the neighbour bin,
    # which moves its rank by that bin's share and the level by a fraction of a bin
    np.testing.assert_allclose(got[..., 0], want[..., 0], atol=2e-3)
    close = np.abs(got[..., 1] - want[..., 1]) < 1e-4
    assert close.mean() > 0.995
    np.testing.assert_array_equal(got[..., 2], want[..., 2])
    np.testing.assert_allclose(got[..., 3], want[..., 3], atol=2e-3)
    assert np.all(got[~occ] == 0)


@pytest.mark.parametrize("paint_share", [0.1, 0.45, 0.6])
def test_road_level_holds_when_paint_fills_most_of_a_ring(paint_share):
    """A zebra along a ring with traffic hiding the asphalt between its bars: paint may cover
    more of a ring's observed cells than the asphalt does. The ``"road"`` level stays the
    asphalt's, so the paint's contrast holds; the networks' plain median jumps to the paint's
    once paint passes half the ring."""
    rng = np.random.default_rng(3)
    g = GridSpec(x_min=5.0, y_min=-12.0, cell=0.25, nx=70, ny=90)
    asphalt = 0.08 * np.exp(0.1 * rng.standard_normal(g.shape))
    paint = rng.random(g.shape) < paint_share
    mean = np.where(paint, 5.0 * asphalt, asphalt).astype(np.float32)
    occ = np.ones(g.shape, bool)
    z = np.zeros(g.shape, np.float32)
    f = np.asarray(rc.ring_contrast_features(mean, occ, z, grid=g, level="road"))
    c = f[..., 0] * rc.CONTRAST_SCALE
    assert abs(np.median(c[~paint])) < 0.05
    assert abs(np.median(c[paint]) - np.log(5.0)) < 0.08
    want = _reference(mean, occ, z, grid=g, level="road")
    np.testing.assert_allclose(f[..., 0], want[..., 0], atol=2e-3)
    plain = np.asarray(rc.ring_contrast_features(mean, occ, z, grid=g))[..., 0] * rc.CONTRAST_SCALE
    if paint_share > 0.5:
        assert np.median(plain[paint]) < 0.3  # the median took the paint for the asphalt
    else:
        assert abs(np.median(plain[paint]) - np.median(c[paint])) < 0.2


@pytest.mark.parametrize("level", rc.LEVELS)
@pytest.mark.parametrize("mode", MODES)
def test_contrast_alone_is_channel_0_of_the_features(mode, level):
    """``contrast`` (what the paint evidence swaps into the network's features) equals the
    features' contrast channel at that level, and the other channels do not depend on it."""
    mean, occ, z, _, _ = _scene(np.random.default_rng(4))
    got = np.asarray(MODES[mode](functools.partial(rc.contrast, grid=GRID, level=level))(mean, occ))
    f = np.asarray(rc.ring_contrast_features(mean, occ, z, grid=GRID, level=level))
    np.testing.assert_allclose(got, f[..., 0], rtol=0, atol=1e-6)  # jit may fuse the float32 ops
    other = "road" if level == "median" else "median"
    g = np.asarray(rc.ring_contrast_features(mean, occ, z, grid=GRID, level=other))
    np.testing.assert_array_equal(f[..., 1:], g[..., 1:])
    assert not np.array_equal(f[..., 0], g[..., 0])


def test_level_must_be_known():
    g = GridSpec(x_min=5.0, y_min=-1.0, cell=0.5, nx=4, ny=4)
    with pytest.raises(ValueError, match="level must be one of"):
        rc.ring_levels(np.ones(g.shape), np.ones(g.shape, bool), grid=g, level="mode")


def test_paint_stands_out_and_kerb_sits_above():
    mean, occ, z, paint, kerb = _scene(np.random.default_rng(3))
    f = np.asarray(rc.ring_contrast_features(mean, occ, z, grid=GRID))
    c = f[..., 0] * rc.CONTRAST_SCALE
    # asphalt at its ring's level, paint log(6) above it whatever the range
    assert abs(np.median(c[occ & ~paint])) < 0.05
    assert abs(np.median(c[occ & paint]) - np.log(6.0)) < 0.1
    assert np.median(f[..., 1][occ & paint]) > 0.85  # paint is the top ~20 % of its rings
    h = f[..., 3] * rc.HEIGHT_SCALE
    assert abs(np.median(h[occ & ~kerb])) < 0.01
    assert abs(np.median(h[occ & kerb]) - 0.08) < 0.015


def test_invariant_to_intensity_gain_and_ground_tilt():
    mean, occ, z, _, _ = _scene(np.random.default_rng(4))
    mean = np.minimum(mean, 0.1)  # keep 3x below 1 so that the gain clips nothing
    f = functools.partial(rc.ring_contrast_features, grid=GRID)
    a = np.asarray(f(mean, occ, z))
    xs, ys = GRID.cell_centers()
    tilt = (0.03 * xs[:, None] - 0.01 * ys[None, :] + 0.4).astype(np.float32)
    b = np.asarray(f(3.0 * mean, occ, z + tilt))
    # a gain shifts every log intensity and the ring levels alike (up to one bin of level)
    np.testing.assert_allclose(a[..., 0], b[..., 0], atol=2 * 7.0 / rc.BINS)  # two bins of log width 6.9 / BINS
    # ranks move only by how the shifted values fall into the fixed bins: a bin's share
    d = np.abs(a[..., 1] - b[..., 1])[occ]
    assert d.mean() < 0.02 and np.mean(d < 0.05) > 0.99
    np.testing.assert_allclose(a[..., 3], b[..., 3], atol=1e-3)


def test_network_input_intensity_is_bev_image():
    rng = np.random.default_rng(5)
    s = rng.random(GRID.shape).astype(np.float32) * 3
    n = rng.integers(0, 4, GRID.shape).astype(np.int32)
    sz = (-1.7 * n + 0.01 * rng.standard_normal(GRID.shape)).astype(np.float32)
    stats = bev.cell_stats(s, n, sz)
    np.testing.assert_array_equal(np.asarray(bev.network_input(stats, kind="intensity", grid=GRID)),
                                  np.asarray(bev.bev_image(s, n)))
    st = np.asarray(stats)
    np.testing.assert_array_equal(st[..., 1], n)
    np.testing.assert_allclose(st[..., 2], np.where(n > 0, sz / np.maximum(n, 1), 0), rtol=1e-6)
    x = np.asarray(bev.network_input(stats, kind="ring_contrast", grid=GRID))
    assert x.shape == (*GRID.shape, rc.CHANNELS)
    np.testing.assert_array_equal(x[..., 2], (n > 0).astype(np.float32))
    with pytest.raises(ValueError, match="BEV input"):
        bev.network_input(stats, kind="height", grid=GRID)
