"""Line elements (lane dividers, stop lines): orthogonal least squares, polylines, dash joining.

Host-side NumPy/shapely, float64. These are the final small geometric steps of the pipeline,
run on a few hundred clusters; nothing here enters ``jax.jit``.

Three building blocks, composed by ``irujax.vectorize``:

- ``fit_line``: the orthogonal (total) least-squares line of a point set, the paper's
  "least-squares fitting" made orthogonal so that it does not depend on the axes: the centroid
  and the principal axis of the (weighted) scatter matrix, from an SVD; the segment's ends are
  the extent of the points' projections onto the axis.
- ``fit_polyline``: a polyline for a point set ordered by a 1-D chain parameter ``t`` (arc length
  along the marking). The points are binned along ``t`` into cross-sections whose means form a
  skeleton; Douglas-Peucker (``shapely.simplify``) keeps the skeleton's corners. A straight
  marking comes out as exactly one orthogonal least-squares segment; a bent one as a polyline
  within about ``tolerance`` of it (pieces refitted by ``fit_line`` meeting at their lines'
  intersections, or, across the gaps of a dashed curve, a smoothing spline through the
  skeleton).
- ``join_collinear``: links line pieces end to end into chains (one lane divider painted as
  2 m dashes with 4 m gaps becomes one chain) by a greedy, gap-ordered matching of piece ends
  under gap, lateral-offset and angle limits.
"""

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import shapely
from numpy.typing import ArrayLike
from scipy.interpolate import UnivariateSpline
from scipy.spatial import cKDTree

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""


class LineFit(NamedTuple):
    """An orthogonal least-squares line fit of a point set.

    Attributes:
      center: (2,) the (weighted) centroid.
      direction: (2,) unit principal axis. Its sign is arbitrary unless ``fit_line`` was given
        a reference direction.
      t_min: smallest projection of a point onto the axis, relative to ``center`` (metres).
      t_max: largest projection.
      rms: root-mean-square orthogonal distance of the points from the line (weighted).
      num_points: points fitted.
    """

    center: np.ndarray
    direction: np.ndarray
    t_min: float
    t_max: float
    rms: float
    num_points: int

    @property
    def start(self) -> np.ndarray:
        """(2,) the segment's first end, ``center + t_min * direction``."""
        return self.center + self.t_min * self.direction

    @property
    def end(self) -> np.ndarray:
        """(2,) the segment's last end, ``center + t_max * direction``."""
        return self.center + self.t_max * self.direction

    @property
    def length(self) -> float:
        """Segment length, ``t_max - t_min``."""
        return float(self.t_max - self.t_min)

    @property
    def normal(self) -> np.ndarray:
        """(2,) the unit normal, ``direction`` turned by +90 degrees."""
        return np.array([-self.direction[1], self.direction[0]])


def _as_points(points: ArrayIn, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2), got {p.shape}")
    return p


def _as_weights(weights: ArrayIn | None, n: int) -> np.ndarray:
    if weights is None:
        return np.ones(n)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (n,):
        raise ValueError(f"weights: expected shape ({n},), got {w.shape}")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError("weights: must be finite and >= 0")
    return w


def fit_line(
    points: ArrayIn, weights: ArrayIn | None = None, *, reference: ArrayIn | None = None
) -> LineFit:
    """The orthogonal (total) least-squares line of ``points``.

    With weights ``w_i`` the line minimises ``sum_i w_i * dist(p_i, line)^2``: it passes through
    the weighted centroid ``c`` along the first right-singular vector of ``sqrt(w) * (p - c)``.
    The segment spans the extent of the projections ``(p_i - c) . d`` of all points with a
    positive weight.

    Args:
      points: (N, 2) with N >= 1. One point (or all coincident) gives a zero-length segment
        along +x.
      weights: (N,) non-negative weights (support counts), or None for equal weights.
      reference: (2,) optional direction; the returned ``direction`` is flipped to have a
        non-negative dot product with it.

    >>> f = fit_line([[0.0, 1.0], [1.0, 1.0], [3.0, 1.0]], reference=[1.0, 0.0])
    >>> f.direction.round(6).tolist(), f.start.round(6).tolist(), f.end.round(6).tolist()
    ([1.0, 0.0], [0.0, 1.0], [3.0, 1.0])
    """
    p = _as_points(points)
    n = len(p)
    if n == 0:
        raise ValueError("fit_line: no points")
    w = _as_weights(weights, n)
    wsum = w.sum()
    if not wsum > 0:
        raise ValueError("fit_line: weights sum to zero")
    c = (w[:, None] * p).sum(axis=0) / wsum
    q = p - c
    _, s, vt = np.linalg.svd(np.sqrt(w)[:, None] * q, full_matrices=False)
    if s[0] <= 1e-12:
        d = np.array([1.0, 0.0])
    else:
        d = vt[0] / np.linalg.norm(vt[0])
    if reference is not None and float(np.dot(d, np.asarray(reference, dtype=np.float64))) < 0:
        d = -d
    t = q @ d
    r = q @ np.array([-d[1], d[0]])
    pos = w > 0
    rms = float(np.sqrt((w * r * r).sum() / wsum))
    return LineFit(c, d, float(t[pos].min()), float(t[pos].max()), rms, int(n))


def principal_extent(points: ArrayIn) -> tuple[float, float]:
    """(length, width) of ``points`` along and across their principal axis (full extents).

    >>> principal_extent([[0.0, 0.0], [4.0, 0.0], [2.0, 0.5], [2.0, -0.5]])
    (4.0, 1.0)
    """
    p = _as_points(points)
    f = fit_line(p)
    q = p - f.center
    r = q @ f.normal
    return (float(f.length), float(r.max() - r.min()))


# --------------------------------------------------------------------------------------------
# Polylines
# --------------------------------------------------------------------------------------------


def _line_intersection(
    c1: np.ndarray, d1: np.ndarray, c2: np.ndarray, d2: np.ndarray
) -> np.ndarray | None:
    """Intersection of the lines ``c1 + s d1`` and ``c2 + u d2``, None when (nearly) parallel."""
    det = d1[0] * (-d2[1]) - d1[1] * (-d2[0])
    if abs(det) < math.sin(math.radians(2.0)):
        return None
    rhs = c2 - c1
    s = (rhs[0] * (-d2[1]) - rhs[1] * (-d2[0])) / det
    return c1 + s * d1


def fit_polyline(
    points: ArrayIn,
    t: ArrayIn,
    *,
    bin_length: float = 0.5,
    tolerance: float = 0.08,
    weights: ArrayIn | None = None,
    extend: float = 0.0,
    gap_factor: float = 3.0,
) -> np.ndarray:
    """A least-squares polyline through ``points`` ordered by the chain parameter ``t``.

    1. Bin the points by ``t`` into cells of ``bin_length`` metres; the weighted mean of each
       non-empty bin is a skeleton node (a cross-section centre of the marking).
    2. Douglas-Peucker (``shapely.simplify``, ``tolerance`` metres) keeps the skeleton's
       corners; first and last nodes are always kept.
    3. Straight (two corners): the ``fit_line`` segment of all points, i.e. exactly the
       orthogonal least-squares fit. Bent, with a gap of more than ``gap_factor * bin_length``
       between skeleton nodes (a dashed curve) and at least 5 nodes: the Douglas-Peucker
       polyline of a cubic smoothing spline through the nodes (``scipy.interpolate.
       UnivariateSpline`` on x(t) and y(t), weighted by the points per bin, smoothed to the
       noise level ``tolerance / 2``), which carries the curvature across the gaps where no
       point constrains the line. Bent and dense: each run of bins between two kept corners
       is refitted by ``fit_line``; inner vertices are the intersections of neighbouring
       lines (or, when those are nearly parallel or the intersection lies far from the
       corner, the mean of the corner's projections onto both), which keeps sharp corners.
       The two ends reach the extreme points' positions along ``t``, pushed out by
       ``extend``.

    Args:
      points: (N, 2), N >= 1.
      t: (N,) the position of each point along the marking (e.g. arc length or the projection
        onto a principal axis), metres. Must be monotone along the marking.
      bin_length: cross-section length along ``t``, metres.
      tolerance: Douglas-Peucker tolerance, metres: deviations of the centre line below it are
        treated as straight.
      weights: (N,) optional non-negative point weights.
      extend: metres added at both ends along the end directions (half the point spacing
        when points are grid-cell centroids, which sit half a cell inside a marking's ends).
      gap_factor: node gaps longer than this many bins make a bent line a dashed curve.

    Returns:
      (V, 2) float64 vertices, V >= 2, ordered by increasing ``t``.
    """
    p = _as_points(points)
    n = len(p)
    if n == 0:
        raise ValueError("fit_polyline: no points")
    tt = np.asarray(t, dtype=np.float64).reshape(-1)
    if tt.shape != (n,):
        raise ValueError(f"fit_polyline: t: expected shape ({n},), got {tt.shape}")
    if not bin_length > 0 or not tolerance >= 0:
        raise ValueError("fit_polyline: bin_length must be > 0 and tolerance >= 0")
    w = _as_weights(weights, n)
    keep = w > 0
    p, tt, w = p[keep], tt[keep], w[keep]
    if len(p) == 0:
        raise ValueError("fit_polyline: all weights are zero")

    # 1. Cross-section bins along t -> skeleton nodes (bins are numbered densely in t order).
    raw_bin = np.floor((tt - tt.min()) / bin_length).astype(np.int64)
    occupied, b = np.unique(raw_bin, return_inverse=True)
    k = len(occupied)
    wb = np.bincount(b, weights=w, minlength=k)
    nodes = (
        np.stack(
            [
                np.bincount(b, weights=w * p[:, 0], minlength=k),
                np.bincount(b, weights=w * p[:, 1], minlength=k),
            ],
            axis=1,
        )
        / wb[:, None]
    )
    chord_ref = nodes[-1] - nodes[0] if k > 1 else None

    # 2. Corners of the skeleton (Douglas-Peucker keeps a subset of the nodes, in order).
    if k <= 2:
        corners = list(range(k))
    else:
        simplified = np.asarray(
            shapely.simplify(shapely.linestrings(nodes), tolerance, preserve_topology=False).coords
        )
        corners, j = [], 0
        for v in simplified:
            while j < k and not (nodes[j, 0] == v[0] and nodes[j, 1] == v[1]):
                j += 1
            if j == k:
                break
            corners.append(j)
            j += 1
        if not corners or corners[0] != 0:
            corners.insert(0, 0)
        if corners[-1] != k - 1:
            corners.append(k - 1)
        # A corner's cross-section mixes both arms, so DP often keeps two neighbouring nodes
        # there; a piece must span at least two bins, else its line is meaningless.
        thinned = [corners[0]]
        for c in corners[1:-1]:
            if c - thinned[-1] >= 2:
                thinned.append(c)
        if len(thinned) > 1 and corners[-1] - thinned[-1] < 2:
            thinned.pop()
        corners = thinned + [corners[-1]]

    # 3a. Straight: one orthogonal least-squares segment.
    if len(corners) <= 2:
        ref = chord_ref if chord_ref is not None and np.linalg.norm(chord_ref) > 0 else None
        if ref is None:
            f0 = fit_line(p, w)
            ref = f0.direction
        f = fit_line(p, w, reference=ref)
        verts = np.stack([f.start - extend * f.direction, f.end + extend * f.direction])
        return verts
    # 3b. Bent with gaps (a dashed curve): nothing constrains the line inside a gap, so the
    # curve is continued there by a smoothing spline through the skeleton.
    tn = np.bincount(b, weights=w * tt, minlength=k) / wb
    if k >= 5 and float(np.max(np.diff(tn))) > gap_factor * bin_length:
        return _spline_polyline(tn, nodes, wb, tt, tolerance, bin_length, extend)
    # 3c. Bent and dense: orthogonal least squares per piece, joined at line intersections.
    fits = []
    for a, c in zip(corners[:-1], corners[1:], strict=True):
        sel = (b >= a) & (b <= c)
        fits.append(fit_line(p[sel], w[sel], reference=nodes[c] - nodes[a]))
    verts = [fits[0].start - extend * fits[0].direction]
    reach = 2.0 * tolerance + bin_length
    for i in range(len(fits) - 1):
        corner = nodes[corners[i + 1]]
        f1, f2 = fits[i], fits[i + 1]
        x = _line_intersection(f1.center, f1.direction, f2.center, f2.direction)
        if x is None or np.linalg.norm(x - corner) > reach:
            q1 = f1.center + np.dot(corner - f1.center, f1.direction) * f1.direction
            q2 = f2.center + np.dot(corner - f2.center, f2.direction) * f2.direction
            x = 0.5 * (q1 + q2)
        verts.append(x)
    verts.append(fits[-1].end + extend * fits[-1].direction)
    out = np.asarray(verts)
    # Drop repeated vertices (a piece can collapse when corners are a bin apart).
    step = np.linalg.norm(np.diff(out, axis=0), axis=1)
    keep_v = np.r_[True, step > 1e-9]
    out = out[keep_v]
    if len(out) < 2:
        out = np.stack([out[0], out[0]])
    return out


def _spline_polyline(
    tn: np.ndarray,
    nodes: np.ndarray,
    wb: np.ndarray,
    t: np.ndarray,
    tolerance: float,
    bin_length: float,
    extend: float,
) -> np.ndarray:
    """Douglas-Peucker polyline of the smoothing spline through skeleton nodes (x(t), y(t)).

    Cubic smoothing splines (FITPACK) with weights ``sqrt(n_k) / sigma`` for a node averaging
    ``n_k`` points whose lateral scatter is ``sigma = tolerance / 2``, and the smoothing
    condition ``s = number of nodes`` (residuals at the expected noise level on average).
    """
    sigma = max(0.5 * tolerance, 1e-3)
    wk = np.sqrt(wb) / sigma
    sx = UnivariateSpline(tn, nodes[:, 0], w=wk, k=3, s=float(len(tn)))
    sy = UnivariateSpline(tn, nodes[:, 1], w=wk, k=3, s=float(len(tn)))
    step = min(0.1, bin_length / 5.0)
    ts = np.linspace(tn[0], tn[-1], max(2, int(math.ceil((tn[-1] - tn[0]) / step)) + 1))
    curve = np.stack([sx(ts), sy(ts)], axis=1)
    v = np.asarray(
        shapely.simplify(shapely.linestrings(curve), tolerance, preserve_topology=False).coords
    )
    # The end nodes are bin means; reach out to the extreme points along the end directions.
    d0 = v[0] - v[1]
    d1 = v[-1] - v[-2]
    d0 = d0 / max(float(np.linalg.norm(d0)), 1e-12)
    d1 = d1 / max(float(np.linalg.norm(d1)), 1e-12)
    v[0] = v[0] + (tn[0] - float(t.min()) + extend) * d0
    v[-1] = v[-1] + (float(t.max()) - tn[-1] + extend) * d1
    return v


def polyline_length(vertices: ArrayIn) -> float:
    """Total length of a (V, 2) polyline.

    >>> polyline_length([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])
    6.0
    """
    v = _as_points(vertices, "vertices")
    return float(np.linalg.norm(np.diff(v, axis=0), axis=1).sum())


def distances_to_polyline(points: ArrayIn, vertices: ArrayIn) -> np.ndarray:
    """(N,) Euclidean distance of each point from the polyline (shapely, exact)."""
    p = _as_points(points)
    v = _as_points(vertices, "vertices")
    if len(v) == 1 or polyline_length(v) == 0.0:
        return np.linalg.norm(p - v[0], axis=1)
    return shapely.distance(shapely.linestrings(v), shapely.points(p))


def chain_parameter(points: ArrayIn, vertices: ArrayIn) -> np.ndarray:
    """(N,) arc length along the polyline of each point's closest point (clamped to the ends)."""
    p = _as_points(points)
    v = _as_points(vertices, "vertices")
    if len(v) == 1 or polyline_length(v) == 0.0:
        return np.zeros(len(p))
    return shapely.line_locate_point(shapely.linestrings(v), shapely.points(p))


def signed_offsets(points: ArrayIn, vertices: ArrayIn) -> np.ndarray:
    """(N,) signed distance of each point from the polyline: positive to its left.

    >>> signed_offsets([[1.0, 0.5], [2.0, -0.25]], [[0.0, 0.0], [4.0, 0.0]]).tolist()
    [0.5, -0.25]
    """
    p = _as_points(points)
    v = _as_points(vertices, "vertices")
    if len(v) < 2 or polyline_length(v) == 0.0:
        return np.linalg.norm(p - v[0], axis=1)
    line = shapely.linestrings(v)
    length = line.length
    t = shapely.line_locate_point(line, shapely.points(p))
    h = min(0.05, 0.25 * length)
    q = shapely.get_coordinates(shapely.line_interpolate_point(line, t))
    a = shapely.get_coordinates(shapely.line_interpolate_point(line, np.clip(t - h, 0.0, length)))
    b = shapely.get_coordinates(shapely.line_interpolate_point(line, np.clip(t + h, 0.0, length)))
    tang = b - a
    d = p - q
    side = np.sign(tang[:, 0] * d[:, 1] - tang[:, 1] * d[:, 0])
    return np.where(side < 0, -1.0, 1.0) * np.linalg.norm(d, axis=1)


def end_tangents(
    vertices: ArrayIn, *, tangent_length: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit tangents at the first and last vertex, averaged over ``tangent_length``.

    The first is the direction from the point ``tangent_length`` along the line to the start
    (pointing out of the line's start), the second from ``tangent_length`` before the end to
    the end.

    >>> a, b = end_tangents([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]], tangent_length=1.0)
    >>> a.tolist(), b.tolist()
    ([-1.0, 0.0], [0.0, 1.0])
    """
    v = _as_points(vertices, "vertices")
    length = polyline_length(v)
    if length <= 0:
        return np.array([-1.0, 0.0]), np.array([1.0, 0.0])
    line = shapely.linestrings(v)
    span = min(tangent_length, length)
    a = np.asarray(shapely.get_coordinates(shapely.line_interpolate_point(line, span)))[0]
    b = np.asarray(shapely.get_coordinates(shapely.line_interpolate_point(line, length - span)))[0]
    ua = v[0] - a
    ub = v[-1] - b
    return ua / np.linalg.norm(ua), ub / np.linalg.norm(ub)


# --------------------------------------------------------------------------------------------
# Joining collinear pieces (dashes) into chains
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class JoinLimits:
    """Limits for linking the ends of two line pieces (``join_collinear``).

    Attributes:
      max_gap: largest end-to-end distance, metres (a 4 m dash gap plus shortened dashes).
      max_lateral: largest offset of either end from the other piece's end tangent line,
        metres (neighbouring lane dividers are 3-3.75 m apart).
      max_angle_deg: largest angle between either end tangent and the connecting vector,
        degrees.
      touch_distance: ends closer than this are linked on tangent agreement alone (the
        connecting vector's direction is meaningless), metres.
      touch_angle_deg: tangent agreement needed for touching ends, degrees.
      tangent_length: arc length over which end tangents are averaged, metres.
      min_directed_length: a piece shorter than this has no reliable direction; its own
        tangent is not tested, only the other piece's (two such pieces are never linked).
      long_gap: ends farther apart than ``max_gap`` but at most this far are linked when both
        pieces are directed and *strictly* in line (a dashed divider whose dashes are missed
        over a queued vehicle or at range): ``long_max_angle_deg`` and ``long_max_lateral``
        instead of the looser limits. 0 turns this off.
      long_max_angle_deg: angle limit of such a link, degrees.
      long_max_lateral: lateral-offset limit of such a link, metres.
    """

    max_gap: float = 8.0
    max_lateral: float = 1.0
    max_angle_deg: float = 15.0
    touch_distance: float = 0.5
    touch_angle_deg: float = 45.0
    tangent_length: float = 2.0
    min_directed_length: float = 0.6
    long_gap: float = 0.0
    long_max_angle_deg: float = 3.0
    long_max_lateral: float = 0.3


def _find(parent: list[int], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def join_collinear(pieces: "list[np.ndarray]", limits: JoinLimits) -> list[list[tuple[int, bool]]]:
    """Links line pieces end to end into chains.

    Every piece end is linked to at most one other piece end; chains are paths (no cycles, no
    branches). Candidate links between an end ``A`` (position ``a``, outward tangent ``u``)
    and an end ``B`` (``b``, ``v``) of another piece, with ``c = b - a`` and ``g = |c|``:

    - ``g <= touch_distance``: linked if ``angle(u, -v) <= touch_angle_deg`` and the other
      end lies neither more than ``touch_distance / 2`` beside the end tangent nor more than
      that behind the end;
    - ``g <= max_gap``: ``angle(u, c) <= max_angle``, ``angle(-v, c) <= max_angle``
      (so the tangents turn by at most twice that: a dashed curve of radius R turns by
      ``(dash + gap) / R`` from dash to dash, while each tangent meets the gap at about half
      of it), and the lateral offsets ``|u x c|`` and ``|v x c|`` are at most ``max_lateral``
      (tests of an undirected piece's own tangent are skipped; two undirected pieces are never
      linked);
    - ``max_gap < g <= long_gap``: both pieces directed, both angles within
      ``long_max_angle_deg`` and both lateral offsets within ``long_max_lateral``.

    Candidates are accepted greedily in order of increasing gap (ties: lateral offset, then
    piece index), skipping those whose ends are taken or that would close a cycle. The result
    is deterministic and independent of the pieces' vertex direction.

    Args:
      pieces: (V_i, 2) polylines.
      limits: the link limits.

    Returns:
      Chains, each a list of ``(piece index, reversed)`` in chain order, where ``reversed``
      means the piece's vertices run against the chain. Every piece is in exactly one chain;
      chains are ordered by their smallest piece index, and each starts at the free end with
      the smallest (piece index, end) among its two terminal ends.
    """
    m = len(pieces)
    if m == 0:
        return []
    ends_pos = np.zeros((m, 2, 2))
    ends_dir = np.zeros((m, 2, 2))
    directed = np.zeros(m, dtype=bool)
    for i, v in enumerate(pieces):
        v = _as_points(v, f"pieces[{i}]")
        ta, tb = end_tangents(v, tangent_length=limits.tangent_length)
        ends_pos[i, 0], ends_pos[i, 1] = v[0], v[-1]
        ends_dir[i, 0], ends_dir[i, 1] = ta, tb
        directed[i] = polyline_length(v) >= limits.min_directed_length
    cos_max = math.cos(math.radians(limits.max_angle_deg))
    cos_touch = math.cos(math.radians(limits.touch_angle_deg))

    # All end pairs of different pieces within max_gap (k-d tree), then the tests, vectorized.
    pos = ends_pos.reshape(2 * m, 2)
    tan = ends_dir.reshape(2 * m, 2)
    piece = np.repeat(np.arange(m), 2)
    reach = max(limits.max_gap, limits.long_gap)
    pairs = cKDTree(pos).query_pairs(reach, output_type="ndarray")
    pairs = pairs[piece[pairs[:, 0]] != piece[pairs[:, 1]]]
    ia, ib = pairs[:, 0], pairs[:, 1]
    da, db = directed[piece[ia]], directed[piece[ib]]
    c = pos[ib] - pos[ia]
    g = np.linalg.norm(c, axis=1)
    u, v = tan[ia], tan[ib]
    both = da & db
    facing = np.einsum("ij,ij->i", u, -v)
    touch = g <= limits.touch_distance
    lat_a = np.abs(u[:, 0] * c[:, 1] - u[:, 1] * c[:, 0])
    lat_b = np.abs(v[:, 0] * c[:, 1] - v[:, 1] * c[:, 0])
    # Touching ends: the tangents must agree, and the other end may neither lie beside the
    # piece (a parallel neighbour) nor behind its end (an overlap going back).
    along_a = np.where(da, np.einsum("ij,ij->i", u, c), 0.0)
    along_b = np.where(db, np.einsum("ij,ij->i", -v, c), 0.0)
    side = np.maximum(np.where(da, lat_a, 0.0), np.where(db, lat_b, 0.0))
    half = 0.5 * limits.touch_distance
    ok_touch = (
        touch
        & (da | db)
        & (~both | (facing >= cos_touch))
        & (side <= half)
        & (along_a >= -half)
        & (along_b >= -half)
    )
    ch = c / np.maximum(g, 1e-12)[:, None]
    ok_a = ~da | ((np.einsum("ij,ij->i", u, ch) >= cos_max) & (lat_a <= limits.max_lateral))
    ok_b = ~db | ((np.einsum("ij,ij->i", -v, ch) >= cos_max) & (lat_b <= limits.max_lateral))
    ok_gap = ~touch & (da | db) & ok_a & ok_b & (g <= limits.max_gap)
    if limits.long_gap > limits.max_gap:
        cos_long = math.cos(math.radians(limits.long_max_angle_deg))
        ok_long = (
            (g > limits.max_gap) & both
            & (np.einsum("ij,ij->i", u, ch) >= cos_long) & (np.einsum("ij,ij->i", -v, ch) >= cos_long)
            & (lat_a <= limits.long_max_lateral) & (lat_b <= limits.long_max_lateral)
        )  # fmt: skip
        ok_gap = ok_gap | ok_long
    lateral = np.where(touch, 0.0, np.maximum(np.where(da, lat_a, 0.0), np.where(db, lat_b, 0.0)))
    sel = ok_touch | ok_gap
    # Greedy order: gap, lateral offset, then the (smaller) end index for determinism.
    lo = np.minimum(ia, ib)[sel]
    hi = np.maximum(ia, ib)[sel]
    order = np.lexsort((hi, lo, lateral[sel], g[sel]))
    cands = [(int(lo[o]) // 2, int(lo[o]) % 2, int(hi[o]) // 2, int(hi[o]) % 2) for o in order]

    link = -np.ones((m, 2, 2), dtype=np.int64)  # link[i, e] = (j, ej)
    parent = list(range(m))
    for i, ei, j, ej in cands:
        if link[i, ei, 0] >= 0 or link[j, ej, 0] >= 0:
            continue
        ri, rj = _find(parent, i), _find(parent, j)
        if ri == rj:
            continue
        parent[ri] = rj
        link[i, ei] = (j, ej)
        link[j, ej] = (i, ei)

    # Walk the chains from their terminal pieces.
    seen = np.zeros(m, dtype=bool)
    chains = []
    roots = [_find(parent, k) for k in range(m)]
    members: dict[int, list[int]] = {}
    for k, r in enumerate(roots):
        members.setdefault(r, []).append(k)
    for i in range(m):
        if seen[i]:
            continue
        # Start at a free end of i's chain (a path has exactly two).
        terminals = [(k, e) for k in members[roots[i]] for e in (0, 1) if link[k, e, 0] < 0]
        start_piece, start_end = min(terminals)
        chain = []
        k, e_in = start_piece, start_end
        while True:
            seen[k] = True
            # Entering piece k at end e_in: it runs forward if e_in is its first vertex.
            chain.append((int(k), bool(e_in == 1)))
            e_out = 1 - e_in
            nxt = link[k, e_out]
            if nxt[0] < 0:
                break
            k, e_in = int(nxt[0]), int(nxt[1])
        chains.append(chain)
    return chains


def chain_vertices(pieces: "list[np.ndarray]", chain: list[tuple[int, bool]]) -> np.ndarray:
    """The (V, 2) polyline through a chain's pieces in order (gaps bridged straight)."""
    parts = []
    for k, rev in chain:
        v = _as_points(pieces[k], f"pieces[{k}]")
        parts.append(v[::-1] if rev else v)
    out = np.concatenate(parts, axis=0)
    step = np.linalg.norm(np.diff(out, axis=0), axis=1)
    return out[np.r_[True, step > 1e-9]]
