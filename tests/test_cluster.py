"""irujax.stages.cluster against scipy connected components of the cKDTree <= eps graph (and DBSCAN)."""

import functools

import jax
import numpy as np
import pytest
from sklearn.cluster import DBSCAN
from sklearn.metrics import adjusted_rand_score

from irujax.stages import cluster
from tests.reference import dense as ref

MODES = {"eager": lambda f: f, "jit": jax.jit}
SIZES = [0, 1, 7, 255, 256, 257, 10_000]
CASES = [(n, "some") for n in SIZES] + [(n, m) for n in (0, 257) for m in ("all", "none")]
PARAMS = cluster.ClusterParams(eps=0.5, min_points=5)
# float32 pair distances carry ~1e-6 m rounding at 50 m; inputs are drawn until no valid pair is
# within EDGE of eps, so links are the same in float32 and float64 (labels then match exactly).
EDGE = 1e-4


def marking_points(rng, n):
    """Blobs and strips (dashed dividers) of painted points plus sparse noise, z ~ -1.7."""
    centres = rng.uniform([10, -30], [70, 30], (max(n // 60, 1), 2))
    c = centres[rng.integers(0, len(centres), n)]
    spread = rng.choice([0.3, 1.5], len(centres))[rng.integers(0, len(centres), n)]
    xy = c + rng.normal(0, 1, (n, 2)) * np.c_[spread, 0.1 + 0 * spread]
    noise = rng.random(n) < 0.1
    xy[noise] = rng.uniform([10, -30], [70, 30], (noise.sum(), 2))
    z = -1.7 + rng.normal(0, 0.01, n)
    return np.c_[xy, z].astype(np.float32)


def clean_inputs(rng, n, mask, eps):
    """Draw inputs, then nudge points (by ~1 cm) until no valid pair is within EDGE of eps."""
    pts = marking_points(rng, n)
    valid = {"all": np.ones(n, bool), "none": np.zeros(n, bool)}.get(mask, rng.random(n) < 0.8)
    for _ in range(50):
        bad = ref.ambiguous_pairs(pts, valid, eps, EDGE)
        if len(bad) == 0:
            assert ref.pair_distance_margin(pts, valid, eps) > EDGE
            return pts, valid
        j = np.unique(bad[:, 1])
        pts[j, :2] += rng.normal(0, 0.01, (len(j), 2)).astype(np.float32)
    raise AssertionError("could not draw inputs away from the eps boundary")


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("n", "mask"), CASES)
def test_clusters_match_reference(device, rng, n, mask, mode):
    pts, valid = clean_inputs(rng, n, mask, PARAMS.eps)
    fn = MODES[mode](functools.partial(cluster.euclidean_clusters, params=PARAMS))
    labels, num = fn(pts, valid)
    labels = np.asarray(labels)
    want, want_num = ref.euclidean_clusters(pts, valid, PARAMS.eps, PARAMS.min_points)
    assert labels.dtype == np.int32 and int(num) == want_num
    # the relabelling is canonical (clusters ordered by smallest point index): exact equality
    np.testing.assert_array_equal(labels, want)
    assert (labels[~valid] == -1).all()
    if n >= 1000:
        assert 10 < want_num and (want == -1).sum() > 0


def test_equals_dbscan_min_samples_1_then_size_filter(device):
    rng = np.random.default_rng(3)
    pts, valid = clean_inputs(rng, 3000, "all", 0.5)
    labels, num = cluster.euclidean_clusters(pts, valid, params=cluster.ClusterParams(min_points=1))
    db = DBSCAN(eps=0.5, min_samples=1).fit(pts.astype(np.float64)).labels_
    assert adjusted_rand_score(db, np.asarray(labels)) == 1.0
    assert int(num) == db.max() + 1


@pytest.mark.parametrize("eps", [0.05, 0.5, 2.0])
@pytest.mark.parametrize("min_points", [1, 3, 40])
def test_eps_and_min_points(device, eps, min_points):
    rng = np.random.default_rng(int(eps * 100) + min_points)
    pts, valid = clean_inputs(rng, 1500, "some", eps)
    params = cluster.ClusterParams(eps=eps, min_points=min_points)
    labels, num = jax.jit(functools.partial(cluster.euclidean_clusters, params=params))(pts, valid)
    want, want_num = ref.euclidean_clusters(pts, valid, eps, min_points)
    np.testing.assert_array_equal(np.asarray(labels), want)
    assert int(num) == want_num
    sizes = np.bincount(want[want >= 0])
    assert (sizes >= min_points).all()


def test_long_chain_converges(device):
    """A 2000-point chain (0.4 m spacing) in shuffled index order: one cluster."""
    rng = np.random.default_rng(5)
    x = np.arange(2000) * 0.4
    pts = np.c_[x, np.zeros(2000), np.zeros(2000)].astype(np.float32)[rng.permutation(2000)]
    labels, num = cluster.euclidean_clusters(pts, np.ones(2000, bool), params=PARAMS)
    assert int(num) == 1 and (np.asarray(labels) == 0).all()


def test_vmap_equals_loop_over_reference(device):
    rng = np.random.default_rng(6)
    frames = [clean_inputs(rng, 800, m, PARAMS.eps) for m in ("some", "all", "none")]
    pts = np.stack([f[0] for f in frames])
    valid = np.stack([f[1] for f in frames])
    labels, num = jax.jit(jax.vmap(functools.partial(cluster.euclidean_clusters, params=PARAMS)))(
        pts, valid
    )
    for b in range(3):
        want, want_num = ref.euclidean_clusters(pts[b], valid[b], PARAMS.eps, PARAMS.min_points)
        np.testing.assert_array_equal(np.asarray(labels[b]), want)
        assert int(num[b]) == want_num


def test_permutation_equivariance(device):
    """Permuting the points permutes the partition (labels up to renaming: ARI == 1)."""
    rng = np.random.default_rng(7)
    pts, valid = clean_inputs(rng, 2000, "some", PARAMS.eps)
    perm = rng.permutation(2000)
    fn = jax.jit(functools.partial(cluster.euclidean_clusters, params=PARAMS))
    a, na = fn(pts, valid)
    b, nb = fn(pts[perm], valid[perm])
    assert int(na) == int(nb)
    assert adjusted_rand_score(np.asarray(a)[perm], np.asarray(b)) == 1.0
    np.testing.assert_array_equal(np.asarray(a)[perm] == -1, np.asarray(b) == -1)


def test_compiles_once_for_repeated_shapes(device):
    traces = 0

    def fn(p, v):
        nonlocal traces
        traces += 1
        return cluster.euclidean_clusters(p, v, params=PARAMS)

    jf = jax.jit(fn)
    rng = np.random.default_rng(0)
    for _ in range(3):
        jf(marking_points(rng, 256), np.ones(256, bool))
    assert traces == 1


def test_bad_params():
    with pytest.raises(ValueError, match="eps"):
        cluster.ClusterParams(eps=0.0)
    with pytest.raises(ValueError, match="min_points"):
        cluster.ClusterParams(min_points=0)
