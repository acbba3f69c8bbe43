"""irujax.vectorize.lines: orthogonal least squares, polylines, joining dashes (vs float64 references)."""

import math

import numpy as np
import pytest
import shapely

from irujax.vectorize import lines
from tests.reference import vector as ref

# Tolerances: fit_line and the reference are both float64 on the same points; they differ
# only by the route (SVD vs eigh), so agreement is at rounding level.
TOL_FIT = 1e-9


def _random_cloud(rng, n):
    angle = rng.uniform(0, np.pi)
    d = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([-d[1], d[0]])
    t = rng.uniform(-5, 5, n)
    s = rng.normal(0, 0.2, n)
    return rng.uniform(-50, 50, 2) + t[:, None] * d + s[:, None] * nrm


@pytest.mark.parametrize("n", [2, 7, 255, 1000])
@pytest.mark.parametrize("seed", [0, 1])
def test_fit_line_matches_eigh_reference(n, seed):
    rng = np.random.default_rng(seed)
    p = _random_cloud(rng, n)
    f = lines.fit_line(p)
    c, d, t0, t1 = ref.tls_line(p)
    np.testing.assert_allclose(f.center, c, atol=TOL_FIT)
    sign = 1.0 if np.dot(f.direction, d) > 0 else -1.0
    np.testing.assert_allclose(f.direction, sign * d, atol=1e-7)
    lo, hi = (t0, t1) if sign > 0 else (-t1, -t0)
    assert f.t_min == pytest.approx(lo, abs=1e-6) and f.t_max == pytest.approx(hi, abs=1e-6)
    r = (p - c) @ np.array([-d[1], d[0]])
    assert f.rms == pytest.approx(float(np.sqrt(np.mean(r * r))), abs=1e-9)
    assert f.num_points == n


def test_fit_line_integer_weights_equal_repetition(rng):
    p = _random_cloud(rng, 40)
    w = rng.integers(1, 5, 40)
    f = lines.fit_line(p, w.astype(np.float64))
    c, d, t0, t1 = ref.tls_line(np.repeat(p, w, axis=0))
    np.testing.assert_allclose(f.center, c, atol=TOL_FIT)
    assert abs(abs(float(np.dot(f.direction, d))) - 1.0) < 1e-12


def test_fit_line_rigid_equivariance(rng):
    p = _random_cloud(rng, 100)
    angle, dx, dy = 0.77, 12.0, -3.0
    f = lines.fit_line(p)
    g = lines.fit_line(ref.rigid_points(p, angle, dx, dy))
    ends_f = ref.rigid_points(np.stack([f.start, f.end]), angle, dx, dy)
    ends_g = np.stack([g.start, g.end])
    if np.linalg.norm(ends_f[0] - ends_g[0]) > np.linalg.norm(ends_f[0] - ends_g[1]):
        ends_g = ends_g[::-1]
    np.testing.assert_allclose(ends_f, ends_g, atol=1e-9)
    assert f.rms == pytest.approx(g.rms, abs=1e-12)


def test_fit_line_reference_direction_and_degenerate():
    f = lines.fit_line([[1.0, 1.0]])
    assert f.length == 0.0 and f.rms == 0.0
    g = lines.fit_line([[0.0, 0.0], [0.0, 2.0]], reference=[0.0, -1.0])
    np.testing.assert_allclose(g.direction, [0.0, -1.0])
    with pytest.raises(ValueError):
        lines.fit_line(np.zeros((0, 2)))
    with pytest.raises(ValueError):
        lines.fit_line(np.zeros((3, 3)))


def test_fit_polyline_straight_is_the_tls_segment(rng):
    p = _random_cloud(rng, 500)
    f = lines.fit_line(p)
    t = (p - f.center) @ f.direction
    v = lines.fit_polyline(p, t, bin_length=0.5, tolerance=0.6)  # 3 sigma of the 0.2 m noise
    assert v.shape == (2, 2)
    np.testing.assert_allclose(v, np.stack([f.start, f.end]), atol=1e-9)
    ve = lines.fit_polyline(p, t, bin_length=0.5, tolerance=0.6, extend=0.05)
    assert lines.polyline_length(ve) == pytest.approx(f.length + 0.1, abs=1e-9)


@pytest.mark.parametrize("radius", [12.0, 25.0])
def test_fit_polyline_follows_an_arc(radius, rng):
    arc = ref.arc_line((0.0, 0.0), radius, 0.1, 0.1 + np.pi / 2)
    p = ref.cells_in(arc.buffer(0.075, cap_style="flat"), rng=rng, jitter=0.04)
    # chain parameter: arc length along the truth is what the vectorizer approximates
    t = shapely.line_locate_point(arc, shapely.points(p))
    v = lines.fit_polyline(p, t, bin_length=0.5, tolerance=0.08, extend=0.05)
    assert len(v) > 3
    assert ref.hausdorff(v, arc) < 0.12


def test_fit_polyline_l_shape_corner(rng):
    a = ref.cells_in(ref.stripe((0.0, 0.0), (10.0, 0.0), 0.15))
    b = ref.cells_in(ref.stripe((10.0, 0.0), (10.0, 8.0), 0.15))
    p = np.unique(np.concatenate([a, b]), axis=0)
    skeleton = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0]])
    t = lines.chain_parameter(p, skeleton)
    v = lines.fit_polyline(p, t, bin_length=0.5, tolerance=0.08)
    assert len(v) == 3
    np.testing.assert_allclose(v[1], [10.0, 0.0], atol=0.05)
    assert ref.hausdorff(v, skeleton) < 0.1


def test_end_tangents_and_lengths():
    v = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    assert lines.polyline_length(v) == 7.0
    a, b = lines.end_tangents(v, tangent_length=1.0)
    np.testing.assert_allclose(a, [-1.0, 0.0])
    np.testing.assert_allclose(b, [0.0, 1.0])
    d = lines.distances_to_polyline([[1.0, 1.0], [5.0, 2.0]], v)
    np.testing.assert_allclose(d, [1.0, 2.0])
    np.testing.assert_allclose(lines.chain_parameter([[1.0, -1.0], [4.0, 2.0]], v), [1.0, 5.0])


# --------------------------------------------------------------------------------------------
# join_collinear
# --------------------------------------------------------------------------------------------


def _dash_pieces(p0, p1, rng, *, gap=4.0, reverse_some=True):
    ends, _ = ref.dashes(p0, p1, dash=2.0, gap=gap)
    pieces = [np.stack([a, b]) for a, b in ends]
    if reverse_some:
        pieces = [pc[::-1] if rng.random() < 0.5 else pc for pc in pieces]
    return pieces


def _partition(chains, n):
    lab = np.empty(n, dtype=np.int64)
    for k, ch in enumerate(chains):
        for i, _ in ch:
            lab[i] = k
    return lab


def test_join_dashes_into_one_chain_in_order(rng):
    pieces = _dash_pieces((0.0, 0.0), (40.0, 10.0), rng)
    order = rng.permutation(len(pieces))
    shuffled = [pieces[i] for i in order]
    chains = lines.join_collinear(shuffled, lines.JoinLimits())
    assert len(chains) == 1 and len(chains[0]) == len(pieces)
    v = lines.chain_vertices(shuffled, chains[0])
    # The chain visits the dashes in their order along the line, either way round.
    t = v @ (np.array([40.0, 10.0]) / np.hypot(40.0, 10.0))
    assert np.all(np.diff(t) > 0) or np.all(np.diff(t) < 0)
    assert len(v) == 2 * len(pieces)


@pytest.mark.parametrize("spacing", [3.0, 3.5, 3.75])
def test_parallel_dashed_neighbours_stay_apart(spacing, rng):
    a = _dash_pieces((0.0, 0.0), (40.0, 0.0), rng)
    b = [pc + np.array([1.0, spacing]) for pc in _dash_pieces((0.0, 0.0), (40.0, 0.0), rng)]
    pieces = a + b
    chains = lines.join_collinear(pieces, lines.JoinLimits())
    lab = _partition(chains, len(pieces))
    truth = np.r_[np.zeros(len(a)), np.ones(len(b))]
    assert len(chains) == 2 and ref.same_partition(lab, truth)


def test_join_limits_gap_angle_and_direction_invariance(rng):
    pieces = [
        np.array([[0.0, 0.0], [2.0, 0.0]]),
        np.array([[6.0, 0.0], [8.0, 0.0]]),  # 4 m gap: joins
        np.array([[17.5, 0.0], [19.5, 0.0]]),  # 9.5 m gap: too long
        np.array([[10.0, 2.0], [10.0, 4.0]]),  # perpendicular
        np.array([[12.0, 0.0 + 1.5], [14.0, 1.5]]),  # 1.5 m lateral offset
    ]
    chains = lines.join_collinear(pieces, lines.JoinLimits())
    lab = _partition(chains, len(pieces))
    assert ref.same_partition(lab, np.array([0, 0, 1, 2, 3]))
    flipped = [pc[::-1] for pc in pieces]
    lab2 = _partition(lines.join_collinear(flipped, lines.JoinLimits()), len(pieces))
    assert ref.same_partition(lab, lab2)


def test_join_is_a_path_without_cycles(rng):
    # Random pieces under loose limits: chains must still be simple paths covering every piece.
    pieces = []
    for _ in range(30):
        ang = rng.uniform(0, 2 * math.pi)
        c = rng.uniform(-10, 10, 2)
        d = np.array([math.cos(ang), math.sin(ang)])
        pieces.append(np.stack([c - d, c + d]))
    chains = lines.join_collinear(pieces, lines.JoinLimits(max_angle_deg=40.0, max_lateral=3.0))
    seen = [i for ch in chains for i, _ in ch]
    assert sorted(seen) == list(range(len(pieces)))  # every piece exactly once
    for ch in chains:
        v = lines.chain_vertices(pieces, ch)
        assert len(v) >= 2
