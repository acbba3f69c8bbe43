"""Analytic ray casting: the one hit routine of the simulator (LiDAR rays, camera pixels, shadows).

The scene is a ground height field plus three kinds of primitives, each padded to a fixed
capacity with a ``valid`` mask so that shapes are static under ``jax.jit``:

- ground: ``z = z0 + sx*x + sy*y + k*(ax*x + ay*y - c)**2`` (a plane with a slight slope and
  an optional crown / camber across one direction; ``(ax, ay)`` is a unit vector);
- oriented boxes (yaw about +z only): vehicles, kerbs, green belts, buildings, signal arms;
- vertical cylinders with flat caps: pedestrians, poles, tree trunks, cones;
- spheres: tree canopies.

``cast`` intersects rays with everything by scanning over the primitives of each kind with the
rays laid out structure-of-arrays, so each scan step is one fused elementwise pass over all
rays (measured here: ~3 ns per ray-box test on 2 CPU cores). ``cast_binned`` is the same hit
routine for rays grouped in image tiles, each tile testing only its own short list of candidate
primitives (the camera's moving objects): the primitive parameters of a scan step then have
shape ``(T, 1)`` and broadcast against the ``(T, P)`` rays. Both return the nearest hit with
``t > T_EPS``. Primitives are solids: a ray hits one only where it *enters* it at
``t > T_EPS``, so a ray that starts on a surface or inside a primitive never hits that
primitive (shadow rays from a surface need no offset).

Everything is float32 and plain ``jax.numpy``: it runs on CPU and GPU unchanged. Nothing here
is jitted; callers jit their outer step.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

T_EPS = 1e-3
"""Hits closer than this (metres along a unit direction) are ignored (self-intersection)."""

KIND_NONE = 0
KIND_GROUND = 1
KIND_BOX = 2
KIND_CYLINDER = 3
KIND_SPHERE = 4
KIND_NAMES = ("none", "ground", "box", "cylinder", "sphere")

_INF = float("inf")


class Ground(NamedTuple):
    """Ground height field coefficients, ``coef = [z0, sx, sy, k, ax, ay, c]`` (float32 (7,))."""

    coef: Float[Array, "7"]


class Boxes(NamedTuple):
    """Oriented boxes: centre, half extents along the box axes, yaw about +z, validity."""

    center: Float[Array, "nb 3"]
    half: Float[Array, "nb 3"]
    yaw: Float[Array, " nb"]
    valid: Bool[Array, " nb"]


class Cylinders(NamedTuple):
    """Vertical capped cylinders: axis position (x, y), ``[z_min, z_max]``, radius, validity."""

    center: Float[Array, "nc 2"]
    z_range: Float[Array, "nc 2"]
    radius: Float[Array, " nc"]
    valid: Bool[Array, " nc"]


class Spheres(NamedTuple):
    """Spheres: centre, radius, validity."""

    center: Float[Array, "ns 3"]
    radius: Float[Array, " ns"]
    valid: Bool[Array, " ns"]


class Prims(NamedTuple):
    """All primitives of a scene (or of a subset, e.g. the moving objects of one frame)."""

    boxes: Boxes
    cylinders: Cylinders
    spheres: Spheres


class Hit(NamedTuple):
    """Nearest hit per ray. ``kind`` is one of the ``KIND_*`` codes; ``index`` is the
    primitive's index within its kind (-1 for ground / none); ``t`` is ``inf`` for no hit;
    ``normal`` is the unit outward surface normal at the hit (0 for no hit)."""

    t: Float[Array, "*s"]
    kind: Int[Array, "*s"]
    index: Int[Array, "*s"]
    normal: Float[Array, "*s 3"]


# ------------------------------------------------------------------------------------------
# Construction helpers (host side; pad to capacity).
# ------------------------------------------------------------------------------------------


def bucket_capacity(n: int, minimum: int) -> int:
    """The capacity that ``n`` items are padded to: ``minimum * 2**k``, the first at or above
    ``n``. Geometric buckets keep the number of distinct shapes, and so of compiled programs,
    logarithmic in the range of scene sizes (linear multiples compile anew for almost every
    randomized scene); the padding costs at most 2x the items."""
    if minimum < 1:
        raise ValueError(f"minimum must be >= 1, got {minimum}")
    cap = int(minimum)
    while cap < n:
        cap *= 2
    return cap


def _pad(a, n: int, fill: float = 0.0):
    import numpy as np

    a = np.asarray(a, dtype=np.float32)
    out = np.full((n,) + a.shape[1:], fill, dtype=np.float32)
    out[: len(a)] = a
    return out


def _slots(n: int, capacity: int | None, kind: str):
    """The capacity ``n`` items of ``kind`` are padded to (``capacity``, default ``n``, at
    least 1) and the (capacity,) bool mask of the filled slots; more items than the capacity
    is an error."""
    import numpy as np

    cap = max(n if capacity is None else capacity, 1)
    if n > cap:
        raise ValueError(f"{n} {kind} exceed capacity {cap}")
    valid = np.zeros(cap, bool)
    valid[:n] = True
    return cap, valid


def make_boxes(center, half, yaw, capacity: int | None = None) -> Boxes:
    """Boxes from (n, 3) centres, (n, 3) half extents and (n,) yaws, padded to ``capacity``."""
    import numpy as np

    center = np.asarray(center, np.float32).reshape(-1, 3)
    n = len(center)
    cap, valid = _slots(n, capacity, "boxes")
    return Boxes(
        jnp.asarray(_pad(center, cap)),
        jnp.asarray(_pad(np.asarray(half, np.float32).reshape(-1, 3), cap, 1.0)),
        jnp.asarray(_pad(np.asarray(yaw, np.float32).reshape(-1), cap)),
        jnp.asarray(valid),
    )


def make_cylinders(center_xy, z_range, radius, capacity: int | None = None) -> Cylinders:
    """Cylinders from (n, 2) axis positions, (n, 2) z ranges and (n,) radii."""
    import numpy as np

    center_xy = np.asarray(center_xy, np.float32).reshape(-1, 2)
    n = len(center_xy)
    cap, valid = _slots(n, capacity, "cylinders")
    zr = _pad(np.asarray(z_range, np.float32).reshape(-1, 2), cap)
    zr[n:, 1] = 1.0
    return Cylinders(
        jnp.asarray(_pad(center_xy, cap)),
        jnp.asarray(zr),
        jnp.asarray(_pad(np.asarray(radius, np.float32).reshape(-1), cap, 1.0)),
        jnp.asarray(valid),
    )


def make_spheres(center, radius, capacity: int | None = None) -> Spheres:
    """Spheres from (n, 3) centres and (n,) radii."""
    import numpy as np

    center = np.asarray(center, np.float32).reshape(-1, 3)
    n = len(center)
    cap, valid = _slots(n, capacity, "spheres")
    return Spheres(
        jnp.asarray(_pad(center, cap)),
        jnp.asarray(_pad(np.asarray(radius, np.float32).reshape(-1), cap, 1.0)),
        jnp.asarray(valid),
    )


def empty_prims() -> Prims:
    """A primitive set with one invalid slot of each kind."""
    import numpy as np

    return Prims(
        make_boxes(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), capacity=1),
        make_cylinders(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), capacity=1),
        make_spheres(np.zeros((0, 3)), np.zeros(0), capacity=1),
    )


def concat_prims(a: Prims, b: Prims) -> Prims:
    """The union of two primitive sets (indices of ``b`` follow those of ``a`` per kind)."""
    return jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y], axis=0), a, b)


# ------------------------------------------------------------------------------------------
# Per-primitive intersections (elementwise, any broadcastable shapes).
# ------------------------------------------------------------------------------------------


def _safe_inv(d):
    tiny = 1e-12
    d = jnp.where(jnp.abs(d) < tiny, jnp.where(d < 0, -tiny, tiny), d)
    return 1.0 / d


def _ground_t(ox, oy, oz, dx, dy, dz, coef):
    """Smallest t > T_EPS with p(t) on the ground; inf if none."""
    z0, sx, sy, k, ax, ay, c = (coef[i] for i in range(7))
    q0 = ax * ox + ay * oy - c
    q1 = ax * dx + ay * dy
    A = -k * q1 * q1
    B = dz - sx * dx - sy * dy - 2.0 * k * q0 * q1
    C = oz - (z0 + sx * ox + sy * oy + k * q0 * q0)
    D = B * B - 4.0 * A * C
    sq = jnp.sqrt(jnp.maximum(D, 0.0))
    den1 = -B + sq
    den2 = -B - sq
    r1 = jnp.where(jnp.abs(den1) > 1e-20, 2.0 * C / jnp.where(den1 == 0, 1.0, den1), _INF)
    r2 = jnp.where(jnp.abs(den2) > 1e-20, 2.0 * C / jnp.where(den2 == 0, 1.0, den2), _INF)
    r1 = jnp.where((D >= 0) & (r1 > T_EPS), r1, _INF)
    r2 = jnp.where((D >= 0) & (r2 > T_EPS), r2, _INF)
    return jnp.minimum(r1, r2)


def _box_t(ox, oy, oz, dx, dy, dz, p):
    cx, cy, cz, hx, hy, hz, cs, sn, valid = p
    px, py, pz = ox - cx, oy - cy, oz - cz
    lx = cs * px + sn * py
    ly = -sn * px + cs * py
    ux = cs * dx + sn * dy
    uy = -sn * dx + cs * dy
    ix, iy, iz = _safe_inv(ux), _safe_inv(uy), _safe_inv(dz)
    t1x, t2x = (-hx - lx) * ix, (hx - lx) * ix
    t1y, t2y = (-hy - ly) * iy, (hy - ly) * iy
    t1z, t2z = (-hz - pz) * iz, (hz - pz) * iz
    tn = jnp.maximum(jnp.maximum(jnp.minimum(t1x, t2x), jnp.minimum(t1y, t2y)), jnp.minimum(t1z, t2z))
    tf = jnp.minimum(jnp.minimum(jnp.maximum(t1x, t2x), jnp.maximum(t1y, t2y)), jnp.maximum(t1z, t2z))
    hit = valid & (tn <= tf) & (tf > T_EPS) & (tn > T_EPS)
    return jnp.where(hit, tn, _INF)


def _cylinder_t(ox, oy, oz, dx, dy, dz, p):
    cx, cy, z0, z1, r, valid = p
    px, py = ox - cx, oy - cy
    a = dx * dx + dy * dy
    b = px * dx + py * dy  # half of the usual b
    cc = px * px + py * py - r * r
    D = b * b - a * cc
    sq = jnp.sqrt(jnp.maximum(D, 0.0))
    radial = a > 1e-20
    a_safe = jnp.where(radial, a, 1.0)
    # interval of t inside the infinite cylinder (all t for a vertical ray inside the radius)
    ts0 = jnp.where(radial, (-b - sq) / a_safe, jnp.where(cc <= 0, -_INF, _INF))
    ts1 = jnp.where(radial, (-b + sq) / a_safe, jnp.where(cc <= 0, _INF, -_INF))
    ok_r = jnp.where(radial, D >= 0, cc <= 0)
    # interval inside the slab z0 <= z <= z1
    idz = _safe_inv(dz)
    tz_a, tz_b = (z0 - oz) * idz, (z1 - oz) * idz
    tn = jnp.maximum(ts0, jnp.minimum(tz_a, tz_b))
    tf = jnp.minimum(ts1, jnp.maximum(tz_a, tz_b))
    hit = valid & ok_r & (tn <= tf) & (tf > T_EPS) & (tn > T_EPS)
    return jnp.where(hit, tn, _INF)


def _sphere_t(ox, oy, oz, dx, dy, dz, p):
    cx, cy, cz, r, valid = p
    px, py, pz = ox - cx, oy - cy, oz - cz
    b = px * dx + py * dy + pz * dz
    cc = px * px + py * py + pz * pz - r * r
    D = b * b - cc  # |d| = 1
    t0 = -b - jnp.sqrt(jnp.maximum(D, 0.0))
    return jnp.where(valid & (D >= 0) & (t0 > T_EPS), t0, _INF)


def _box_fields(b: Boxes):
    return (b.center[:, 0], b.center[:, 1], b.center[:, 2], b.half[:, 0], b.half[:, 1],
            b.half[:, 2], jnp.cos(b.yaw), jnp.sin(b.yaw), b.valid)


def _cylinder_fields(c: Cylinders):
    return (c.center[:, 0], c.center[:, 1], c.z_range[:, 0], c.z_range[:, 1], c.radius, c.valid)


def _sphere_fields(s: Spheres):
    return (s.center[:, 0], s.center[:, 1], s.center[:, 2], s.radius, s.valid)


def _scan_nearest(fn, rays, fields, slot_index, t_best):
    """Scans ``fn`` over the leading axis of ``fields``; returns (t, slot) of the nearest hit.

    ``slot_index`` gives, per scan step, the primitive index to record (same leading axis,
    broadcastable to the ray shape).
    """
    shape = t_best.shape

    def body(carry, x):
        tb, ib = carry
        params, idx = x
        t = fn(*rays, params)
        better = t < tb
        return (jnp.where(better, t, tb), jnp.where(better, idx, ib)), None

    init = (t_best, jnp.full(shape, -1, jnp.int32))
    (tb, ib), _ = jax.lax.scan(body, init, (fields, slot_index))
    return tb, ib


def _rays_soa(origins, dirs):
    return (origins[..., 0], origins[..., 1], origins[..., 2], dirs[..., 0], dirs[..., 1],
            dirs[..., 2])


def _combine(t_max, shape, ground_t, kind_results):
    """Nearest of the ground and each kind's (t, index)."""
    t = jnp.full(shape, t_max, jnp.float32)
    kind = jnp.zeros(shape, jnp.int32)
    index = jnp.full(shape, -1, jnp.int32)
    if ground_t is not None:
        g = ground_t < t
        t = jnp.where(g, ground_t, t)
        kind = jnp.where(g, KIND_GROUND, kind)
    for code, (tk, ik) in kind_results:
        better = tk < t
        t = jnp.where(better, tk, t)
        kind = jnp.where(better, code, kind)
        index = jnp.where(better, ik, index)
    hit = kind != KIND_NONE
    return jnp.where(hit, t, _INF), kind, jnp.where(hit, index, -1)


def _normals(origins, dirs, t, kind, index, prims: Prims, ground: Ground | None):
    """Unit outward normals at the hits (gathers each hit's primitive)."""
    p = origins + jnp.where(jnp.isfinite(t), t, 0.0)[..., None] * dirs
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    zero = jnp.zeros_like(x)
    one = jnp.ones_like(x)
    n = jnp.stack([zero, zero, zero], axis=-1)
    if ground is not None:
        z0, sx, sy, k, ax, ay, c = (ground.coef[i] for i in range(7))
        q = ax * x + ay * y - c
        gx = sx + 2.0 * k * q * ax
        gy = sy + 2.0 * k * q * ay
        ng = jnp.stack([-gx, -gy, one], axis=-1)
        ng = ng / jnp.linalg.norm(ng, axis=-1, keepdims=True)
        n = jnp.where((kind == KIND_GROUND)[..., None], ng, n)
    # boxes
    b = prims.boxes
    bi = jnp.clip(index, 0, b.center.shape[0] - 1)
    bc, bh, byaw = b.center[bi], b.half[bi], b.yaw[bi]
    cs, sn = jnp.cos(byaw), jnp.sin(byaw)
    rx, ry, rz = x - bc[..., 0], y - bc[..., 1], z - bc[..., 2]
    lx = (cs * rx + sn * ry) / bh[..., 0]
    ly = (-sn * rx + cs * ry) / bh[..., 1]
    lz = rz / bh[..., 2]
    ax_ = jnp.abs(jnp.stack([lx, ly, lz], axis=-1))
    face = jnp.argmax(ax_, axis=-1)
    sx_ = jnp.sign(lx)
    sy_ = jnp.sign(ly)
    sz_ = jnp.sign(lz)
    nbx = jnp.where(face == 0, sx_ * cs, jnp.where(face == 1, -sy_ * sn, zero))
    nby = jnp.where(face == 0, sx_ * sn, jnp.where(face == 1, sy_ * cs, zero))
    nbz = jnp.where(face == 2, sz_, zero)
    nb = jnp.stack([nbx, nby, nbz], axis=-1)
    n = jnp.where((kind == KIND_BOX)[..., None], nb, n)
    # cylinders
    cyl = prims.cylinders
    ci = jnp.clip(index, 0, cyl.center.shape[0] - 1)
    cc, cz, cr = cyl.center[ci], cyl.z_range[ci], cyl.radius[ci]
    on_top = jnp.abs(z - cz[..., 1]) < 1e-3 * jnp.maximum(1.0, jnp.abs(cz[..., 1]))
    on_bot = jnp.abs(z - cz[..., 0]) < 1e-3 * jnp.maximum(1.0, jnp.abs(cz[..., 0]))
    rx, ry = x - cc[..., 0], y - cc[..., 1]
    rr = jnp.maximum(jnp.sqrt(rx * rx + ry * ry), 1e-12)
    side_n = jnp.stack([rx / rr, ry / rr, zero], axis=-1)
    cap_like = on_top | on_bot
    # a cap hit lies inside the radius; the side hit lies on it
    inside = rr < cr * (1.0 - 1e-4)
    use_cap = cap_like & inside
    cap_n = jnp.stack([zero, zero, jnp.where(on_top, one, -one)], axis=-1)
    nc = jnp.where(use_cap[..., None], cap_n, side_n)
    n = jnp.where((kind == KIND_CYLINDER)[..., None], nc, n)
    # spheres
    sph = prims.spheres
    si = jnp.clip(index, 0, sph.center.shape[0] - 1)
    sc = sph.center[si]
    d = p - sc
    ns = d / jnp.maximum(jnp.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
    n = jnp.where((kind == KIND_SPHERE)[..., None], ns, n)
    return n


def cast(
    origins: Float[Array, "n 3"],
    dirs: Float[Array, "n 3"],
    prims: Prims,
    ground: Ground | None,
    *,
    t_max: float = 1000.0,
) -> Hit:
    """Nearest hit of each ray with the ground (if given) and every valid primitive.

    Args:
      origins: ray origins, metres.
      dirs: unit ray directions (``t`` is then a distance in metres).
      prims: the primitives to test.
      ground: the ground height field, or None to ignore the ground (shadow rays).
      t_max: hits at or beyond this distance count as no hit.

    Returns:
      ``Hit`` with shapes ``(n,)`` / ``(n, 3)``.
    """
    rays = _rays_soa(origins, dirs)
    shape = origins.shape[:-1]
    inf = jnp.full(shape, _INF, jnp.float32)
    results = []
    for code, fn, fields in (
        (KIND_BOX, _box_t, _box_fields(prims.boxes)),
        (KIND_CYLINDER, _cylinder_t, _cylinder_fields(prims.cylinders)),
        (KIND_SPHERE, _sphere_t, _sphere_fields(prims.spheres)),
    ):
        m = fields[0].shape[0]
        results.append((code, _scan_nearest(fn, rays, fields, jnp.arange(m, dtype=jnp.int32), inf)))
    gt = None if ground is None else _ground_t(*rays, ground.coef)
    t, kind, index = _combine(t_max, shape, gt, results)
    normal = _normals(origins, dirs, t, kind, index, prims, ground)
    return Hit(t, kind, index, normal)


def _gather_fields(fields, cand):
    """Per-tile candidate parameters: each field (M,) -> (K, T, 1) via ``cand`` (T, K)."""
    safe = jnp.clip(cand, 0, fields[0].shape[0] - 1).T  # (K, T)
    out = [f[safe][..., None] for f in fields[:-1]]
    valid = (fields[-1][safe] & (cand.T >= 0))[..., None]
    return tuple(out) + (valid,)


def cast_binned(
    origins: Float[Array, "t p 3"],
    dirs: Float[Array, "t p 3"],
    prims: Prims,
    ground: Ground | None,
    box_candidates: Int[Array, "t kb"],
    cylinder_candidates: Int[Array, "t kc"],
    *,
    t_max: float = 1000.0,
) -> Hit:
    """``cast`` for rays grouped in tiles, each tile testing only its candidate primitives.

    Rays are ``(T, P)``: tile ``i`` holds ``P`` rays and tests the boxes listed in
    ``box_candidates[i]`` and the cylinders in ``cylinder_candidates[i]`` (-1 = empty slot),
    plus every sphere and the ground. With candidate lists that contain every primitive whose
    image footprint overlaps the tile, the result equals ``cast`` on the same rays.
    """
    rays = _rays_soa(origins, dirs)
    shape = origins.shape[:-1]
    inf = jnp.full(shape, _INF, jnp.float32)
    results = []
    for code, fn, fields, cand in (
        (KIND_BOX, _box_t, _box_fields(prims.boxes), box_candidates),
        (KIND_CYLINDER, _cylinder_t, _cylinder_fields(prims.cylinders), cylinder_candidates),
    ):
        g = _gather_fields(fields, cand)
        slot = cand.T[..., None].astype(jnp.int32)  # (K, T, 1)
        results.append((code, _scan_nearest(fn, rays, g, slot, inf)))
    sf = _sphere_fields(prims.spheres)
    m = sf[0].shape[0]
    results.append(
        (KIND_SPHERE, _scan_nearest(_sphere_t, rays, sf, jnp.arange(m, dtype=jnp.int32), inf))
    )
    gt = None if ground is None else _ground_t(*rays, ground.coef)
    t, kind, index = _combine(t_max, shape, gt, results)
    normal = _normals(origins, dirs, t, kind, index, prims, ground)
    return Hit(t, kind, index, normal)


def occluded_binned(
    origins: Float[Array, "t p 3"],
    dirs: Float[Array, "t p 3"],
    prims: Prims,
    box_candidates: Int[Array, "t kb"],
    cylinder_candidates: Int[Array, "t kc"],
    *,
    t_max: float = 1000.0,
) -> Bool[Array, "t p"]:
    """Any-hit form of ``cast_binned`` for shadow rays: whether the ray hits any candidate box or
    cylinder (no ground, no spheres) closer than ``t_max``. Same hit routine, no nearest-hit
    bookkeeping and no normals."""
    rays = _rays_soa(origins, dirs)
    hit = jnp.zeros(origins.shape[:-1], bool)
    for fn, fields, cand in ((_box_t, _box_fields(prims.boxes), box_candidates),
                             (_cylinder_t, _cylinder_fields(prims.cylinders), cylinder_candidates)):
        g = _gather_fields(fields, cand)

        def body(h, params, fn=fn):
            return h | (fn(*rays, params) < t_max), None

        hit, _ = jax.lax.scan(body, hit, g)
    return hit


def ground_height(
    x: Float[Array, "*s"], y: Float[Array, "*s"], ground: Ground
) -> Float[Array, "*s"]:
    """Ground z at planar positions ``(x, y)``."""
    z0, sx, sy, k, ax, ay, c = (ground.coef[i] for i in range(7))
    q = ax * x + ay * y - c
    return z0 + sx * x + sy * y + k * q * q
