"""irujax.stages.outliers against a cKDTree float64 implementation of Open3D's SOR rules."""

import functools

import jax
import numpy as np
import pytest

from irujax.stages import outliers
from tests.reference import dense as ref

# float32 k-NN: squared distances of points ~50 m apart carry ~1e-6 relative rounding, their
# square roots and a mean of k of them ~1e-6 too; rtol 1e-5 on mean distances covers both
# backends. Masks: points whose float64 mean distance is within THR_RTOL (relative) of the
# float64 threshold may be decided either way (mu and sigma are float32 sums of n terms).
MEAN_RTOL = 1e-5
MEAN_ATOL = 1e-6
THR_RTOL = 1e-4

MODES = {"eager": lambda f: f, "jit": jax.jit}
SIZES = [0, 1, 7, 255, 256, 257, 10_000]
CASES = [(n, "some") for n in SIZES] + [(n, m) for n in (0, 257) for m in ("all", "none")]


def marking_cloud(rng, n, frac_outliers=0.05):
    """Dense points on painted stripes (0.15 m wide, 8 m long) plus sparse outliers."""
    no = int(n * frac_outliers)
    ns = n - no
    k = rng.integers(0, 6, ns)
    x = rng.uniform(20, 28, ns)
    y = k * 3.5 + rng.uniform(-0.075, 0.075, ns)
    z = -1.7 + rng.normal(0, 0.01, ns)
    out = rng.uniform([15, -5, -2.5], [35, 25, 1.0], (no, 3))
    pts = np.concatenate([np.c_[x, y, z], out]).astype(np.float32)
    return pts[rng.permutation(n)]


def make_mask(rng, n, kind):
    return {"all": np.ones(n, bool), "none": np.zeros(n, bool)}.get(kind, rng.random(n) < 0.8)


def assert_keep_matches(keep, pts, valid, k, std_ratio):
    keep_ref, m_ref, thr = ref.sor_open3d(pts, valid, k, std_ratio)
    ok = (
        ~(np.abs(m_ref - thr) <= THR_RTOL * np.abs(thr))
        if np.isfinite(thr)
        else np.ones(len(pts), bool)
    )
    np.testing.assert_array_equal(np.asarray(keep)[ok], keep_ref[ok])
    assert not np.asarray(keep)[~valid].any()
    return keep_ref


@pytest.mark.parametrize("backend", outliers.BACKENDS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("n", "mask"), CASES)
def test_sor_matches_open3d_rules(device, rng, n, mask, mode, backend):
    pts = marking_cloud(rng, n)
    valid = make_mask(rng, n, mask)
    params = outliers.OutlierParams(nb_neighbors=20, std_ratio=2.0, backend=backend)
    mean = MODES[mode](functools.partial(outliers.knn_mean_distances, params=params))(pts, valid)
    np.testing.assert_allclose(
        np.asarray(mean), ref.knn_mean_distances(pts, valid, 20), rtol=MEAN_RTOL, atol=MEAN_ATOL
    )
    keep = MODES[mode](functools.partial(outliers.remove_statistical_outliers, params=params))(
        pts, valid
    )
    keep_ref = assert_keep_matches(keep, pts, valid, 20, 2.0)
    if n >= 1000:
        assert 0 < (~keep_ref[valid]).sum() < 0.2 * valid.sum()  # some, not most, removed


@pytest.mark.parametrize("backend", outliers.BACKENDS)
@pytest.mark.parametrize(("k", "ratio"), [(1, 2.0), (3, 0.5), (8, 1.0), (50, 3.0)])
def test_neighbour_counts_and_ratios(device, backend, k, ratio):
    """K = 1 (only self: mean 0, nothing kept), k > n_valid (all points used)."""
    rng = np.random.default_rng(k)
    pts = marking_cloud(rng, 40)
    valid = rng.random(40) < 0.9
    params = outliers.OutlierParams(nb_neighbors=k, std_ratio=ratio, backend=backend)
    keep = jax.jit(functools.partial(outliers.remove_statistical_outliers, params=params))(
        pts, valid
    )
    keep_ref = assert_keep_matches(keep, pts, valid, k, ratio)
    if k == 1:
        assert not keep_ref.any() and not np.asarray(keep).any()


@pytest.mark.parametrize("backend", outliers.BACKENDS)
def test_degenerate_clouds(device, backend):
    params = outliers.OutlierParams(nb_neighbors=4, backend=backend)
    sor = jax.jit(functools.partial(outliers.remove_statistical_outliers, params=params))
    # one valid point: sigma = sqrt(0 / 0) -> NaN, nothing kept (Open3D)
    one = np.array([[1.0, 2.0, 3.0], [5.0, 5.0, 5.0]], np.float32)
    assert not np.asarray(sor(one, np.array([True, False]))).any()
    # duplicates: a point with k exact copies has mean distance 0 and is removed
    dup = np.concatenate(
        [np.repeat([[0.0, 0.0, 0.0]], 5, 0), np.random.default_rng(0).random((30, 3))]
    )
    dup = dup.astype(np.float32)
    keep = np.asarray(sor(dup, np.ones(35, bool)))
    keep_ref, m_ref, _ = ref.sor_open3d(dup, np.ones(35, bool), 4, 2.0)
    assert (m_ref[:5] == 0).all() and not keep[:5].any()
    np.testing.assert_array_equal(keep, keep_ref)


def test_radius_growth_keeps_knn_exact(device):
    """A tiny first radius and very uneven density: the growth loop still returns exact k-NN."""
    rng = np.random.default_rng(6)
    dense = rng.normal(0, 0.05, (2000, 3))
    sparse = rng.uniform(-200, 200, (50, 3))
    pts = np.concatenate([dense, sparse]).astype(np.float32)
    valid = np.ones(len(pts), bool)
    for radius in (0.001, 0.5, 500.0):
        params = outliers.OutlierParams(nb_neighbors=10, search_radius=radius)
        got = np.asarray(outliers.knn_mean_distances(pts, valid, params=params))
        np.testing.assert_allclose(
            got, ref.knn_mean_distances(pts, valid, 10), rtol=MEAN_RTOL, atol=MEAN_ATOL
        )


def test_backends_agree(device):
    rng = np.random.default_rng(8)
    pts = marking_cloud(rng, 3000)
    valid = rng.random(3000) < 0.9
    got = [
        np.asarray(
            outliers.knn_mean_distances(pts, valid, params=outliers.OutlierParams(backend=b))
        )
        for b in outliers.BACKENDS
    ]
    np.testing.assert_allclose(got[0], got[1], rtol=MEAN_RTOL, atol=MEAN_ATOL)


@pytest.mark.parametrize("backend", outliers.BACKENDS)
def test_vmap_equals_loop_over_reference(device, backend):
    rng = np.random.default_rng(9)
    B, n = 3, 600
    pts = np.stack([marking_cloud(rng, n) for _ in range(B)])
    valid = rng.random((B, n)) < np.array([[0.9], [0.5], [0.0]])  # frame 3 has no valid point
    params = outliers.OutlierParams(nb_neighbors=12, backend=backend)
    keep = jax.jit(
        jax.vmap(functools.partial(outliers.remove_statistical_outliers, params=params))
    )(pts, valid)
    mean = jax.jit(jax.vmap(functools.partial(outliers.knn_mean_distances, params=params)))(
        pts, valid
    )
    for b in range(B):
        np.testing.assert_allclose(
            np.asarray(mean[b]),
            ref.knn_mean_distances(pts[b], valid[b], 12),
            rtol=MEAN_RTOL,
            atol=MEAN_ATOL,
        )
        assert_keep_matches(keep[b], pts[b], valid[b], 12, 2.0)


@pytest.mark.parametrize("backend", outliers.BACKENDS)
def test_permutation_invariance_and_idempotent_calls(device, backend):
    rng = np.random.default_rng(10)
    n = 2000
    pts = marking_cloud(rng, n)
    valid = rng.random(n) < 0.9
    perm = rng.permutation(n)
    sor = jax.jit(
        functools.partial(
            outliers.remove_statistical_outliers, params=outliers.OutlierParams(backend=backend)
        )
    )
    keep = np.asarray(sor(pts, valid))
    keep_p = np.asarray(sor(pts[perm], valid[perm]))
    keep_ref, m_ref, thr = ref.sor_open3d(pts, valid, 20, 2.0)
    ok = np.abs(m_ref - thr) > THR_RTOL * thr
    np.testing.assert_array_equal(keep[perm][ok[perm]], keep_p[ok[perm]])
    np.testing.assert_array_equal(np.asarray(sor(pts, valid)), keep)  # a second call is the same


@pytest.mark.parametrize("backend", outliers.BACKENDS)
def test_compiles_once_for_repeated_shapes(device, backend):
    traces = 0
    params = outliers.OutlierParams(backend=backend)

    def fn(p, v):
        nonlocal traces
        traces += 1
        return outliers.remove_statistical_outliers(p, v, params=params)

    jf = jax.jit(fn)
    rng = np.random.default_rng(0)
    for _ in range(3):
        jf(marking_cloud(rng, 300), np.ones(300, bool))
    assert traces == 1


def test_bad_params():
    with pytest.raises(ValueError, match="nb_neighbors"):
        outliers.OutlierParams(nb_neighbors=0)
    with pytest.raises(ValueError, match="std_ratio"):
        outliers.OutlierParams(std_ratio=0.0)
    with pytest.raises(ValueError, match="backend"):
        outliers.OutlierParams(backend="open3d")


@pytest.mark.parametrize("backend", outliers.BACKENDS)
def test_non_finite_point_is_removed(device, backend):
    rng = np.random.default_rng(13)
    pts = marking_cloud(rng, 300)
    pts[5] = np.nan
    params = outliers.OutlierParams(nb_neighbors=8, backend=backend)
    mean = np.asarray(outliers.knn_mean_distances(pts, np.ones(300, bool), params=params))
    keep = np.asarray(outliers.remove_statistical_outliers(pts, np.ones(300, bool), params=params))
    assert mean[5] == 0.0 and not keep[5] and np.isfinite(mean).all()
