"""irujax.stages.ground: RANSAC scoring and the fit vs float64 references given the same samples."""

import functools

import jax
import numpy as np
import pytest

from irujax.stages import ground
from tests.reference import dense as ref

# float32 vs float64: a point-to-plane distance at |p| ~ 60 m carries ~1e-5 m rounding, so points
# within BAND_EPS of an inlier band's edge may be counted either way. Refits: float32 eigh of a
# covariance with eigenvalues ~1e2 m^2 vs float64 SVD -> normals agree to ~1e-5, offsets to ~1e-4 m.
BAND_EPS = 1e-4
NORMAL_ATOL = 1e-4
OFFSET_ATOL = 1e-3

MODES = {"eager": lambda f: f, "jit": jax.jit}
SIZES = [0, 1, 2, 7, 255, 256, 257, 10_000]
CASES = [(n, "some") for n in SIZES] + [(n, m) for n in (0, 257) for m in ("all", "none")]
PARAMS = ground.GroundParams()


def road_scene(rng, n, *, z0=-1.7, slope_deg=2.0, noise=0.02, frac_ground=0.7, frac_wall=None):
    """A sloped road at z ~ z0 plus a wall, boxes (vehicles) and scattered clutter.

    Returns (points, is_ground, true_plane).
    """
    ng = int(n * frac_ground)
    s = np.tan(np.radians(slope_deg))
    xy = np.c_[rng.uniform(10, 70, ng), rng.uniform(-30, 30, ng)]
    zg = z0 + s * (xy[:, 0] - 10) + 0.5 * s * xy[:, 1] + rng.normal(0, noise, ng)
    pts = [np.c_[xy, zg]]
    rest = n - ng
    nw = rest // 2 if frac_wall is None else int(n * frac_wall)
    if nw:
        pts.append(
            np.c_[
                rng.uniform(10, 70, nw),
                np.full(nw, 28.0) + rng.normal(0, 0.02, nw),
                rng.uniform(z0, z0 + 8, nw),
            ]
        )
        rest -= nw
    if rest:
        c = rng.uniform([15, -20, z0 + 0.3], [65, 20, z0 + 1.8], (rest, 3))
        pts.append(c)
    pts = np.concatenate(pts).astype(np.float32)
    normal = np.array([-s, -0.5 * s, 1.0])
    nrm = np.linalg.norm(normal)
    plane = np.r_[normal, -(z0 - 10 * s)] / nrm
    is_ground = np.zeros(len(pts), bool)
    is_ground[:ng] = True
    return pts, is_ground, plane


def make_mask(rng, n, kind):
    return {"all": np.ones(n, bool), "none": np.zeros(n, bool)}.get(kind, rng.random(n) < 0.8)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("n", "mask"), CASES)
def test_hypothesis_counts_match_reference(device, rng, n, mask, mode):
    pts, _, _ = road_scene(rng, n)
    valid = make_mask(rng, n, mask)
    sample = MODES[mode](functools.partial(ground.sample_hypotheses, params=PARAMS))
    triples, planes, usable = sample(pts, valid)
    triples, planes, usable = (np.asarray(a) for a in (triples, planes, usable))
    assert triples.shape == (PARAMS.num_iterations, 3) and planes.dtype == np.float32
    if valid.sum() >= 1:
        assert valid[triples].all()  # only valid points are sampled
    score = MODES[mode](
        functools.partial(ground.score_hypotheses, distance_threshold=PARAMS.distance_threshold)
    )
    counts = np.asarray(score(pts, valid, planes))
    want = ref.plane_inlier_counts(pts, valid, planes, PARAMS.distance_threshold)
    ambiguous = ref.plane_distance_margin(pts, planes, PARAMS.distance_threshold) < BAND_EPS
    ambiguous = (ambiguous & valid[None, :]).sum(axis=1)
    assert np.all(np.abs(counts - want) <= ambiguous)
    if n >= 1000:
        # the tolerance is a sliver: under 0.1 % of the counted points sit within BAND_EPS
        assert ambiguous.sum() < 1e-3 * want[usable].sum() and usable.sum() > 50


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("n", "mask"), CASES)
def test_fit_matches_reference_given_same_samples(device, rng, n, mask, mode):
    pts, _, _ = road_scene(rng, n)
    valid = make_mask(rng, n, mask)
    fit = MODES[mode](functools.partial(ground.fit_ground_plane, params=PARAMS))
    plane, inl = (np.asarray(a) for a in fit(pts, valid))
    triples = np.asarray(ground.sample_hypotheses(pts, valid, params=PARAMS)[0])
    plane_ref, inl_ref, counts_ref = ref.ransac_ground(
        pts,
        valid,
        triples,
        PARAMS.distance_threshold,
        PARAMS.max_tilt_deg,
        PARAMS.refine_iterations,
    )
    assert plane.dtype == np.float32 and inl.dtype == bool
    np.testing.assert_allclose(plane[:3], plane_ref[:3], atol=NORMAL_ATOL)
    np.testing.assert_allclose(plane[3], plane_ref[3], atol=OFFSET_ATOL)
    assert abs(np.linalg.norm(plane[:3]) - 1) < 1e-5 and plane[2] > 0
    margin = np.abs(
        np.abs(pts.astype(np.float64) @ plane_ref[:3] + plane_ref[3]) - PARAMS.distance_threshold
    )
    ok = margin > BAND_EPS
    np.testing.assert_array_equal(inl[ok], inl_ref[ok])
    assert not inl[~valid].any()
    if valid.sum() < 3:
        assert plane.tolist() == [0.0, 0.0, 1.0, 0.0] and not inl.any()


@pytest.mark.parametrize("slope_deg", [0.0, 3.0])
@pytest.mark.parametrize("z0", [-1.7, -6.0])
def test_finds_the_road_not_the_wall(device, slope_deg, z0):
    """The wall holds more points than the road; the tilt limit makes the road win."""
    rng = np.random.default_rng(1)
    pts, is_ground, plane_true = road_scene(
        rng, 20_000, z0=z0, slope_deg=slope_deg, frac_ground=0.35, frac_wall=0.45
    )
    plane, inl = jax.jit(functools.partial(ground.fit_ground_plane, params=PARAMS))(
        pts, np.ones(len(pts), bool)
    )
    plane, inl = np.asarray(plane), np.asarray(inl)
    angle = np.degrees(np.arccos(np.clip(plane[:3] @ plane_true[:3], -1, 1)))
    assert angle < 0.2
    assert abs(plane[3] - plane_true[3]) < 0.02
    recall = inl[is_ground].mean()
    # clutter and wall points inside the true band are legitimately inliers
    true_dist = np.abs(pts.astype(np.float64) @ plane_true[:3] + plane_true[3])
    precision = (true_dist[inl] <= PARAMS.distance_threshold + 0.01).mean()
    assert recall > 0.99 and precision > 0.99
    # without the tilt limit the wall (the biggest plane) would be picked
    loose = ground.GroundParams(max_tilt_deg=90.0)
    plane_loose, _ = ground.fit_ground_plane(pts, np.ones(len(pts), bool), params=loose)
    assert abs(float(plane_loose[2])) < 0.1


def test_invalid_points_are_ignored(device):
    rng = np.random.default_rng(2)
    pts, is_ground, plane_true = road_scene(rng, 4000, frac_ground=0.5, frac_wall=0.0)
    fake = np.c_[rng.uniform(10, 70, 6000), rng.uniform(-30, 30, 6000), np.full(6000, 3.0)]
    allp = np.concatenate([pts, fake.astype(np.float32)])
    valid = np.r_[np.ones(len(pts), bool), np.zeros(6000, bool)]
    plane, inl = ground.fit_ground_plane(allp, valid, params=PARAMS)
    assert abs(float(plane[3]) - plane_true[3]) < 0.02
    assert not np.asarray(inl)[len(pts) :].any()


def test_deterministic_for_a_seed(device):
    rng = np.random.default_rng(3)
    pts, _, _ = road_scene(rng, 3000)
    valid = np.ones(len(pts), bool)
    fit = jax.jit(functools.partial(ground.fit_ground_plane, params=PARAMS))
    a, b = fit(pts, valid), fit(pts, valid)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    np.testing.assert_array_equal(np.asarray(a[1]), np.asarray(b[1]))
    t0 = np.asarray(ground.sample_hypotheses(pts, valid, params=PARAMS)[0])
    t1 = np.asarray(ground.sample_hypotheses(pts, valid, params=ground.GroundParams(seed=1))[0])
    assert not np.array_equal(t0, t1)


def test_rigid_transform_equivariance(device):
    """Fit(T p) = T Fit(p) for a rigid T (small tilt keeps the same hypotheses admissible)."""
    rng = np.random.default_rng(4)
    pts, _, _ = road_scene(rng, 5000, slope_deg=1.0)
    valid = np.ones(len(pts), bool)
    a = np.radians(4.0)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    c = np.cos(np.radians(30))
    s = np.sin(np.radians(30))
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ R
    t = np.array([3.0, -2.0, 0.5])
    moved = (pts.astype(np.float64) @ R.T + t).astype(np.float32)
    fit = jax.jit(functools.partial(ground.fit_ground_plane, params=PARAMS))
    plane, inl = (np.asarray(x) for x in fit(pts, valid))
    plane_m, inl_m = (np.asarray(x) for x in fit(moved, valid))
    n_expected = R @ plane[:3]
    d_expected = plane[3] - n_expected @ t
    np.testing.assert_allclose(plane_m[:3], n_expected, atol=NORMAL_ATOL)
    np.testing.assert_allclose(plane_m[3], d_expected, atol=OFFSET_ATOL)
    margin = np.abs(
        np.abs(pts.astype(np.float64) @ plane[:3] + plane[3]) - PARAMS.distance_threshold
    )
    ok = margin > 1e-3
    np.testing.assert_array_equal(inl[ok], inl_m[ok])


def test_vmap_over_frames_equals_loop(device):
    rng = np.random.default_rng(5)
    frames = [road_scene(rng, 1500, z0=z)[0] for z in (-1.7, -1.5, -2.0)]
    pts = np.stack(frames)
    valid = rng.random(pts.shape[:2]) < 0.9
    fit = functools.partial(ground.fit_ground_plane, params=PARAMS)
    planes, inls = jax.jit(jax.vmap(fit))(pts, valid)
    planes_m, inls_m = jax.jit(functools.partial(ground.fit_ground_plane_batch, params=PARAMS))(
        pts, valid
    )
    for b in range(3):
        p, i = (np.asarray(a) for a in fit(pts[b], valid[b]))
        # batched programs may round differently (e.g. on a GPU): flags only near the band edge
        margin = np.abs(
            np.abs(pts[b].astype(np.float64) @ p[:3] + p[3]) - PARAMS.distance_threshold
        )
        ok = margin > BAND_EPS
        for got_p, got_i in ((planes[b], inls[b]), (planes_m[b], inls_m[b])):
            np.testing.assert_allclose(np.asarray(got_p), p, atol=1e-5)
            np.testing.assert_array_equal(np.asarray(got_i)[ok], i[ok])


def test_compiles_once_for_repeated_shapes(device):
    traces = 0

    def fn(p, v):
        nonlocal traces
        traces += 1
        return ground.fit_ground_plane(p, v, params=PARAMS)

    jf = jax.jit(fn)
    rng = np.random.default_rng(0)
    for _ in range(3):
        jf(road_scene(rng, 512)[0], np.ones(512, bool))
    assert traces == 1


@pytest.mark.parametrize("block_points", [1, 7, 1000, 4096, 20_000])
def test_counts_do_not_depend_on_the_point_blocking(block_points):
    """Blocks (and the padding of the last one) change the summation order only: the counts
    are the same integers for every block size, and the same as the float64 reference's
    wherever no point sits on a band edge."""
    rng = np.random.default_rng(5)
    pts, _, _ = road_scene(rng, 5003)
    valid = rng.random(5003) < 0.9
    _, planes, _ = ground.sample_hypotheses(pts, valid, params=PARAMS)
    score = jax.jit(functools.partial(ground.score_hypotheses, distance_threshold=0.1,
                                      block_points=block_points))
    counts = np.asarray(score(pts, valid, planes))
    one_block = np.asarray(ground.score_hypotheses(pts, valid, planes, distance_threshold=0.1,
                                                   block_points=5003))
    np.testing.assert_array_equal(counts, one_block)
    want = ref.plane_inlier_counts(pts, valid, np.asarray(planes), 0.1)
    edge = ((ref.plane_distance_margin(pts, np.asarray(planes), 0.1) < BAND_EPS)
            & valid[None, :]).sum(axis=1)
    assert np.all(np.abs(counts - want) <= edge)


def test_bad_params_and_inputs():
    with pytest.raises(ValueError, match="distance_threshold"):
        ground.GroundParams(distance_threshold=0.0)
    with pytest.raises(ValueError, match="max_tilt_deg"):
        ground.GroundParams(max_tilt_deg=120.0)
    with pytest.raises(ValueError, match="block_points"):
        ground.GroundParams(block_points=0)
    with pytest.raises((ValueError, TypeError), match="points"):
        ground.fit_ground_plane(np.zeros((5, 2), np.float32), np.ones(5, bool), params=PARAMS)


def test_nan_points_do_not_poison_the_fit(device):
    rng = np.random.default_rng(12)
    pts, _, plane_true = road_scene(rng, 3000, frac_wall=0.0)
    pts[::50] = np.nan
    plane, inl = ground.fit_ground_plane(pts, np.ones(len(pts), bool), params=PARAMS)
    plane, inl = np.asarray(plane), np.asarray(inl)
    assert np.isfinite(plane).all() and abs(plane[3] - plane_true[3]) < 0.02
    assert not inl[::50].any() and inl.mean() > 0.5
