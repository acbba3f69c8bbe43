"""Ground plane by RANSAC: a batch of plane hypotheses scored at once, then a least-squares refit.

The paper finds the ground points "by the RANSAC plane fitting method". Here all
``num_iterations`` hypotheses are drawn up front and scored in one program:

1. Sampling. A key ``jax.random.key(seed)`` draws ``H x 3`` indices uniformly among the valid
   points (with replacement; a triple with a repeated or collinear point is degenerate). Each
   triple gives the plane ``n . p + d = 0`` through its points, ``n = (p1 - p0) x (p2 - p0)``
   normalised and flipped so that ``n_z >= 0``.
2. Filtering. Degenerate triples (``|n_raw| <= 1e-4 |p1 - p0| |p2 - p0|``: a repeated point,
   or the sine of the angle at p0 below 1e-4, where float32 normals are noise) and planes
   tilted more than ``max_tilt_deg`` from the sensor's +z axis are discarded (count -1).
   Roadside scans hold walls, vehicle sides and poles; restricting normals to near-horizontal
   planes makes the dominant low plane, the road, win.
3. Scoring. ``count_h = #{valid p : |n_h . p + d_h| <= distance_threshold}``, computed for all
   hypotheses at once over blocks of ``block_points`` points (a (block, H) distance matrix per
   block, summed over its points; points-major so that the sum runs along contiguous rows).
4. Selection. The hypothesis with the most inliers (the first one on ties).
5. Refinement (``refine_iterations`` times). Total least squares on the current inliers: the
   plane through their centroid whose normal is the covariance's eigenvector of the smallest
   eigenvalue (the SVD plane fit), oriented ``c > 0``; then the inliers are recomputed. The
   first and second moments are summed in one pass, about the current plane's point nearest
   the origin (coordinates relative to a point on the plane keep float32 cancellation out of
   the normal direction).

The returned inliers are those of the final plane. The ground need not be at z = 0 (it is at
about -1.7 m in DAIR-V2X's virtual-LiDAR frame) and may be sloped up to ``max_tilt_deg``.

Edge cases: with fewer than 3 valid points, or when no hypothesis survives filtering, the
result is the plane ``(0, 0, 1, 0)`` (z = 0) with no inliers. A valid point with NaN
coordinates is never an inlier and never enters a refit (its hypotheses are degenerate). The
result depends only on the points, the mask and ``params`` (deterministic for a seed).

>>> import jax.numpy as jnp, numpy as np
>>> r = np.random.default_rng(0)
>>> xy = r.uniform(0, 40, (500, 2))
>>> pts = np.c_[xy, -1.7 + 0.01 * xy[:, 0] + r.normal(0, 0.01, 500)].astype(np.float32)
>>> plane, inl = fit_ground_plane(jnp.asarray(pts), jnp.ones(500, bool), params=GroundParams())
>>> bool(inl.mean() > 0.99), round(float(-plane[3] / plane[2]), 2)
(True, -1.7)
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax.arrays import point_cloud

_In = Array | np.ndarray

_FALLBACK_PLANE = (0.0, 0.0, 1.0, 0.0)


@dataclasses.dataclass(frozen=True)
class GroundParams:
    """Parameters of the RANSAC ground fit.

    Attributes:
      distance_threshold: inlier band half-width, metres (``|n . p + d| <= threshold``).
      num_iterations: number of plane hypotheses, all scored in one program.
      max_tilt_deg: hypotheses whose normal is further than this from +z are discarded.
      refine_iterations: least-squares refits on the inliers after selection (0 = none).
      seed: seed of the hypothesis sampler (``jax.random.key(seed)``).
      block_points: points per scoring block (bounds the (block_points, num_iterations)
        distance matrix in memory; 4096 x 256 float32 = 4 MiB).
    """

    distance_threshold: float = 0.1
    num_iterations: int = 256
    max_tilt_deg: float = 15.0
    refine_iterations: int = 2
    seed: int = 0
    block_points: int = 4096

    def __post_init__(self):
        if not self.distance_threshold > 0:
            raise ValueError(
                f"GroundParams.distance_threshold must be > 0, got {self.distance_threshold}"
            )
        if self.num_iterations < 1:
            raise ValueError(f"GroundParams.num_iterations must be >= 1, got {self.num_iterations}")
        if not 0.0 <= self.max_tilt_deg <= 90.0:
            raise ValueError(
                f"GroundParams.max_tilt_deg must be in [0, 90], got {self.max_tilt_deg}"
            )
        if self.refine_iterations < 0:
            raise ValueError(
                f"GroundParams.refine_iterations must be >= 0, got {self.refine_iterations}"
            )
        if self.block_points < 1:
            raise ValueError(f"GroundParams.block_points must be >= 1, got {self.block_points}")


def sample_hypotheses(
    points: Float[_In, "n 3"], valid: Bool[_In, " n"], *, params: GroundParams
) -> tuple[Int[Array, "h 3"], Float[Array, "h 4"], Bool[Array, " h"]]:
    """Steps 1-2: the sampled index triples, their planes and which of them are usable.

    Returns:
      ``(triples, planes, usable)``: (H, 3) int32 point indices (into ``points``), (H, 4)
      float32 ``[a, b, c, d]`` with unit normal and ``c >= 0`` (zeros where degenerate), and
      (H,) bool (non-degenerate, tilt within ``max_tilt_deg``, at least 3 valid points).
    """
    p, v = point_cloud(points, valid)
    n = p.shape[0]
    H = params.num_iterations
    n_valid = jnp.sum(v, dtype=jnp.int32)
    key = jax.random.key(params.seed)
    u = jax.random.randint(key, (H, 3), 0, jnp.maximum(n_valid, 1), dtype=jnp.int32)
    # the u-th valid point (0-based): the first index whose running count of valid points
    # exceeds u (a binary search of 3H draws, not a scatter of all N points)
    seen = jnp.cumsum(v, dtype=jnp.int32)
    triples = jnp.searchsorted(seen, u + 1, side="left").astype(jnp.int32)
    triples = jnp.minimum(triples, max(n - 1, 0))
    q = jnp.zeros((1, 3), jnp.float32) if n == 0 else p
    p0, p1, p2 = q[triples[:, 0]], q[triples[:, 1]], q[triples[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    raw = jnp.cross(e1, e2)
    norm = jnp.linalg.norm(raw, axis=-1)
    scale = jnp.linalg.norm(e1, axis=-1) * jnp.linalg.norm(e2, axis=-1)
    ok = (norm > 1e-4 * scale) & (norm > 0) & (n_valid >= 3)
    normal = raw / jnp.where(ok, norm, 1.0)[:, None]
    normal = normal * jnp.where(normal[:, 2] < 0, -1.0, 1.0)[:, None]
    ok &= normal[:, 2] >= np.float32(math.cos(math.radians(params.max_tilt_deg)))
    d = -jnp.sum(normal * p0, axis=-1)
    planes = jnp.where(ok[:, None], jnp.concatenate([normal, d[:, None]], axis=-1), 0.0)
    return triples, planes, ok


def score_hypotheses(
    points: Float[_In, "n 3"],
    valid: Bool[_In, " n"],
    planes: Float[_In, "h 4"],
    *,
    distance_threshold: float,
    block_points: int = 4096,
) -> Int[Array, " h"]:
    """Step 3: inlier count ``#{valid p : |a x + b y + c z + d| <= threshold}`` per plane.

    Args:
      points: (N, 3) float32.
      valid: (N,) bool.
      planes: (H, 4) float32 ``[a, b, c, d]``.
      distance_threshold: metres (non-strict).
      block_points: points per block of the (block, H) distance matrix.

    Returns:
      (H,) int32 counts.
    """
    p, v = point_cloud(points, valid)
    pl = jnp.asarray(planes, dtype=jnp.float32)
    n, H = p.shape[0], pl.shape[0]
    b = max(1, min(block_points, n))
    pad = (-n) % b
    pts = jnp.concatenate([p, jnp.zeros((pad, 3), jnp.float32)]).reshape(-1, b, 3)
    use = jnp.concatenate([v, jnp.zeros(pad, bool)]).reshape(-1, b)
    thr = jnp.float32(distance_threshold)
    a, bb, c, d = pl[None, :, 0], pl[None, :, 1], pl[None, :, 2], pl[None, :, 3]

    def add(total: jax.Array, block: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, None]:
        q, u = block
        # elementwise, not a K=4 matmul: XLA fuses distance, test and sum into one pass; the
        # sum is over the block's points (rows), each a contiguous vector of H hypotheses
        dist = q[:, 0:1] * a + q[:, 1:2] * bb + q[:, 2:3] * c + d
        inside = (jnp.abs(dist) <= thr) & u[:, None]
        # float32 sums of 0/1 are exact below 2**24 points and vectorise better than int32
        return total + jnp.sum(jnp.where(inside, 1.0, 0.0), axis=0), None

    total, _ = jax.lax.scan(add, jnp.zeros(H, jnp.float32), (pts, use))
    return total.astype(jnp.int32)


# where each entry of the symmetric second-moment matrix sits in the moments vector
# [x, y, z, xx, xy, xz, yy, yz, zz]
_SECOND = np.array([[3, 4, 5], [4, 6, 7], [5, 7, 8]])


def _refit(
    p: jax.Array, use: jax.Array, origin: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Total-least-squares plane through the points where ``use``: (normal, d, count).

    The count and the first and second moments of ``p - origin`` over the used points are ten
    sums that XLA fuses into one pass; the covariance is ``E[q q^T] - E[q] E[q]^T``.
    """
    q = p - origin[None, :]
    x, y, z = q[:, 0], q[:, 1], q[:, 2]

    def total(e: jax.Array) -> jax.Array:
        # where, not a 0/1 weight: a masked-out NaN row must not poison the sums
        return jnp.sum(jnp.where(use, e, 0.0))

    count = total(jnp.ones_like(x))
    sums = jnp.stack([total(e) for e in (x, y, z, x * x, x * y, x * z, y * y, y * z, z * z)])
    mom = sums / jnp.maximum(count, 1.0)
    m = mom[:3]
    _, vecs = jnp.linalg.eigh(mom[_SECOND] - jnp.outer(m, m))
    normal = vecs[:, 0]
    normal = normal * jnp.where(normal[2] < 0, -1.0, 1.0)
    return normal, -jnp.dot(normal, origin + m), count


def fit_ground_plane(
    points: Float[_In, "n 3"], valid: Bool[_In, " n"], *, params: GroundParams
) -> tuple[Float[Array, "4"], Bool[Array, " n"]]:
    """The ground plane ``[a, b, c, d]`` (``a x + b y + c z + d = 0``, unit normal, ``c > 0``).

    Args:
      points: (N, 3) float32 sensor-frame xyz, metres.
      valid: (N,) bool; only valid points are sampled, scored and refitted.
      params: RANSAC parameters.

    Returns:
      ``(plane, inliers)``: (4,) float32 and (N,) bool (valid points within
      ``distance_threshold`` of the returned plane). See the module docstring for the edge
      cases (fewer than 3 valid points: ``(0, 0, 1, 0)`` and no inliers).
    """
    p, v = point_cloud(points, valid)
    _, planes, ok = sample_hypotheses(p, v, params=params)
    counts = score_hypotheses(
        p, v, planes, distance_threshold=params.distance_threshold,
        block_points=params.block_points,
    )
    counts = jnp.where(ok, counts, -1)
    best = jnp.argmax(counts)
    found = counts[best] >= 0
    normal, d = planes[best, :3], planes[best, 3]
    thr = jnp.float32(params.distance_threshold)

    def inliers_of(normal: jax.Array, d: jax.Array) -> jax.Array:
        return v & (jnp.abs(p @ normal + d) <= thr)

    for _ in range(params.refine_iterations):
        new_normal, new_d, count = _refit(p, inliers_of(normal, d), -d * normal)
        # a refit needs three points; otherwise keep the hypothesis
        use = count >= 3
        normal = jnp.where(use, new_normal, normal)
        d = jnp.where(use, new_d, d)
    inl = inliers_of(normal, d)
    plane = jnp.concatenate([normal, d[None]])
    plane = jnp.where(found, plane, jnp.array(_FALLBACK_PLANE, jnp.float32))
    return plane, inl & found


def fit_ground_plane_batch(
    points: Float[_In, "b n 3"], valid: Bool[_In, "b n"], *, params: GroundParams
) -> tuple[Float[Array, "b 4"], Bool[Array, "b n"]]:
    """``fit_ground_plane`` for each of B frames (``jax.lax.map``: one frame at a time).

    ``jax.vmap(fit_ground_plane)`` gives the same result but scores every frame's hypotheses
    at once (B x block_points x H temporaries), which is slower on CPU; this keeps the memory
    of one frame.
    """
    p = jnp.asarray(points, dtype=jnp.float32)
    v = jnp.asarray(valid)
    if p.ndim != 3 or p.shape[2] != 3 or v.shape != p.shape[:2]:
        raise ValueError(f"points (B, N, 3) and valid (B, N) expected, got {p.shape} {v.shape}")
    return jax.lax.map(lambda a: fit_ground_plane(a[0], a[1], params=params), (p, v))
