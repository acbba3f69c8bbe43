"""The mapping pipeline's geometric path in plain NumPy/SciPy: the speed baseline.

Same steps and parameters as ``irujax.pipeline`` (``PipelineConfig``), written the way a
careful NumPy user would: per frame RANSAC with vectorised inlier counting, projection with a
matmul, nearest-pixel lookup by fancy indexing, gridding with ``np.bincount``, camera votes,
the LiDAR intensity gate with ``scipy.ndimage.uniform_filter``, statistical outlier removal
with ``scipy.spatial.cKDTree`` (Open3D's rules) and Euclidean clustering with
``cKDTree.query_pairs`` + ``scipy.sparse.csgraph.connected_components``. Networks are not part
of it: both pipelines get the same camera class maps and BEV classes, so the comparison is of
the geometric path alone (issue 8's "everything but the networks").

It is a baseline, not a bit-exact twin: RANSAC draws its own hypotheses (NumPy's generator),
so planes agree to the noise of the fit, not to the last bit.
"""

import dataclasses
import time

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from irujax.pipeline import Chunk, PipelineConfig
from irujax.types import NUM_CLASSES, GridSpec, resample_matrix


@dataclasses.dataclass
class ReferenceState:
    """Running per-cell sums (float64), as ``irujax.stages.bev.BevState``."""

    sum_intensity: np.ndarray
    count: np.ndarray
    sum_x: np.ndarray
    sum_y: np.ndarray
    sum_z: np.ndarray
    votes: np.ndarray

    @classmethod
    def empty(cls, grid: GridSpec) -> "ReferenceState":
        z = np.zeros(grid.nx * grid.ny)
        return cls(z.copy(), np.zeros(grid.nx * grid.ny, np.int64), z.copy(), z.copy(), z.copy(),
                   np.zeros((grid.nx * grid.ny, NUM_CLASSES), np.int64))  # fmt: skip


def ransac_plane(points: np.ndarray, cfg: PipelineConfig, rng: np.random.Generator):
    """Plane ``[a, b, c, d]`` (unit normal, c > 0) and inlier mask of ``points`` (M, 3)."""
    g = cfg.ground
    n = len(points)
    if n < 3:
        return np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(n, bool)
    idx = rng.integers(0, n, (g.num_iterations, 3))
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    norm = np.linalg.norm(normal, axis=1)
    ok = norm > 1e-4 * np.linalg.norm(p1 - p0, axis=1) * np.linalg.norm(p2 - p0, axis=1)
    normal = normal / np.where(ok, norm, 1.0)[:, None]
    normal *= np.where(normal[:, 2] < 0, -1.0, 1.0)[:, None]
    ok &= normal[:, 2] >= np.cos(np.deg2rad(g.max_tilt_deg))
    d = -np.sum(normal * p0, axis=1)
    best, best_count = -1, -1
    for h in np.flatnonzero(ok):
        c = int(np.count_nonzero(np.abs(points @ normal[h] + d[h]) <= g.distance_threshold))
        if c > best_count:
            best, best_count = h, c
    if best < 0:
        return np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(n, bool)
    nrm, dd = normal[best], d[best]
    inl = np.abs(points @ nrm + dd) <= g.distance_threshold
    for _ in range(g.refine_iterations):
        if inl.sum() < 3:
            break
        q = points[inl]
        c = q.mean(axis=0)
        _, _, vt = np.linalg.svd(q - c, full_matrices=False)
        nrm = vt[-1] * (1.0 if vt[-1][2] >= 0 else -1.0)
        dd = -nrm @ c
        inl = np.abs(points @ nrm + dd) <= g.distance_threshold
    return np.r_[nrm, dd], inl


def project_lookup(points: np.ndarray, P: np.ndarray, class_map: np.ndarray, near: float):
    """Class of each point in ``class_map`` (-1 = not visible)."""
    h, w = class_map.shape
    q = points @ P[:, :3].T + P[:, 3]
    z = q[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = q[:, 0] / z, q[:, 1] / z
    vis = (z > near) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.full(len(points), -1, np.int64)
    out[vis] = class_map[v[vis].astype(np.int64), u[vis].astype(np.int64)]
    return out


def grid_update(state: ReferenceState, points, intensity, cls, grid: GridSpec) -> None:
    # cell indices in float32, the way the device computes them (points are float32 data)
    p32, f32 = points.astype(np.float32), np.float32
    i = np.floor((p32[:, 0] - f32(grid.x_min)) / f32(grid.cell)).astype(np.int64)
    j = np.floor((p32[:, 1] - f32(grid.y_min)) / f32(grid.cell)).astype(np.int64)
    inside = (i >= 0) & (i < grid.nx) & (j >= 0) & (j < grid.ny)
    cell = i[inside] * grid.ny + j[inside]
    m = grid.nx * grid.ny
    state.sum_intensity += np.bincount(cell, intensity[inside], m)
    state.count += np.bincount(cell, minlength=m)
    for arr, k in ((state.sum_x, 0), (state.sum_y, 1), (state.sum_z, 2)):
        arr += np.bincount(cell, points[inside, k], m)
    c = cls[inside]
    seen = c >= 0
    state.votes += np.bincount(cell[seen] * NUM_CLASSES + c[seen],
                               minlength=m * NUM_CLASSES).reshape(m, NUM_CLASSES)  # fmt: skip


def fuse(state: ReferenceState, lidar: np.ndarray | None, cfg: PipelineConfig):
    """Per-class selected cells (3, nx*ny), support, centroids (nx*ny, 3)."""
    occ = state.count > 0
    n = np.maximum(state.count, 1)
    mean = np.where(occ, state.sum_intensity / n, 0.0)
    cam = np.zeros(len(occ), np.int64)
    if cfg.uses_camera:
        votes = state.votes
        best = np.argmax(votes[:, 1:], axis=1) + 1
        bv = votes[np.arange(len(best)), best]
        ok = (bv >= cfg.camera.min_votes) & (bv >= cfg.camera.min_fraction * votes.sum(1))
        cam = np.where(occ & ok, best, 0)
        if cfg.camera.min_intensity_contrast > 0:
            shape = cfg.grid.shape
            w = cfg.camera.contrast_window
            num = ndimage.uniform_filter((mean * occ).reshape(shape), w, mode="constant")
            den = ndimage.uniform_filter(occ.reshape(shape).astype(float), w, mode="constant")
            bg = (num / np.maximum(den, 1e-12)).ravel()
            defined = (den.ravel() > 1e-9) & (bg > 0)
            bright = mean >= cfg.camera.min_intensity_contrast * bg
            cam = np.where(defined & ~bright, 0, cam)
    lid = np.zeros(len(occ), np.int64) if lidar is None else np.where(occ, lidar.ravel(), 0)
    classes = np.arange(1, NUM_CLASSES)[:, None]
    selected = (cam[None] == classes) | (lid[None] == classes)
    centroid = np.stack([state.sum_x, state.sum_y, state.sum_z], 1) / n[:, None]
    return selected, centroid


def sor_keep(points: np.ndarray, nb_neighbors: int, std_ratio: float) -> np.ndarray:
    """Open3D's statistical outlier removal (self counted as a neighbour, Bessel, strict <)."""
    n = len(points)
    if n == 0:
        return np.zeros(0, bool)
    k = min(nb_neighbors, n)
    d, _ = cKDTree(points).query(points, k)
    m = d.reshape(n, -1).mean(axis=1)
    pos = m > 0
    mu = m[pos].sum() / n
    sigma = np.sqrt(np.sum((m[pos] - mu) ** 2) / (n - 1)) if n > 1 else np.nan
    return pos & (m < mu + std_ratio * sigma)


def clusters(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """Euclidean clusters (connected components at ``eps``); small ones -1."""
    n = len(points)
    if n == 0:
        return np.zeros(0, np.int64)
    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    sizes = np.bincount(lab)
    return np.where(sizes[lab] >= min_points, lab, -1)


def reference_geometry(
    chunks: list[tuple[Chunk, int]],
    class_maps: list[np.ndarray | None],
    lidar_classes: np.ndarray | None,
    cfg: PipelineConfig,
    *,
    seed: int = 0,
) -> tuple[dict, dict[str, float]]:
    """Runs the geometric path on host chunks; returns (outputs, seconds per stage)."""
    rng = np.random.default_rng(seed)
    secs = {"ground": 0.0, "projection+lookup": 0.0, "gridding": 0.0, "fusion": 0.0,
            "outliers": 0.0, "clustering": 0.0}  # fmt: skip
    state = ReferenceState.empty(cfg.grid)
    for (chunk, real), cmap in zip(chunks, class_maps):
        pts_b = np.asarray(chunk.points, np.float64)
        for b in range(real):
            valid = np.asarray(chunk.valid[b])
            pts, inten = pts_b[b][valid], np.asarray(chunk.intensity[b], np.float64)[valid]
            t = time.perf_counter()
            _, inl = ransac_plane(pts, cfg, rng)
            secs["ground"] += time.perf_counter() - t
            g, gi = pts[inl], inten[inl]
            t = time.perf_counter()
            if cmap is not None and bool(chunk.has_image[b]):
                P = np.asarray(chunk.P[b], np.float64)
                img_hw, map_hw = np.shape(chunk.images)[1:3], np.shape(cmap)[1:3]
                if tuple(img_hw) != tuple(map_hw):  # the class map at another size
                    P = resample_matrix((img_hw[1], img_hw[0]), (map_hw[1], map_hw[0])) @ P
                cls = project_lookup(g, P, cmap[b], cfg.project.near)
            else:
                cls = np.full(len(g), -1, np.int64)
            secs["projection+lookup"] += time.perf_counter() - t
            t = time.perf_counter()
            grid_update(state, g, gi, cls, cfg.grid)
            secs["gridding"] += time.perf_counter() - t
    t = time.perf_counter()
    selected, centroid = fuse(state, lidar_classes, cfg)
    secs["fusion"] += time.perf_counter() - t
    labels = []
    for k in range(selected.shape[0]):
        p = centroid[selected[k]]
        t = time.perf_counter()
        keep = sor_keep(p, cfg.outliers.nb_neighbors, cfg.outliers.std_ratio)
        secs["outliers"] += time.perf_counter() - t
        t = time.perf_counter()
        labels.append((p[keep], clusters(p[keep], cfg.cluster.eps, cfg.cluster.min_points)))
        secs["clustering"] += time.perf_counter() - t
    return {"state": state, "selected": selected, "labels": labels}, secs
