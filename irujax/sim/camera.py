"""Roadside camera: pinhole rays, static precomputation, per-frame movers, image formation.

Static parts are rendered once per sequence (``render_static``): every pixel's primary ray is
cast against the ground and the street furniture; ground hits get the box-filtered surface
(``irujax.sim.surface``) over the pixel's ground footprint (the ground points of the pixel's
corner rays), object hits their face material; a shadow ray from every hit towards the sun
(same hit routine) gives the static shadows. The result is split into a sun-lit and a sky-lit
radiance image so that a frame only has to cast its moving objects (``render_frame``): the
primary rays against the movers of the pixel's 16x16 tile (candidate lists from the movers'
projected bounding boxes and their ground shadows), and one shadow ray per pixel against the
same tiles' shadow candidates. Image formation (linear light, then the camera): aerial haze,
auto exposure with a random offset, Poisson-Gaussian noise, vignetting, optics blur,
white balance, saturation, an S-shaped tone curve with highlight clipping, sRGB, 8 bits; the
JPEG is written by the caller.

Labels (per pixel, uint8 class ids): the paint of map classes covering at least half of the
pixel footprint on the ground, where the ground is the first thing the pixel sees; everything
else (occluders, distractor paint, objects, sky) is background.

Randomized scenes may add street lamps (``lamp_irradiance``, on the static world and the
movers), a wet road (``wet_ground``: darker, mirroring sky, sun and lamps) and a linear motion
blur (``motion_blur``), each behind an argument that is None in the default distribution.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax.sim import raycast as rc
from irujax.sim import surface
from irujax.sim import texture

TILE = 16


def _vec(v, ndim: int):
    """A trailing-axis vector shaped to broadcast explicitly against a rank-``ndim`` array."""
    return v.reshape((1,) * (ndim - 1) + (v.shape[-1],))


class StaticImage(NamedTuple):
    """Per-pixel static render, tiled: arrays are (T, P) with T tiles of P = TILE² pixels."""

    t: Float[Array, "t p"]  # distance to the static hit (inf for sky)
    point: Float[Array, "t p 3"]  # static hit point
    normal: Float[Array, "t p 3"]
    sun_rad: Float[Array, "t p 3"]  # albedo * sun irradiance * cos * static visibility
    sky_rad: Float[Array, "t p 3"]  # albedo * sky irradiance * sky factor (or sky radiance)
    label: Int[Array, "t p"]
    is_ground: Float[Array, "t p"]
    dirs: Float[Array, "t p 3"]


def pixel_rays(K: np.ndarray, R_lidar_cam: np.ndarray, width: int, height: int, du=0.0, dv=0.0):
    """(H, W, 3) unit ray directions (sensor frame) through pixel centres ``(u + du, v + dv)``
    (pixel centres at integer coordinates)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64) + du, np.arange(height, dtype=np.float64) + dv)
    pix = np.stack([u, v, np.ones_like(u)], -1)
    d_cam = pix @ np.linalg.inv(K).T
    d = d_cam @ np.asarray(R_lidar_cam).T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def to_tiles(a: np.ndarray, tile: int = TILE) -> np.ndarray:
    """(H, W, ...) -> (T, tile*tile, ...) with H, W padded up to multiples of ``tile`` (edge)."""
    H, W = a.shape[:2]
    Hp, Wp = -(-H // tile) * tile, -(-W // tile) * tile
    pad = [(0, Hp - H), (0, Wp - W)] + [(0, 0)] * (a.ndim - 2)
    a = np.pad(a, pad, mode="edge")
    a = a.reshape(Hp // tile, tile, Wp // tile, tile, *a.shape[2:])
    a = np.moveaxis(a, 2, 1)
    return a.reshape((Hp // tile) * (Wp // tile), tile * tile, *a.shape[4:])


def from_tiles(a, height: int, width: int, tile: int = TILE):
    """Inverse of ``to_tiles`` (crops the padding); works on NumPy or JAX arrays."""
    Hp, Wp = -(-height // tile) * tile, -(-width // tile) * tile
    rest = a.shape[2:]
    a = a.reshape(Hp // tile, Wp // tile, tile, tile, *rest)
    a = jnp.moveaxis(a, 2, 1) if isinstance(a, jax.Array) else np.moveaxis(a, 2, 1)
    return a.reshape(Hp, Wp, *rest)[:height, :width]


def _material_albedo(mat, n_z, z_rel):
    """Albedo (n, 3) and LiDAR reflectivity (n,), retro (n,) of object hits from material rows
    (no procedural pattern; see ``object_albedo``)."""
    top = mat[:, 0:3]
    side = mat[:, 3:6]
    upper = mat[:, 6:9]
    split = mat[:, 9]
    is_top = n_z > 0.7
    albedo = jnp.where(is_top[:, None], top, jnp.where((z_rel > split)[:, None], upper, side))
    rho = jnp.where(z_rel > split, mat[:, 11], mat[:, 10])
    return albedo, rho, mat[:, 12]


def box_local(kind, index, p, prims: rc.Prims):
    """Box-frame coordinates (lx forward, ly left, z above the bottom) and half extents of box
    hits (zeros for other kinds)."""
    b = prims.boxes
    bi = jnp.clip(index, 0, b.center.shape[0] - 1)
    c, h, yaw = b.center[bi], b.half[bi], b.yaw[bi]
    cs, sn = jnp.cos(yaw), jnp.sin(yaw)
    rx, ry = p[:, 0] - c[:, 0], p[:, 1] - c[:, 1]
    lx = cs * rx + sn * ry
    ly = -sn * rx + cs * ry
    isb = kind == rc.KIND_BOX
    return jnp.where(isb, lx, 0.0), jnp.where(isb, ly, 0.0), h


def object_albedo(mat, kind, index, p, normal, prims: rc.Prims):
    """Camera albedo (n, 3) of object hits with the materials' procedural patterns: building
    windows, vehicle tyres / lights / sills, cabin glass pillars, foliage clumps."""
    z_rel = p[:, 2] - object_bottom(kind, index, prims)
    alb, _, _ = _material_albedo(mat, normal[:, 2], z_rel)
    pat = mat[:, 13]
    lx, ly, h = box_local(kind, index, p, prims)
    side = jnp.abs(normal[:, 2]) < 0.5
    on_xface = jnp.abs(jnp.abs(lx) - h[:, 0]) < 1e-2 * jnp.maximum(h[:, 0], 1.0)  # front / back
    u = jnp.where(on_xface, ly, lx)  # horizontal coordinate along the face
    # windows: floors of p1 metres, columns of p2 metres
    fz = z_rel / jnp.maximum(mat[:, 14], 0.5)
    fu = u / jnp.maximum(mat[:, 15], 0.5)
    fz = fz - jnp.floor(fz)
    fu = fu - jnp.floor(fu)
    window = side & (z_rel > 1.5) & (fz > 0.3) & (fz < 0.8) & (fu > 0.15) & (fu < 0.85)
    lit = texture.hash2(jnp.floor(u / jnp.maximum(mat[:, 15], 0.5)).astype(jnp.int32),
                        jnp.floor(z_rel / jnp.maximum(mat[:, 14], 0.5)).astype(jnp.int32), jnp.int32(11))
    wcol = mat[:, 6:9] * (0.6 + 0.8 * lit)[:, None]
    alb = jnp.where(((pat == 1) & window)[:, None], wcol, alb)
    # vehicles: tyres near the axles, a dark sill, lights at the ends
    hx = h[:, 0]
    r_t = 0.33
    ax = jnp.minimum(jnp.maximum(hx - 0.8, 0.3), 0.75 * hx)
    dxw = jnp.minimum(jnp.abs(lx - ax), jnp.abs(lx + ax))
    tyre = side & ~on_xface & (dxw * dxw + (z_rel - r_t) ** 2 < r_t * r_t)
    sill = side & (z_rel < 0.22)
    lamp = side & on_xface & (z_rel > 0.45) & (z_rel < 0.7) & (jnp.abs(ly) > 0.55 * h[:, 1]) & (jnp.abs(ly) < 0.92 * h[:, 1])
    lamp_col = jnp.where((lx > 0)[:, None], jnp.array([[0.85, 0.82, 0.7]], jnp.float32),
                         jnp.array([[0.6, 0.05, 0.03]], jnp.float32))
    veh = pat == 2
    alb = jnp.where((veh & (tyre | sill))[:, None], jnp.full_like(alb, 0.03), alb)
    alb = jnp.where((veh & lamp)[:, None], lamp_col, alb)
    # cabin glass: body-coloured pillars at the ends of the glass band
    pillar = side & ~on_xface & (jnp.abs(jnp.abs(lx) - hx) < 0.12)
    alb = jnp.where(((pat == 4) & pillar)[:, None], mat[:, 0:3], alb)
    # foliage: leaf clumps
    n1 = texture.value_noise(p[:, 0] + 0.7 * p[:, 2], p[:, 1] - 0.6 * p[:, 2], 0.35, jnp.float32(21.0))
    n2 = texture.value_noise(p[:, 1] + p[:, 2], p[:, 0] - p[:, 2], 0.12, jnp.float32(23.0))
    leaf = 0.45 + 0.8 * n1 + 0.3 * n2
    alb = jnp.where((pat == 3)[:, None], alb * leaf[:, None], alb)
    # everything else: mild grime
    grain = texture.value_noise(p[:, 0] + p[:, 2], p[:, 1] - p[:, 2], 0.5, jnp.float32(9.0))
    alb = jnp.where(((pat == 0) | (pat == 1))[:, None], alb * (0.9 + 0.2 * grain)[:, None], alb)
    return jnp.clip(alb, 0.0, 1.0)


def object_bottom(kind, index, prims: rc.Prims):
    """z of the bottom of each hit primitive (for the window band of vehicles)."""
    b = prims.boxes
    bi = jnp.clip(index, 0, b.center.shape[0] - 1)
    zb = b.center[bi, 2] - b.half[bi, 2]
    c = prims.cylinders
    ci = jnp.clip(index, 0, c.center.shape[0] - 1)
    zc = c.z_range[ci, 0]
    s = prims.spheres
    si = jnp.clip(index, 0, s.center.shape[0] - 1)
    zs = s.center[si, 2] - s.radius[si]
    return jnp.where(kind == rc.KIND_BOX, zb, jnp.where(kind == rc.KIND_CYLINDER, zc, zs))


def object_material(kind, index, box_mat, cyl_mat, sph_mat):
    bm = box_mat[jnp.clip(index, 0, box_mat.shape[0] - 1)]
    cm = cyl_mat[jnp.clip(index, 0, cyl_mat.shape[0] - 1)]
    sm = sph_mat[jnp.clip(index, 0, sph_mat.shape[0] - 1)]
    return jnp.where((kind == rc.KIND_BOX)[:, None], bm, jnp.where((kind == rc.KIND_CYLINDER)[:, None], cm, sm))


def sky_radiance(dirs, light):
    """Background radiance for rays that hit nothing (gradient, sun glow, clouds)."""
    sun = light[0:3]
    nd = dirs.ndim
    zen, hor = _vec(light[9:12], nd), _vec(light[12:15], nd)
    cloud = light[16]
    el = jnp.clip(dirs[..., 2], 0.0, 1.0)
    w = jnp.sqrt(el)[..., None]
    base = hor * (1 - w) + zen * w
    cosg = jnp.clip(jnp.sum(dirs * _vec(sun, nd), axis=-1), -1.0, 1.0)
    e_sun = jnp.mean(light[3:6])
    glow = e_sun * (4.0 * jnp.exp((cosg - 1.0) / 0.002) + 0.25 * jnp.exp((cosg - 1.0) / 0.05))
    # clouds: noise on a plane 1 km up, lit by sun and sky
    tz = 1000.0 / jnp.maximum(dirs[..., 2], 0.02)
    cx, cy = dirs[..., 0] * tz, dirs[..., 1] * tz
    cn = texture.fbm(cx, cy, 600.0, 4, 71.0)
    # clouds thin out towards the horizon (the plane's projection degenerates there)
    fade = jnp.clip((dirs[..., 2] - 0.03) / 0.12, 0.0, 1.0)
    cov = (jnp.clip((cn - (0.75 - 0.5 * cloud)) * 4.0, 0.0, 1.0) * fade)[..., None]
    cloud_col = _vec(0.6 * light[3:6] + 1.2 * light[6:9], nd) * (0.85 + 0.3 * cn[..., None])
    return base * (1 - cov) + cloud_col * cov + glow[..., None]


def render_static(
    origin: Float[Array, "3"],
    dirs: Float[Array, "t p 3"],
    dirs_u: Float[Array, "t p 3"],
    dirs_v: Float[Array, "t p 3"],
    ground: rc.Ground,
    prims: rc.Prims,
    box_mat: Float[Array, "nb m"],
    cyl_mat: Float[Array, "nc m"],
    sph_mat: Float[Array, "ns m"],
    tables: surface.SurfaceTables,
    light: Float[Array, "20"],
    lamps: Float[Array, "k 6"] | None = None,
    wet: Float[Array, "2"] | None = None,
) -> StaticImage:
    """The static part of the image (see the module docstring).

    Randomized scenes may add street lamps (``lamps``: position, RGB intensity; see
    ``lamp_irradiance``) and a wet road (``wet``: wetness, puddle seed; see ``wet_ground``);
    None leaves the default image formation untouched.

    ``dirs_u`` / ``dirs_v`` are the rays through the pixel corners' offsets (+0.5, 0) and
    (0, +0.5) minus (-0.5, 0) / (0, -0.5) are formed from ``dirs`` itself: the footprint is
    ``ground(d_u) - ground(d_-u)``; here ``dirs_u`` holds the ``(+0.5, 0)`` rays and ``dirs_v``
    the ``(0, +0.5)`` rays, the opposite corners are mirrored about the centre ray.
    """
    T, P = dirs.shape[:2]
    n = T * P
    d = dirs.reshape(n, 3)
    o = jnp.broadcast_to(origin, d.shape)
    hit = rc.cast(o, d, prims, ground, t_max=3000.0)
    t = hit.t
    finite = jnp.isfinite(t)
    p = o + jnp.where(finite, t, 0.0)[:, None] * d
    # ground footprint: ground hits of the half-pixel-offset rays (mirrored for the other side)
    ox, oy, oz = origin[0], origin[1], origin[2]

    def ground_point(dd):
        tg = rc._ground_t(ox, oy, oz, dd[:, 0], dd[:, 1], dd[:, 2], ground.coef)
        tg = jnp.where(jnp.isfinite(tg), tg, 3000.0)
        return o + tg[:, None] * dd

    du = dirs_u.reshape(n, 3)
    dv = dirs_v.reshape(n, 3)
    du_m = 2.0 * d - du
    dv_m = 2.0 * d - dv
    Ju = ground_point(du) - ground_point(du_m)
    Jv = ground_point(dv) - ground_point(dv_m)
    jac = jnp.stack([Ju[:, 0], Ju[:, 1], Jv[:, 0], Jv[:, 1]], axis=-1)
    jac = jnp.clip(jac, -50.0, 50.0)
    is_ground = hit.kind == rc.KIND_GROUND
    surf = surface.evaluate(p[:, :2], jac, tables)
    mat = object_material(hit.kind, hit.index, box_mat, cyl_mat, sph_mat)
    obj_alb = object_albedo(mat, hit.kind, hit.index, p, hit.normal, prims)
    albedo = jnp.where(is_ground[:, None], surf.albedo, obj_alb)
    if wet is not None:
        albedo, spec_sky, glint = wet_ground(p, d, hit.normal, is_ground, albedo, wet, light, lamps)
    # shadows of the static world (shadow rays through the same hit routine)
    sun = light[0:3]
    sdir = jnp.broadcast_to(sun, d.shape)
    shadow = rc.cast(p, sdir, prims, None, t_max=3000.0)
    vis = jnp.where(jnp.isfinite(shadow.t), 0.0, 1.0)
    cos_sun = jnp.clip(jnp.sum(hit.normal * sun[None, :], axis=-1), 0.0, 1.0)
    sky_fac = 0.5 * (1.0 + hit.normal[:, 2])
    sun_rad = albedo * light[None, 3:6] * (cos_sun * vis)[:, None]
    sky_rad = albedo * light[None, 6:9] * sky_fac[:, None]
    if lamps is not None:  # street lamps light the static world (no lamp shadows)
        sky_rad = sky_rad + albedo * lamp_irradiance(p, hit.normal, lamps)
    if wet is not None:  # mirror reflections on the water film
        sky_rad = sky_rad + spec_sky
        sun_rad = sun_rad + glint * (light[None, 3:6] * vis[:, None])
    sky_rad = jnp.where(finite[:, None], sky_rad, sky_radiance(d, light))
    sun_rad = jnp.where(finite[:, None], sun_rad, 0.0)
    label = jnp.where(is_ground, surf.label, 0)
    return StaticImage(t.reshape(T, P), p.reshape(T, P, 3), hit.normal.reshape(T, P, 3),
                       sun_rad.reshape(T, P, 3), sky_rad.reshape(T, P, 3), label.reshape(T, P),
                       is_ground.astype(jnp.float32).reshape(T, P), dirs)


def lamp_irradiance(p: Float[Array, "n 3"], normal: Float[Array, "n 3"],
                    lamps: Float[Array, "k 6"]) -> Float[Array, "n 3"]:
    """RGB irradiance from street lamps at surface points: ``I_k cos(θ_k) f_k / d_k²``, with
    ``θ_k`` the incidence angle, ``d_k`` the distance and ``f_k = (cos of the angle from
    straight below the lamp)^0.5`` (a cut-off luminaire: nothing above its horizon); lamp
    rows with zero intensity add nothing."""

    def body(acc, lamp):
        lv = lamp[None, 0:3] - p
        d2 = jnp.maximum(jnp.sum(lv * lv, -1), 1.0)
        ld = lv * jax.lax.rsqrt(d2)[:, None]
        cos_i = jnp.clip(jnp.sum(normal * ld, -1), 0.0, 1.0)
        down = jnp.clip(ld[:, 2], 0.0, 1.0)  # cos from straight below the lamp (0 above it)
        e = cos_i * jnp.sqrt(down) / d2
        return acc + e[:, None] * lamp[None, 3:6], None

    acc, _ = jax.lax.scan(body, jnp.zeros(p.shape, jnp.float32), lamps)
    return acc


def wet_ground(p, d, normal, is_ground, albedo, wet, light, lamps):
    """A water film on the ground: darker albedo and mirror reflections.

    The film's amount is ``wetness * (0.35 + 0.65 puddle)`` on ground hits, ``puddle`` a 3 m
    value-noise pattern thresholded into patches; it darkens the albedo by up to half and
    adds a Fresnel-weighted (Schlick, n = 1.33) reflection of the sky (``sky_radiance`` in the
    mirrored direction; objects are not reflected), a sun glint (returned separately, to be
    shadowed with the sun) and lamp glints.

    Returns:
      ``(albedo, sky_reflection (n, 3), sun_glint_factor (n, 1))``.
    """
    x, y = p[:, 0], p[:, 1]
    puddle = jnp.clip((texture.value_noise(x, y, 3.0, wet[1]) - 0.45) * 4.0, 0.0, 1.0)
    film = jnp.where(is_ground, wet[0] * (0.35 + 0.65 * puddle), 0.0)
    albedo = albedo * (1.0 - 0.5 * film)[:, None]
    dn = jnp.sum(d * normal, -1)
    refl = d - 2.0 * dn[:, None] * normal
    cos_i = jnp.clip(-dn, 0.0, 1.0)
    fresnel = 0.02 + 0.98 * (1.0 - cos_i) ** 5
    w = (fresnel * film)[:, None]
    spec = w * sky_radiance(refl, light)
    glint = w * 40.0 * jnp.exp((jnp.clip(refl @ light[0:3], -1.0, 1.0) - 1.0) / 0.003)[:, None]
    if lamps is not None:
        def body(acc, lamp):
            lv = lamp[None, 0:3] - p
            d2 = jnp.maximum(jnp.sum(lv * lv, -1), 1.0)
            ld = lv * jax.lax.rsqrt(d2)[:, None]
            lobe = jnp.exp((jnp.sum(refl * ld, -1) - 1.0) / 0.004)
            return acc + (lobe * 20.0 / d2)[:, None] * lamp[None, 3:6], None

        lg, _ = jax.lax.scan(body, jnp.zeros(p.shape, jnp.float32), lamps)
        spec = spec + w * lg
    return albedo, spec, glint


def motion_blur(img: Float[Array, "h w 3"], offsets: Int[Array, "k 2"], *,
                pad: int) -> Float[Array, "h w 3"]:
    """Linear motion blur: the mean of the image shifted by each of ``offsets`` (rows,
    columns; |offset| <= ``pad``), edges clamped."""
    H, W = img.shape[:2]
    padded = jnp.pad(img, ((pad, pad), (pad, pad), (0, 0)), mode="edge")

    def body(acc, o):
        return acc + jax.lax.dynamic_slice(padded, (pad + o[0], pad + o[1], 0), (H, W, 3)), None

    acc, _ = jax.lax.scan(body, jnp.zeros_like(img), offsets)
    return acc / offsets.shape[0]


MOTION_TAPS = 9
MOTION_PAD = 8


def motion_offsets(length_px: float, angle: float) -> np.ndarray:
    """(MOTION_TAPS, 2) int32 (row, column) shifts along a ``length_px`` line at ``angle``
    (radians from the image x axis), centred, at most ``MOTION_PAD``."""
    t = np.linspace(-0.5, 0.5, MOTION_TAPS) * min(length_px, 2 * MOTION_PAD)
    return np.stack([np.round(t * np.sin(angle)), np.round(t * np.cos(angle))], -1).astype(np.int32)


# ------------------------------------------------------------------------------------------
# Per-frame movers: tile binning
# ------------------------------------------------------------------------------------------


def _box_corners(center, half, yaw):
    s = jnp.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], jnp.float32)
    c, sn = jnp.cos(yaw), jnp.sin(yaw)
    lx = s[None, :, 0] * half[:, None, 0]
    ly = s[None, :, 1] * half[:, None, 1]
    lz = s[None, :, 2] * half[:, None, 2]
    x = center[:, None, 0] + c[:, None] * lx - sn[:, None] * ly
    y = center[:, None, 1] + sn[:, None] * lx + c[:, None] * ly
    z = center[:, None, 2] + lz
    return jnp.stack([x, y, z], -1)  # (m, 8, 3)


def _cyl_corners(center, z_range, radius):
    s = jnp.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)], jnp.float32)
    x = center[:, None, 0] + s[None, :, 0] * radius[:, None]
    y = center[:, None, 1] + s[None, :, 1] * radius[:, None]
    lo = jnp.stack([x, y, jnp.broadcast_to(z_range[:, None, 0], x.shape)], -1)
    hi = jnp.stack([x, y, jnp.broadcast_to(z_range[:, None, 1], x.shape)], -1)
    return jnp.concatenate([lo, hi], axis=1)


_NEAR = 0.1
_PAIRS = np.array([(i, j) for i in range(16) for j in range(i + 1, 16)], np.int32)


def _clipped_bbox(hom, n: int, margin: float):
    """Pixel bbox of the convex hull of the first ``n`` homogeneous points of each primitive,
    clipped to the camera's near plane: the hull's part in front is the hull of the points in
    front and of the near-plane crossings of all segments between points (exact bbox)."""
    big = 1e7
    h = hom[:, :n]
    z = h[..., 2]
    front = z >= _NEAR
    pairs = _PAIRS[(_PAIRS[:, 0] < n) & (_PAIRS[:, 1] < n)]
    a, b = h[:, pairs[:, 0]], h[:, pairs[:, 1]]
    za, zb = a[..., 2], b[..., 2]
    cross = (za - _NEAR) * (zb - _NEAR) < 0
    t = jnp.where(cross, (_NEAR - za) / jnp.where(cross, zb - za, 1.0), 0.0)
    c = a + t[..., None] * (b - a)
    pts = jnp.concatenate([h, c], axis=1)
    ok = jnp.concatenate([front, cross], axis=1)
    zz = jnp.maximum(pts[..., 2], _NEAR)
    u = pts[..., 0] / zz
    v = pts[..., 1] / zz
    umin = jnp.min(jnp.where(ok, u, big), 1) - margin
    umax = jnp.max(jnp.where(ok, u, -big), 1) + margin
    vmin = jnp.min(jnp.where(ok, v, big), 1) - margin
    vmax = jnp.max(jnp.where(ok, v, -big), 1) + margin
    return jnp.stack([umin, umax, vmin, vmax], -1), jnp.any(front, axis=1)


def _screen_boxes(corners, valid, P_34, width, height, sun, ground: rc.Ground, margin=2.0):
    """Pixel bounding boxes (umin, umax, vmin, vmax) of primitives (body) and of body + ground
    shadow (clipped to the near plane), plus a depth key for ordering."""
    zg = rc.ground_height(corners[..., 0], corners[..., 1], ground)
    h = jnp.maximum(corners[..., 2] - zg, 0.0)
    sz = jnp.maximum(sun[2], 0.05)
    shadow = corners - (h / sz)[..., None] * sun[None, None, :]
    pts = jnp.concatenate([corners, shadow], axis=1)  # (m, 16, 3)
    hom = jnp.concatenate([pts, jnp.ones(pts.shape[:-1] + (1,), pts.dtype)], -1) @ P_34.T
    body, body_front = _clipped_bbox(hom, 8, margin)
    both, both_front = _clipped_bbox(hom, 16, margin)
    zc = hom[..., 2]
    depth = jnp.min(jnp.where(zc[:, :8] > _NEAR, zc[:, :8], 1e4), axis=1)
    big = 1e7
    off = jnp.array([big, -big, big, -big], jnp.float32)
    body = jnp.where((valid & body_front)[:, None], body, off)
    both = jnp.where((valid & both_front)[:, None], both, off)
    del width, height
    return body, both, depth


def _tile_candidates(bbox, depth, width: int, height: int, k: int, tile: int = TILE):
    """(T, k) indices of the primitives whose box overlaps each tile, nearest first; -1 pads.
    Also returns the number of overlapping primitives per tile (to detect overflow)."""
    ntx, nty = -(-width // tile), -(-height // tile)
    ty, tx = jnp.meshgrid(jnp.arange(nty), jnp.arange(ntx), indexing="ij")
    u0 = (tx.reshape(-1) * tile).astype(jnp.float32) - 0.5
    v0 = (ty.reshape(-1) * tile).astype(jnp.float32) - 0.5
    u1, v1 = u0 + tile, v0 + tile
    ov = ((bbox[None, :, 1] >= u0[:, None]) & (bbox[None, :, 0] <= u1[:, None])
          & (bbox[None, :, 3] >= v0[:, None]) & (bbox[None, :, 2] <= v1[:, None]))
    score = jnp.where(ov, 1e6 - depth[None, :], -1.0)
    kk = min(k, bbox.shape[0])
    top, idx = jax.lax.top_k(score, kk)
    idx = jnp.where(top > 0, idx, -1).astype(jnp.int32)
    if kk < k:
        idx = jnp.pad(idx, ((0, 0), (0, k - kk)), constant_values=-1)
    return idx, jnp.sum(ov, axis=1)


class MoverBins(NamedTuple):
    """Per-tile candidate movers of one frame: primary-ray lists (body boxes) and shadow-ray
    lists (body + ground shadow), for boxes and cylinders, and which tiles have any."""

    cand_b: Int[Array, "t kb"]
    cand_c: Int[Array, "t kc"]
    shad_b: Int[Array, "t kb"]
    shad_c: Int[Array, "t kc"]
    active: Bool[Array, " t"]
    overflow: Int[Array, ""]


def bin_movers(
    movers: rc.Prims,
    ground: rc.Ground,
    P_34: Float[Array, "3 4"],
    light: Float[Array, "20"],
    *,
    width: int,
    height: int,
    k_box: int = 8,
    k_cyl: int = 4,
) -> MoverBins:
    """Candidate lists per 16x16 tile from the movers' projected boxes (nearest first)."""
    sun = light[0:3]
    b, c = movers.boxes, movers.cylinders
    bc = _box_corners(b.center, b.half, b.yaw)
    cc = _cyl_corners(c.center, c.z_range, c.radius)
    b_body, b_both, b_depth = _screen_boxes(bc, b.valid, P_34, width, height, sun, ground)
    c_body, c_both, c_depth = _screen_boxes(cc, c.valid, P_34, width, height, sun, ground)
    cand_b, nb = _tile_candidates(b_body, b_depth, width, height, k_box)
    cand_c, nc = _tile_candidates(c_body, c_depth, width, height, k_cyl)
    shad_b, sb = _tile_candidates(b_both, b_depth, width, height, k_box)
    shad_c, sc = _tile_candidates(c_both, c_depth, width, height, k_cyl)
    overflow = (jnp.sum(nb > k_box) + jnp.sum(nc > k_cyl) + jnp.sum(sb > k_box) + jnp.sum(sc > k_cyl)).astype(jnp.int32)
    active = jnp.any(shad_b >= 0, axis=1) | jnp.any(shad_c >= 0, axis=1)  # shadow lists include the bodies
    return MoverBins(cand_b, cand_c, shad_b, shad_c, active, overflow)


class FrameImage(NamedTuple):
    radiance: Float[Array, "t p 3"]
    label: Int[Array, "t p"]
    covered: Float[Array, "t p"]
    overflow: Int[Array, ""]


def _shade_tiles(t_static, point, dirs, sky_rad, sun_rad, label, origin, mp, box_mat, cyl_mat,
                 bins_sel, light, lamps=None):
    """Primary + shadow rays against the movers for a set of tiles (arrays (n, P, ...))."""
    sun = light[0:3]
    cand_b, cand_c, shad_b, shad_c = bins_sel
    n, P = t_static.shape
    o = jnp.broadcast_to(origin, (n, P, 3))
    hit = rc.cast_binned(o, dirs, mp, None, cand_b, cand_c, t_max=3000.0)
    covered = hit.t < t_static
    p_m = o + jnp.where(covered, hit.t, 0.0)[..., None] * dirs
    # one shadow ray per pixel from whatever it sees first, against the movers
    p_first = jnp.where(covered[..., None], p_m, point)
    sdir = jnp.broadcast_to(sun, p_first.shape)
    vis = jnp.where(rc.occluded_binned(p_first, sdir, mp, shad_b, shad_c, t_max=3000.0), 0.0, 1.0)
    kind = hit.kind.reshape(-1)
    index = hit.index.reshape(-1)
    mat = object_material(kind, index, box_mat, cyl_mat, cyl_mat[:1])
    nrm = hit.normal.reshape(-1, 3)
    alb = object_albedo(mat, kind, index, p_m.reshape(-1, 3), nrm, mp)
    cos_sun = jnp.clip(nrm @ sun, 0.0, 1.0)
    sky_fac = 0.5 * (1.0 + nrm[:, 2])
    visf = vis.reshape(-1)
    mover_rad = alb * (light[None, 3:6] * (cos_sun * visf)[:, None] + light[None, 6:9] * sky_fac[:, None])
    if lamps is not None:
        mover_rad = mover_rad + alb * lamp_irradiance(p_m.reshape(-1, 3), nrm, lamps)
    # glass and paint reflect some sky
    spec = 0.04 * (1.0 - jnp.abs(jnp.sum(nrm * dirs.reshape(-1, 3), -1)))
    mover_rad = mover_rad + spec[:, None] * light[None, 12:15]
    # skylight blocked next to and under vehicles / pedestrians (contact shadows)
    ao = _ambient_occlusion(point, mp, shad_b, shad_c)
    static_rad = sky_rad * ao[..., None] + sun_rad * vis[..., None]
    rad = jnp.where(covered[..., None], mover_rad.reshape(n, P, 3), static_rad)
    return rad, jnp.where(covered, 0, label), covered.astype(jnp.float32)


def _ambient_occlusion(point, mp: rc.Prims, cand_b, cand_c, reach: float = 0.35, depth: float = 0.65):
    """Sky visibility of ground points near the movers' footprints: ``1 - depth *
    exp(-d / reach)`` for the 2-D distance ``d`` outside a footprint (``1 - depth`` under it),
    multiplied over the tile's candidates whose bottom is near the ground."""
    x, y, z = point[..., 0], point[..., 1], point[..., 2]
    b, c = mp.boxes, mp.cylinders
    ao = jnp.ones(x.shape, jnp.float32)
    gb = rc._gather_fields(rc._box_fields(b), cand_b)  # (K, n, 1) each
    for k in range(cand_b.shape[1]):
        cx, cy, cz, hx, hy, hz, cs, sn, valid = (f[k] for f in gb)
        rx, ry = x - cx, y - cy
        qx = jnp.abs(cs * rx + sn * ry) - hx
        qy = jnp.abs(-sn * rx + cs * ry) - hy
        d = jnp.sqrt(jnp.maximum(qx, 0.0) ** 2 + jnp.maximum(qy, 0.0) ** 2)
        near_ground = (cz - hz) - z < 0.6
        f = 1.0 - depth * jnp.exp(-d / reach)
        ao = ao * jnp.where(valid & near_ground & (z < cz + hz), f, 1.0)
    gc = rc._gather_fields(rc._cylinder_fields(c), cand_c)
    for k in range(cand_c.shape[1]):
        cx, cy, z0, z1, r, valid = (f[k] for f in gc)
        d = jnp.maximum(jnp.sqrt((x - cx) ** 2 + (y - cy) ** 2) - r, 0.0)
        f = 1.0 - 0.5 * depth * jnp.exp(-d / (0.5 * reach))
        ao = ao * jnp.where(valid & (z0 - z < 0.3) & (z < z1), f, 1.0)
    return ao


def render_movers(
    static: StaticImage,
    origin: Float[Array, "3"],
    movers: rc.Prims,
    box_mat: Float[Array, "nb m"],
    cyl_mat: Float[Array, "nc m"],
    bins: MoverBins,
    light: Float[Array, "20"],
    lamps: Float[Array, "k 6"] | None = None,
    *,
    capacity: int,
) -> FrameImage:
    """Composites the moving objects (primary hits and cast shadows) over the static render.

    Only tiles with candidates are traced: up to ``capacity`` of them (static, bucketed by the
    caller from ``sum(bins.active)``) are gathered, traced and scattered back; the other tiles
    keep the static render. ``capacity`` below the number of active tiles drops the excess (a
    caller error; ``render_frame`` always passes enough). ``lamps`` (night) also light the
    movers.
    """
    T, P = static.t.shape
    no_sph = rc.Spheres(jnp.zeros((1, 3)), jnp.ones((1,)), jnp.zeros((1,), bool))
    mp = rc.Prims(movers.boxes, movers.cylinders, no_sph)
    idx = jnp.nonzero(bins.active, size=capacity, fill_value=T)[0]
    safe = jnp.clip(idx, 0, T - 1)
    sel = lambda a: a[safe]  # noqa: E731
    rad_a, lab_a, cov_a = _shade_tiles(
        sel(static.t), sel(static.point), sel(static.dirs), sel(static.sky_rad), sel(static.sun_rad),
        sel(static.label), origin, mp, box_mat, cyl_mat,
        (sel(bins.cand_b), sel(bins.cand_c), sel(bins.shad_b), sel(bins.shad_c)), light, lamps)
    rad = (static.sky_rad + static.sun_rad).at[idx].set(rad_a, mode="drop")
    label = static.label.at[idx].set(lab_a, mode="drop")
    covered = jnp.zeros((T, P), jnp.float32).at[idx].set(cov_a, mode="drop")
    return FrameImage(rad, label, covered, bins.overflow)


def tile_capacity(n_active: int, num_tiles: int) -> int:
    """Bucketed number of tiles to trace (few distinct compiled shapes): the next of
    ``num_tiles / 64 * 2**k`` at or above ``n_active``."""
    step = max(1, num_tiles // 64)
    cap = step
    while cap < n_active:
        cap *= 2
    return min(cap, num_tiles)


# ------------------------------------------------------------------------------------------
# Image formation
# ------------------------------------------------------------------------------------------


BLUR_RADIUS = 3


def blur(img, sigma):
    """Separable Gaussian blur of an (H, W, 3) image; ``sigma`` in pixels may be traced (the
    kernel radius is fixed at ``BLUR_RADIUS``)."""
    r = BLUR_RADIUS
    x = jnp.arange(-r, r + 1, dtype=jnp.float32)
    k = jnp.exp(-0.5 * (x / jnp.maximum(sigma, 1e-3)) ** 2)
    k = k / jnp.sum(k)
    pad = jnp.pad(img, ((r, r), (r, r), (0, 0)), mode="edge")
    H, W = img.shape[:2]
    acc = jnp.zeros((H + 2 * r, W, 3), img.dtype)
    for i in range(2 * r + 1):
        acc = acc + k[i] * pad[:, i:i + W]
    out = jnp.zeros((H, W, 3), img.dtype)
    for i in range(2 * r + 1):
        out = out + k[i] * acc[i:i + H]
    return out


def haze(radiance, t, light):
    """Aerial perspective: attenuation towards the horizon colour with distance."""
    tt = jnp.where(jnp.isfinite(t), t, 1e5)
    tau = jnp.exp(-tt / light[15])[..., None]
    air = _vec(light[12:15], radiance.ndim)  # the horizon sky's radiance
    return jnp.where(jnp.isfinite(t)[..., None], radiance * tau + air * (1.0 - tau), radiance)


def develop(
    radiance: Float[Array, "h w 3"],
    exposure: Float[Array, ""],
    style: Float[Array, "16"],
    noise: Float[Array, "h w 3"],
    blur_sigma: Float[Array, ""],
) -> Float[Array, "h w 3"]:
    """Camera: exposure, Poisson-Gaussian noise, vignetting, blur, colour, tone curve -> [0, 1]."""
    H, W = radiance.shape[:2]
    y = radiance * exposure
    yy, xx = jnp.meshgrid(jnp.linspace(-1.0, 1.0, H), jnp.linspace(-1.0, 1.0, W), indexing="ij")
    r2 = (xx * xx + yy * yy * (H / W) ** 2) / (1.0 + (H / W) ** 2)
    y = y * (1.0 - style[10] * r2)[..., None]
    y = y * _vec(style[1:4], 3)  # white balance
    var = style[7] * jnp.clip(y, 0.0, None) + style[8]
    y = y + jnp.sqrt(var) * noise
    y = blur(y, blur_sigma)
    # saturation about the luminance
    lum = (0.2126 * y[..., 0] + 0.7152 * y[..., 1] + 0.0722 * y[..., 2])[..., None]
    y = lum + (y - lum) * style[4]
    # filmic-ish tone curve with a soft shoulder, contrast and black lift, then sRGB
    y = jnp.clip(y, 0.0, None)
    y = y / (1.0 + 0.15 * y)  # highlight roll-off (still clips above ~1.2)
    y = jnp.clip(y * 1.15, 0.0, 1.0)
    g = jnp.where(y <= 0.0031308, 12.92 * y, 1.055 * jnp.power(jnp.maximum(y, 1e-8), 1 / 2.4) - 0.055)
    c = style[5]
    g = jnp.clip(0.5 + (g - 0.5) * c, 0.0, 1.0)
    g = style[6] + (1.0 - style[6]) * g
    return jnp.clip(g, 0.0, 1.0)


NIGHT_KEY = 0.5
"""Night frames meter a stop darker than day frames (randomized night scenes)."""


def auto_exposure(static_sun: np.ndarray, static_sky: np.ndarray, is_ground: np.ndarray, ev: float,
                  floor: float = 1e-4) -> float:
    """Average-metering auto exposure: the log-average luminance of the whole static frame
    (sky included, as a camera meters) maps to 0.15 (a slightly low key, so that bright paint
    and white cars keep detail), times ``2**ev``; the ground's median is kept between 0.05 and
    0.2 so that the road never turns black or white. Luminances below ``floor`` count as
    ``floor`` (a night camera, whose exposure the caller caps, meters down to 1e-9)."""
    rad = static_sun + static_sky
    lum = 0.2126 * rad[..., 0] + 0.7152 * rad[..., 1] + 0.0722 * rad[..., 2]
    key = float(np.exp(np.mean(np.log(np.maximum(lum, floor)))))
    exposure = 0.15 / max(key, floor)
    g = lum[is_ground > 0.5]
    if g.size:
        gm = float(np.median(g))
        exposure = float(np.clip(exposure, 0.05 / max(gm, floor), 0.2 / max(gm, floor)))
    return float(exposure * 2.0**ev)
