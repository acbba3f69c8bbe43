"""float64 references for the dense stages (``irujax.{ground,project,bev,outliers,cluster}``).

Each function is the plainest correct statement of what the stage computes: loops or
``np.add.at`` for scatters, ``scipy.spatial.cKDTree`` for neighbours, ``np.linalg.svd`` for
plane fits, ``scipy.sparse.csgraph.connected_components`` for clusters. No tricks, no speed.

Float32 boundary cases: the stages compute in float32, so a point within float32 rounding of a
cell edge, pixel edge, inlier band or link distance may fall either way. The ``*_margin``
helpers return, per point, how far (in the relevant unit) it is from such an edge, so tests can
exclude or construct around the ambiguous ones.
"""

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

# --------------------------------------------------------------------------------------------
# BEV gridding
# --------------------------------------------------------------------------------------------


def cell_indices(points, valid, x_min, y_min, cell, nx, ny):
    """(N, 2) int64 cell (i, j) (-1 if not inside) and (N,) bool inside, in float64."""
    p = np.asarray(points, np.float64)
    fi = np.floor((p[:, 0] - x_min) / cell)
    fj = np.floor((p[:, 1] - y_min) / cell)
    inside = np.asarray(valid, bool) & (fi >= 0) & (fi < nx) & (fj >= 0) & (fj < ny)
    ij = np.where(inside[:, None], np.stack([fi, fj], 1), -1).astype(np.int64)
    return ij, inside


def cell_edge_margin(points, x_min, y_min, cell):
    """Distance (metres) from each point to the nearest cell edge line in x or y."""
    p = np.asarray(points, np.float64)
    fx = (p[:, 0] - x_min) / cell
    fy = (p[:, 1] - y_min) / cell
    mx = np.abs(fx - np.round(fx)) * cell
    my = np.abs(fy - np.round(fy)) * cell
    return np.minimum(mx, my)


def scatter_sum(points, values, valid, x_min, y_min, cell, nx, ny):
    """Per-cell sum (float64) and count (int64) with ``np.add.at``."""
    ij, inside = cell_indices(points, valid, x_min, y_min, cell, nx, ny)
    s = np.zeros((nx, ny))
    n = np.zeros((nx, ny), np.int64)
    np.add.at(s, (ij[inside, 0], ij[inside, 1]), np.asarray(values, np.float64)[inside])
    np.add.at(n, (ij[inside, 0], ij[inside, 1]), 1)
    return s, n


def bev_accumulate(points, intensity, valid, camera_class, x_min, y_min, cell, nx, ny, num_classes):
    """All ``BevState`` fields for a flat list of points (any number of frames concatenated)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    inten = np.asarray(intensity, np.float64).reshape(-1)
    valid = np.asarray(valid, bool).reshape(-1)
    cls = np.asarray(camera_class).reshape(-1)
    ij, inside = cell_indices(p, valid, x_min, y_min, cell, nx, ny)
    i, j = ij[inside, 0], ij[inside, 1]
    out = {}
    for name, vals in (
        ("sum_intensity", inten),
        ("sum_dx", p[:, 0] - (x_min + ij[:, 0] * cell)),
        ("sum_dy", p[:, 1] - (y_min + ij[:, 1] * cell)),
        ("sum_z", p[:, 2]),
    ):
        a = np.zeros((nx, ny))
        np.add.at(a, (i, j), vals[inside])
        out[name] = a
    n = np.zeros((nx, ny), np.int64)
    np.add.at(n, (i, j), 1)
    out["count"] = n
    votes = np.zeros((nx, ny, num_classes), np.int64)
    seen = inside & (cls >= 0) & (cls < num_classes)
    np.add.at(votes, (ij[seen, 0], ij[seen, 1], cls[seen]), 1)
    out["votes"] = votes
    return out


def lookup_cells(cell_map, points, valid, x_min, y_min, cell):
    nx, ny = cell_map.shape
    ij, inside = cell_indices(points, valid, x_min, y_min, cell, nx, ny)
    out = np.full(len(ij), -1, np.int64)
    out[inside] = cell_map[ij[inside, 0], ij[inside, 1]]
    return out


# --------------------------------------------------------------------------------------------
# Projection
# --------------------------------------------------------------------------------------------


def project_points(points, valid, P, width, height, near):
    """float64 (uv, visible, w) with the stage's rules (u = u'/w, visible if w > near, in image)."""
    p = np.asarray(points, np.float64)
    h = np.c_[p, np.ones(len(p))] @ np.asarray(P, np.float64).T
    w = h[:, 2]
    front = np.asarray(valid, bool) & (w > near)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(front, h[:, 0] / np.where(front, w, 1.0), -1.0)
        v = np.where(front, h[:, 1] / np.where(front, w, 1.0), -1.0)
    visible = front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    return np.stack([u, v], 1), visible, w


def pixel_edge_margin(uv):
    """Distance (pixels) from each (u, v) to the nearest integer line."""
    f = np.asarray(uv, np.float64)
    return np.min(np.abs(f - np.round(f)), axis=1)


def lookup_classes(class_map, uv, visible):
    out = np.full(len(uv), -1, np.int64)
    vis = np.asarray(visible, bool)
    col = np.floor(uv[vis, 0]).astype(np.int64)
    row = np.floor(uv[vis, 1]).astype(np.int64)
    out[vis] = class_map[row, col]
    return out


# --------------------------------------------------------------------------------------------
# Planes / RANSAC
# --------------------------------------------------------------------------------------------


def plane_inlier_counts(points, valid, planes, threshold):
    """(H,) counts of valid points with |a x + b y + c z + d| <= threshold, in float64."""
    p = np.asarray(points, np.float64)[np.asarray(valid, bool)]
    pl = np.asarray(planes, np.float64)
    out = np.zeros(len(pl), np.int64)
    for h, (a, b, c, d) in enumerate(pl):
        out[h] = np.count_nonzero(np.abs(p @ np.array([a, b, c]) + d) <= threshold)
    return out


def plane_distance_margin(points, planes, threshold):
    """(H, N) | |dist| - threshold |: how far each point is from each band's edge (metres)."""
    p = np.asarray(points, np.float64)
    pl = np.asarray(planes, np.float64)
    dist = np.abs(p @ pl[:, :3].T + pl[:, 3])
    return np.abs(dist - threshold).T


def plane_through(p0, p1, p2):
    """Unit-normal plane through three points, oriented c >= 0 (float64)."""
    n = np.cross(p1 - p0, p2 - p0)
    n = n / np.linalg.norm(n)
    if n[2] < 0:
        n = -n
    return np.r_[n, -n @ p0]


def fit_plane_svd(points):
    """Total-least-squares plane ``[a, b, c, d]`` (c >= 0) through (M, 3) points, via SVD."""
    p = np.asarray(points, np.float64)
    c = p.mean(0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[-1]
    if n[2] < 0:
        n = -n
    return np.r_[n, -n @ c]


def ransac_ground(points, valid, triples, threshold, max_tilt_deg, refine_iterations):
    """The ground stage's algorithm in float64 given the sampled index triples.

    Returns ``(plane, inliers, counts)`` with counts -1 for discarded hypotheses.
    """
    p = np.asarray(points, np.float64)
    valid = np.asarray(valid, bool)
    cos_tilt = np.cos(np.radians(max_tilt_deg))
    counts = np.full(len(triples), -1, np.int64)
    planes = np.zeros((len(triples), 4))
    if valid.sum() >= 3:
        for h, (i, j, k) in enumerate(triples):
            e1, e2 = p[j] - p[i], p[k] - p[i]
            raw = np.linalg.norm(np.cross(e1, e2))
            if not raw > 1e-4 * np.linalg.norm(e1) * np.linalg.norm(e2):
                continue
            planes[h] = plane_through(p[i], p[j], p[k])
            if planes[h, 2] < cos_tilt:
                continue
            counts[h] = plane_inlier_counts(p, valid, planes[h : h + 1], threshold)[0]
    if counts.max(initial=-1) < 0:
        return np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(len(p), bool), counts
    plane = planes[int(np.argmax(counts))]
    inl = valid & (np.abs(p @ plane[:3] + plane[3]) <= threshold)
    for _ in range(refine_iterations):
        if inl.sum() >= 3:
            plane = fit_plane_svd(p[inl])
        inl = valid & (np.abs(p @ plane[:3] + plane[3]) <= threshold)
    return plane, inl, counts


# --------------------------------------------------------------------------------------------
# k-NN and statistical outlier removal (Open3D's rules)
# --------------------------------------------------------------------------------------------


def knn_mean_distances(points, valid, k):
    """(N,) mean distance to the min(k, n) nearest valid points, self included; 0 if invalid."""
    p = np.asarray(points, np.float64)
    valid = np.asarray(valid, bool)
    out = np.zeros(len(p))
    q = p[valid]
    if len(q) == 0:
        return out
    kk = min(k, len(q))
    d, _ = cKDTree(q).query(q, k=kk)
    d = np.asarray(d).reshape(len(q), kk)
    out[valid] = d.mean(axis=1)
    return out


def sor_open3d(points, valid, nb_neighbors, std_ratio):
    """Open3D's ``RemoveStatisticalOutliers`` on the valid points, as a keep mask.

    Returns ``(keep, mean_distance, threshold)``.
    """
    valid = np.asarray(valid, bool)
    m = knn_mean_distances(points, valid, nb_neighbors)
    n = int(valid.sum())
    keep = np.zeros(len(valid), bool)
    if n == 0:
        return keep, m, np.nan
    pos = valid & (m > 0)
    mu = m[pos].sum() / n
    sq = ((m[pos] - mu) ** 2).sum()
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.sqrt(np.float64(sq) / np.float64(n - 1))
    thr = mu + std_ratio * sigma
    keep = pos & (m < thr)
    return keep, m, thr


# --------------------------------------------------------------------------------------------
# Clustering
# --------------------------------------------------------------------------------------------


def euclidean_clusters(points, valid, eps, min_points):
    """Connected components of the ``<= eps`` graph (cKDTree.query_pairs), small ones -> -1.

    Clusters are numbered 0.. in the order of their smallest point index.
    Returns ``(labels, num_clusters)``.
    """
    p = np.asarray(points, np.float64)
    valid = np.asarray(valid, bool)
    labels = np.full(len(p), -1, np.int64)
    idx = np.flatnonzero(valid)
    if len(idx) == 0:
        return labels, 0
    pairs = cKDTree(p[idx]).query_pairs(eps, output_type="ndarray").reshape(-1, 2)
    m = len(idx)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    next_id = 0
    mapping = {}
    for r, c in enumerate(comp):  # r ascending = smallest original index first
        if sizes[c] < min_points:
            continue
        if c not in mapping:
            mapping[c] = next_id
            next_id += 1
        labels[idx[r]] = mapping[c]
    return labels, next_id


def ambiguous_pairs(points, valid, eps, edge):
    """(M, 2) indices (into ``points``) of valid pairs with | |p_i - p_j| - eps | <= edge."""
    idx = np.flatnonzero(np.asarray(valid, bool))
    p = np.asarray(points, np.float64)[idx]
    if len(p) < 2:
        return np.zeros((0, 2), np.int64)
    tree = cKDTree(p)
    hi = tree.query_pairs(eps + edge, output_type="ndarray").reshape(-1, 2)
    d = np.linalg.norm(p[hi[:, 0]] - p[hi[:, 1]], axis=1)
    return idx[hi[np.abs(d - eps) <= edge]]


def pair_distance_margin(points, valid, eps):
    """Smallest | |p_i - p_j| - eps | over valid pairs (metres); inf if there is none near eps."""
    p = np.asarray(points, np.float64)[np.asarray(valid, bool)]
    if len(p) < 2:
        return np.inf
    tree = cKDTree(p)
    lo = tree.query_pairs(eps * (1 - 1e-3), output_type="ndarray")
    hi = tree.query_pairs(eps * (1 + 1e-3), output_type="ndarray")
    if len(hi) == len(lo):
        return np.inf
    d = np.linalg.norm(p[hi[:, 0]] - p[hi[:, 1]], axis=1)
    return float(np.min(np.abs(d - eps)))


# --------------------------------------------------------------------------------------------
# Ring-contrast BEV input
# --------------------------------------------------------------------------------------------


def ring_contrast_features(mean_intensity, occupied, mean_z, x_centres, y_centres, *,
                           ring_width, bins, floor, min_cells, spread, contrast_range,
                           contrast_scale, height_scale, trims, seed_quantile, asphalt_cut,
                           level_kind="median"):
    """float64 loops over rings: ``irujax.stages.ring_contrast``'s definition, stated plainly."""
    mean = np.asarray(mean_intensity, np.float64)
    occ = np.asarray(occupied, bool)
    z = np.asarray(mean_z, np.float64)
    X, Y = np.meshgrid(np.asarray(x_centres, np.float64), np.asarray(y_centres, np.float64),
                       indexing="ij")
    ring = np.floor(np.hypot(X, Y) / ring_width).astype(int)
    num_rings = ring.max() + 1
    log_min = np.log(floor)
    width = -log_min / bins
    L = np.log(np.clip(mean, floor, 1.0))
    b = np.clip(np.floor((L - log_min) / width), 0, bins - 1).astype(int)

    def quantile(h, target):
        """Log intensity where the cumulative histogram ``h`` reaches ``target`` (linear in
        the bin)."""
        cdf = np.cumsum(h)
        mbin = int(np.argmax(cdf >= target)) if h.sum() > 0 else 0
        below = cdf[mbin - 1] if mbin > 0 else 0.0
        frac = np.clip((target - below) / max(h[mbin], 1e-9), 0, 1)
        return log_min + (mbin + frac) * width

    hist = np.zeros((num_rings, bins))
    for r in range(num_rings):
        m = occ & (ring == r)
        hist[r] = np.bincount(b[m], minlength=bins)
    level = np.zeros(num_rings)
    chosen = np.zeros_like(hist)
    for r in range(num_rings):
        for k in spread:
            h = hist[max(0, r - k): r + k + 1].sum(axis=0)
            if h.sum() >= min_cells:
                break
        chosen[r] = h
        if level_kind == "median":
            level[r] = quantile(h, 0.5 * h.sum())
        else:  # "road": the seed quantile, then the median of the bins whose centre lies
            # below seed + asphalt_cut
            seed = quantile(h, seed_quantile * h.sum())
            centres = log_min + (np.arange(bins) + 0.5) * width
            road = np.where(centres < seed + asphalt_cut, h, 0.0)
            level[r] = quantile(road, 0.5 * road.sum())
    out = np.zeros(mean.shape + (4,))
    # trimmed least-squares plane z = a x + b y + c over occupied cells
    z0 = z[occ].mean() if occ.any() else 0.0

    def fit(keep):
        A = np.c_[X[keep], Y[keep], np.ones(keep.sum())]
        coef = np.linalg.lstsq(A, z[keep] - z0, rcond=None)[0]
        return (z - z0) - (coef[0] * X + coef[1] * Y + coef[2])

    res = fit(occ)
    for t in trims:
        res = fit(occ & (np.abs(res) <= t))
    for i, j in zip(*np.nonzero(occ)):
        r, bb = ring[i, j], b[i, j]
        h = chosen[r]
        total = h.sum()
        rank = (h[:bb].sum() + 0.5 * h[bb]) / total
        c = np.clip(L[i, j] - level[r], *contrast_range) / contrast_scale
        out[i, j] = [c, rank, 1.0, np.clip(res[i, j] / height_scale, -1, 1)]
    return out


# --------------------------------------------------------------------------------------------
# Paint completion
# --------------------------------------------------------------------------------------------


def _components(mask, connectivity):
    """scipy.ndimage.label of ``mask``: (labels 1..n, 0 outside, n)."""
    from scipy import ndimage

    structure = np.ones((3, 3)) if connectivity == 8 else None
    return ndimage.label(mask, structure=structure)


def component_min_index(mask, connectivity):
    """Per cell of ``mask``, the smallest flat index of its component; -1 outside."""
    lab, n = _components(mask, connectivity)
    flat = np.arange(mask.size).reshape(mask.shape)
    mins = np.full(n + 1, -1)
    for k in range(1, n + 1):
        mins[k] = flat[lab == k].min()
    return np.where(mask, mins[lab], -1)


def _principal(px, py):
    """(major axis angle in [0, pi), extent along it, 4 sqrt(smaller eigenvalue))."""
    P = np.stack([px, py], 1).astype(np.float64)
    P = P - P.mean(0)
    w, v = np.linalg.eigh(P.T @ P / len(P))
    major = v[:, 1]
    t = P @ major
    return np.arctan2(major[1], major[0]) % np.pi, t.max() - t.min(), 4 * np.sqrt(max(w[0], 0))


def paint_complete(cls, features, x_centres, y_centres, *, min_contrast, max_height,
                   contrast_scale, height_scale, bridge_one_from, bridge_two_from,
                   min_seed_cells, min_seed_fraction, max_rival_fraction, bar_min_cells,
                   bar_min_length, bar_min_elongation, direction_min_length,
                   direction_tolerance_deg, divider_clearance, divider_min_cells,
                   divider_min_length, divider_max_width, divider_min_elongation,
                   missed_dividers=True, fill_classes=(1, 2, 3)):
    """``irujax.stages.paint.complete`` with scipy.ndimage components and per-component
    ``np.linalg.eigh`` in float64; road directions compared as angles (no histogram)."""
    from scipy import ndimage

    cls = np.array(cls, np.int64)
    f = np.asarray(features, np.float64)
    X, Y = np.meshgrid(np.asarray(x_centres, np.float64), np.asarray(y_centres, np.float64),
                       indexing="ij")
    paint = (f[..., 2] > 0) & (f[..., 0] * contrast_scale >= np.log(min_contrast)) & (
        np.abs(f[..., 3] * height_scale) <= max_height)
    cross = ndimage.generate_binary_structure(2, 1)
    r = np.hypot(X, Y)
    grown = paint.copy()
    for lo, k in ((bridge_one_from, 1), (bridge_two_from, 2)):
        grown |= ndimage.binary_dilation(paint, cross, iterations=k) & (r >= lo)
    lab, n = _components(grown, 8)
    new = cls.copy()
    for k in range(1, n + 1):
        p = (lab == k) & paint
        votes = np.array([np.sum(p & (cls == c)) for c in (1, 2, 3)], np.float64)
        lead, best = votes.max(), 1 + int(np.argmax(votes))
        rival = np.sort(votes)[-2]
        if (lead >= min_seed_cells and lead >= min_seed_fraction * p.sum()
                and rival <= max_rival_fraction * lead and best in fill_classes):
            new[p & (cls == 0)] = best
    cls = new
    if not missed_dividers:
        return cls
    directions = []
    for c, cells in ((3, (cls == 3) & paint), (1, cls == 1)):
        clab, cn = _components(cells, 8)
        for k in range(1, cn + 1):
            m = clab == k
            theta, length, width = _principal(X[m], Y[m])
            if c == 3:
                if (m.sum() >= bar_min_cells and length >= bar_min_length
                        and length >= bar_min_elongation * max(width, 0.1)):
                    directions.append(theta)
            elif length >= direction_min_length:
                directions.append(theta)
    near_label = ndimage.binary_dilation(cls > 0, cross, iterations=divider_clearance) \
        if divider_clearance > 0 else cls > 0
    llab, ln = _components(grown & ~near_label, 8)
    out = cls.copy()
    for k in range(1, ln + 1):
        m = (llab == k) & paint
        if m.sum() < max(divider_min_cells, 1):
            continue
        theta, length, width = _principal(X[m], Y[m])
        if not (length >= divider_min_length and width <= divider_max_width
                and length >= divider_min_elongation * max(width, 0.1)):
            continue
        if directions:
            d = np.abs((np.asarray(directions) - theta + np.pi / 2) % np.pi - np.pi / 2)
            if np.degrees(d.min()) > direction_tolerance_deg:
                continue
        out[m] = 1
    return out
