"""The line classes: clusters of lane-divider and stop-line points -> polylines and segments.

Steps 2 and 3 of ``irujax.vectorize.vector_map``: each cluster becomes a piece (a polyline,
straight for stop lines; too wide: split and re-clustered; not elongated: dropped), pieces are
joined into chains (dashes of a divider, fragments of a stop line), each chain is refitted over
all its points and split into dashed and solid runs; the confidence of a line element is the
product of its support, count and fit factors.
"""

import dataclasses
import math

import numpy as np

from irujax.types import MapClass
from irujax.vectorize import lines
from irujax.vectorize.clusters import euclidean_clusters
from irujax.vectorize.params import VectorizeParams


@dataclasses.dataclass
class _Piece:
    index: np.ndarray  # indices into the class's point arrays
    vertices: np.ndarray  # (V, 2)


def _confidence_line(
    n: int, support_mean: float | None, rms: float, nominal_width: float, params: VectorizeParams
) -> float:
    f_support = (
        1.0 if support_mean is None else 1.0 - math.exp(-support_mean / params.support_scale)
    )
    f_count = 1.0 - math.exp(-n / params.count_scale)
    excess = math.sqrt(max(0.0, rms * rms - nominal_width**2 / 12.0))
    f_fit = math.exp(-((excess / params.fit_scale) ** 2))
    return float(min(1.0, max(0.0, f_support * f_count * f_fit)))


def _cluster_pieces(
    pts: np.ndarray,
    index: np.ndarray,
    params: VectorizeParams,
    *,
    straight: bool,
    max_width: float,
    dropped: dict[str, int],
    depth: int = 0,
) -> list[_Piece]:
    """A cluster -> line pieces (split while too wide; blobs dropped)."""
    f = lines.fit_line(pts)
    if straight:
        verts = np.stack([f.start, f.end])
    else:
        t = (pts - f.center) @ f.direction
        verts = lines.fit_polyline(
            pts, t, bin_length=params.bin_length, tolerance=params.polyline_tolerance
        )
    d = lines.distances_to_polyline(pts, verts)
    width = 2.0 * float(np.quantile(d, 0.9))
    if width > max_width:
        if straight or depth >= 4 or len(pts) < 2 * params.min_cluster_size:
            dropped["too_wide"] = dropped.get("too_wide", 0) + 1
            return []
        t = (pts - f.center) @ f.direction
        half = t <= np.median(t)
        return _recluster_sides(
            pts, index, (half, ~half), params, straight=straight, max_width=max_width,
            dropped=dropped, depth=depth,
        )  # fmt: skip
    if not straight and depth < 4:
        sides = _parallel_split(pts, verts, params)
        if sides is not None:
            return _recluster_sides(
                pts, index, sides, params, straight=straight, max_width=max_width,
                dropped=dropped, depth=depth,
            )  # fmt: skip
    length = lines.polyline_length(verts)
    if length / max(width, params.point_spacing) < params.line_min_elongation:
        dropped["not_elongated"] = dropped.get("not_elongated", 0) + 1
        return []
    return [_Piece(index, verts)]


def _recluster_sides(
    pts: np.ndarray,
    index: np.ndarray,
    sides: "tuple[np.ndarray, np.ndarray]",
    params: VectorizeParams,
    *,
    straight: bool,
    max_width: float,
    dropped: dict[str, int],
    depth: int,
) -> list[_Piece]:
    """The pieces of a cluster cut in two: each side (a boolean mask over ``pts``) is
    re-clustered and every sub-cluster goes back through ``_cluster_pieces`` one level deeper.
    """
    out: list[_Piece] = []
    for side in sides:
        sub = pts[side]
        lab = euclidean_clusters(sub, eps=params.eps, min_cluster_size=params.min_cluster_size)
        for c in range(int(lab.max()) + 1 if len(lab) else 0):
            m = lab == c
            out += _cluster_pieces(
                sub[m], index[side][m], params, straight=straight, max_width=max_width,
                dropped=dropped, depth=depth + 1,
            )  # fmt: skip
    return out


def _parallel_split(
    pts: np.ndarray, verts: np.ndarray, params: VectorizeParams
) -> "tuple[np.ndarray, np.ndarray] | None":
    """Masks of the two lines of a double line (parallel markings in one cluster), or None.

    The cross-section is the set of signed offsets ``r`` of the points from the cluster's
    centre line. Its density is counted in a window one point spacing wide (a grid-aligned
    band then has one row of cells in every window: flat), slid between the 20th and 80th
    percentiles of ``r``. The cluster is two lines when the cross-section spans at least
    twice the nominal divider width and the density there falls to at most
    ``parallel_valley_ratio`` of its peak on either side; the cut is at the valley.
    """
    r = lines.signed_offsets(pts, verts)
    lo, hi = np.quantile(r, [0.02, 0.98])
    if hi - lo < 2.0 * params.divider_nominal_width:
        return None
    a, b = np.quantile(r, [0.2, 0.8])
    h = 0.5 * params.point_spacing
    rs = np.sort(r)
    cs = np.arange(lo + h, hi - h + 1e-9, 0.1 * params.point_spacing)
    if len(cs) < 3:
        return None
    dens = np.searchsorted(rs, cs + h) - np.searchsorted(rs, cs - h)
    inner = np.flatnonzero((cs >= a) & (cs <= b))
    if len(inner) == 0:
        return None
    i = int(inner[np.argmin(dens[inner])])
    left_peak, right_peak = dens[: i + 1].max(), dens[i:].max()
    if dens[i] > params.parallel_valley_ratio * min(left_peak, right_peak):
        return None
    left = r > cs[i]
    return left, ~left


def _style_runs(
    pieces: list[_Piece], chain: list[tuple[int, bool]], params: VectorizeParams
) -> list[tuple[list[tuple[int, bool]], str]]:
    """Splits a divider chain into dashed and solid runs.

    Consecutive pieces less than ``dash_min_gap`` apart form one stroke (a line broken into
    fragments by sparse sampling is still one stroke). Strokes up to ``dash_max_length`` are
    dashes; two or more consecutive dashes form a dashed run; everything else (solid strokes,
    and a lone short stroke beside them, such as a partly hidden solid line) a solid run.
    """
    n = len(chain)
    ends = []
    for k, rev in chain:
        v = pieces[k].vertices
        ends.append((v[-1], v[0]) if rev else (v[0], v[-1]))
    stroke = [0] * n
    for i in range(1, n):
        gap = float(np.linalg.norm(ends[i][0] - ends[i - 1][1]))
        stroke[i] = stroke[i - 1] + (1 if gap >= params.dash_min_gap else 0)
    num = stroke[-1] + 1
    length = np.zeros(num)
    first = [None] * num
    last = [None] * num
    for i in range(n):
        s_ = stroke[i]
        first[s_] = ends[i][0] if first[s_] is None else first[s_]
        last[s_] = ends[i][1]
    for s_ in range(num):
        length[s_] = float(np.linalg.norm(last[s_] - first[s_]))
    short = length <= params.dash_max_length
    dashed_stroke = np.zeros(num, dtype=bool)
    i = 0
    while i < num:
        j = i
        while j < num and short[j]:
            j += 1
        if j - i >= 2:
            dashed_stroke[i:j] = True
        i = max(j, i + 1)
    dashed = [bool(dashed_stroke[stroke[i]]) for i in range(n)]
    runs, start = [], 0
    for k in range(1, n + 1):
        if k == n or dashed[k] != dashed[start]:
            runs.append((chain[start:k], "dashed" if dashed[start] else "solid"))
            start = k
    return runs


def _join_straight(
    pieces: list[_Piece], pts: np.ndarray, params: VectorizeParams
) -> list[list[tuple[int, bool]]]:
    """Groups stop-line pieces that lie on one line.

    Pieces whose nearest ends are at most ``stop_line_join_max_gap`` apart are merged greedily
    (nearest first) when the orthogonal least-squares line of the merged points is no wider
    than the wider group plus ``stop_line_join_max_lateral`` (width = 2 x the 90th percentile
    of the residuals). Unlike tangent tests this does not trust a short fragment's own
    direction, which at a LiDAR ring's crossing runs along the ring, not along the marking.
    """
    m = len(pieces)
    if m == 0:
        return []

    def width(idx: np.ndarray) -> float:
        q = pts[idx]
        f = lines.fit_line(q)
        return 2.0 * float(np.quantile(np.abs((q - f.center) @ f.normal), 0.9))

    cands = []
    for i in range(m):
        for j in range(i + 1, m):
            vi, vj = pieces[i].vertices, pieces[j].vertices
            g = min(float(np.linalg.norm(a - b)) for a in (vi[0], vi[-1]) for b in (vj[0], vj[-1]))
            if g <= params.stop_line_join_max_gap:
                cands.append((g, i, j))
    cands.sort()
    group = list(range(m))
    members = {i: [i] for i in range(m)}
    widths = {i: width(pieces[i].index) for i in range(m)}
    for _, i, j in cands:
        gi, gj = group[i], group[j]
        if gi == gj:
            continue
        idx = np.concatenate([pieces[k].index for k in members[gi] + members[gj]])
        w = width(idx)
        if w > max(widths[gi], widths[gj]) + params.stop_line_join_max_lateral:
            continue
        members[gi] += members.pop(gj)
        for k in members[gi]:
            group[k] = gi
        widths[gi] = w
        widths.pop(gj)
    return [[(k, False) for k in sorted(ks)] for _, ks in sorted(members.items())]


def line_elements(
    pts: np.ndarray,
    labels: np.ndarray,
    support: np.ndarray | None,
    cls: MapClass,
    params: VectorizeParams,
    dropped: dict[str, int],
) -> list[dict]:
    straight = cls == MapClass.STOP_LINE
    max_width = params.stop_line_max_width if straight else params.line_max_width
    limits = params.divider_limits()
    min_length = params.stop_line_min_length if straight else params.divider_min_length
    extend = 0.5 * params.point_spacing

    # Clusters big and long enough are pieces; the rest (and unclustered points) are pooled
    # and clustered again at sparse_eps: a marking running along the range is hit only on the
    # LiDAR's rings, 0.4-0.9 m apart, and falls apart into fragments of a ring or two at eps.
    pieces: list[_Piece] = []
    pool = [np.flatnonzero(labels < 0)]
    for c in np.unique(labels[labels >= 0]):
        idx = np.flatnonzero(labels == c)
        if len(idx) < params.min_cluster_size or (
            lines.principal_extent(pts[idx])[0] < params.sparse_min_length
        ):
            pool.append(idx)
            continue
        pieces += _cluster_pieces(
            pts[idx], idx, params, straight=straight, max_width=max_width, dropped=dropped
        )
    pool_idx = np.sort(np.concatenate(pool))
    if len(pool_idx):
        lab2 = euclidean_clusters(pts[pool_idx], eps=params.sparse_eps, min_cluster_size=1)
        for c in range(int(lab2.max()) + 1):
            idx = pool_idx[lab2 == c]
            if len(idx) < params.min_cluster_size:
                dropped["small"] = dropped.get("small", 0) + 1
                continue
            pieces += _cluster_pieces(
                pts[idx], idx, params, straight=straight, max_width=max_width, dropped=dropped
            )
    if straight:
        chains = _join_straight(pieces, pts, params)
    else:
        chains = lines.join_collinear([pc.vertices for pc in pieces], limits)
    runs: list[tuple[list[tuple[int, bool]], str]] = []
    for chain in chains:
        runs += [(chain, "solid")] if straight else _style_runs(pieces, chain, params)

    out = []
    for chain, style in runs:
        idx = np.concatenate([pieces[k].index for k, _ in chain])
        cp = pts[idx]
        w = None if support is None else support[idx]
        if straight:
            f = lines.fit_line(cp, w)
            verts = np.stack([f.start - extend * f.direction, f.end + extend * f.direction])
        else:
            skel = lines.chain_vertices([pc.vertices for pc in pieces], chain)
            t = lines.chain_parameter(cp, skel)
            verts = lines.fit_polyline(
                cp, t, bin_length=params.bin_length, tolerance=params.polyline_tolerance,
                weights=w, extend=extend,
            )  # fmt: skip
        length = lines.polyline_length(verts)
        if length < min_length:
            dropped["short"] = dropped.get("short", 0) + 1
            continue
        d = lines.distances_to_polyline(cp, verts)
        if w is None:
            rms = float(np.sqrt(np.mean(d * d)))
        else:
            rms = float(np.sqrt(np.sum(w * d * d) / max(float(w.sum()), 1e-12)))
        s_mean = None if support is None else float(np.mean(support[idx]))
        nominal = params.stop_line_nominal_width if straight else params.divider_nominal_width
        conf = _confidence_line(len(idx), s_mean, rms, nominal, params)
        if np.linalg.norm(verts[-1]) < np.linalg.norm(verts[0]):
            verts = verts[::-1]
        attrs = {
            "num_points": int(len(idx)),
            "support": float(len(idx) if support is None else support[idx].sum()),
            "rms": rms,
            "width": 2.0 * float(np.quantile(d, 0.9)),
            "length": float(length),
            "pieces": len(chain),
        }
        if not straight:
            attrs["style"] = style
        out.append({"cls": cls, "points": verts, "confidence": conf, "attributes": attrs})
    return out
