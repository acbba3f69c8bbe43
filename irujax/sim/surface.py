"""Ground appearance where a ray hits the ground: base material, painted decals, labels.

Two parts, both built once per scene on the host and evaluated in JAX at any ground points:

- **Regions**: a signed-distance raster (0.2 m, bilinear) to the road boundary (negative on the
  road) in the sensor frame: road asphalt, a darker gutter along the kerb, the sidewalk
  (concrete pavers with joints) and the verge (grass, dirt or plaza concrete) beyond it; each
  with procedural texture (``irujax.sim.texture``).
- **Decals** (``irujax.sim.layout.Decal``): paint and other ground marks, evaluated
  analytically (half-planes, rings, periodic dash/bar patterns), binned on a 1 m grid of cells
  that each list their overlapping decals in draw order. Paint carries a procedural wear mask
  (concentrated in wheel paths for stop lines and crossings) and a retro-reflective amplitude
  for the LiDAR.

Every sample is the box filter of the surface over a footprint parallelogram (a camera
pixel's ground extent, a LiDAR beam spot, a BEV cell), computed analytically, so one sample per
pixel is anti-aliased and thin far lines fade to partial coverage instead of flickering.

``evaluate`` returns, per point: linear RGB albedo, LiDAR diffuse reflectivity, retro
amplitude, the map-class label of the paint covering at least half of the footprint (not worn
away: labels describe the marking, as a map does), and a region code.
"""

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from irujax.sim import layout as L
from irujax.sim import raycast as rc
from irujax.sim import texture

# decal table columns
_HP = slice(0, 12)
_SHAPE, _RCX, _RCY, _RIN, _ROUT = 12, 13, 14, 15, 16
_PDX, _PDY, _POFF, _PPER, _PON = 17, 18, 19, 20, 21
_KIND, _LABEL, _ALB, _RHO, _RETRO, _WEAR, _SEED = 22, 23, slice(24, 27), 27, 28, 29, 30
_WDX, _WDY, _WOFF, _WPER, _SOFT = 31, 32, 33, 34, 35
NUM_COLUMNS = 36

REGION_ROAD = 0
REGION_SIDEWALK = 1
REGION_VERGE = 2


class SurfaceTables(NamedTuple):
    """Device arrays for ``evaluate`` (static shapes per scene).

    Decal tables are column-major, (36, Q); polygons and rings are binned separately (rings
    composite after polygons: manholes over paint, stains over everything).
    """

    poly_decals: Float[Array, "36 qp"]
    poly_lists: Int[Array, "cells kp"]
    ring_decals: Float[Array, "36 qr"]
    ring_lists: Int[Array, "cells kr"]
    sdf: Float[Array, "hx hy"]
    # [cell_x0, cell_y0, cell_size, ncx, ncy, sdf_x0, sdf_y0, sdf_res, nsx, nsy]
    geometry: Float[Array, "10"]
    # base material parameters (BaseMaterials.vector)
    base: Float[Array, "32"]


class SurfaceSample(NamedTuple):
    albedo: Float[Array, "n 3"]
    rho: Float[Array, " n"]
    retro: Float[Array, " n"]
    label: Int[Array, " n"]
    region: Int[Array, " n"]


# ------------------------------------------------------------------------------------------
# Host-side tables
# ------------------------------------------------------------------------------------------


def _half_planes(verts: np.ndarray) -> np.ndarray:
    """(4, 3) unit half-planes a x + b y + c <= 0 of a CCW convex polygon (k <= 4 vertices);
    missing edges are the null plane (0, 0, -1), always satisfied."""
    v = np.asarray(verts, float)
    out = []
    for i in range(len(v)):
        p, q = v[i], v[(i + 1) % len(v)]
        e = q - p
        n = np.array([e[1], -e[0]])  # outward for CCW
        n /= max(np.linalg.norm(n), 1e-12)
        out.append([n[0], n[1], -n @ p])
    while len(out) < 4:
        out.append([0.0, 0.0, -1.0])
    return np.array(out[:4])


def decal_table(decals: list[L.Decal]) -> np.ndarray:
    """The (Q, 36) float32 table of decals (at least one row; an empty table holds one decal
    that covers nothing)."""
    rows = []
    for d in decals:
        r = np.zeros(NUM_COLUMNS, np.float64)
        if d.shape == L.SHAPE_POLY:
            r[_HP] = _half_planes(d.verts).ravel()
        else:
            r[_SHAPE] = 1
            r[_RCX], r[_RCY], r[_RIN], r[_ROUT] = d.ring
        if d.pattern is not None:
            r[_PDX], r[_PDY], r[_POFF], r[_PPER], r[_PON] = d.pattern
        r[_KIND], r[_LABEL] = d.kind, d.label
        r[_ALB] = d.albedo
        r[_RHO], r[_RETRO], r[_WEAR], r[_SEED] = d.rho, d.retro, d.wear, d.seed
        if d.wheel is not None:
            r[_WDX], r[_WDY], r[_WOFF], r[_WPER] = d.wheel
        r[_SOFT] = d.soft
        rows.append(r)
    if not rows:
        r = np.zeros(NUM_COLUMNS)
        r[_HP] = np.tile([0.0, 0.0, 1.0], 4)  # never inside
        r[_ROUT] = -1.0
        r[_KIND] = L.DECAL_MULTIPLY
        r[_ALB] = 1.0
        r[_RHO] = 1.0
        rows.append(r)
    return np.asarray(rows, np.float32)


def _decal_polygon(d: L.Decal):
    import shapely

    if d.shape == L.SHAPE_POLY:
        return shapely.Polygon(d.verts)
    cx, cy, _, r = d.ring
    return shapely.Point(cx, cy).buffer(max(r, 1e-3), quad_segs=4)


def _bounds(decals: list[L.Decal]) -> tuple[float, float, float, float]:
    if not decals:
        return (0.0, 0.0, 1.0, 1.0)
    b = np.array([_decal_polygon(d).bounds for d in decals])
    return (float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max()))


def bin_decals(decals: list[L.Decal], cell: float = 1.0, k_minimum: int = 4, *, bounds=None):
    """Cell lists: every cell of a ``cell``-metre grid lists the decals that may touch it.

    Returns ``(lists (ncx*ncy, K) int32 with -1 padding, (x0, y0, cell, ncx, ncy))``; the lists
    are in draw order (decal index order). A decal is listed in every cell that its polygon,
    grown by 0.75 cell (more than the half diagonal) plus its soft edge, overlaps; a footprint
    filter wider than that (a LiDAR spot at long range) may miss a neighbouring cell's decal.
    """
    import cv2

    bx0, by0, bx1, by1 = _bounds(decals) if bounds is None else bounds
    x0 = math.floor(bx0 - 1.0)
    y0 = math.floor(by0 - 1.0)
    ncx = int(math.ceil((bx1 + 1.0 - x0) / cell))
    ncy = int(math.ceil((by1 + 1.0 - y0) / cell))
    counts = np.zeros((ncx, ncy), np.int32)
    members: list[np.ndarray] = []
    grow = 0.75 * cell
    for d in decals:
        g = _decal_polygon(d).buffer(grow + d.soft, quad_segs=2)
        coords = (np.asarray(g.exterior.coords) - [x0, y0]) / cell  # in cell units
        lo = np.maximum(np.floor(coords.min(0)).astype(int), 0)
        hi = np.minimum(np.ceil(coords.max(0)).astype(int) + 1, [ncx, ncy])
        w, h = hi - lo
        mask = np.zeros((h, w), np.uint8)  # rows = y, cols = x
        pts = np.round((coords - lo - 0.5) * 16).astype(np.int32)
        cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)
        for cxy in np.floor(coords).astype(int) - lo:  # thin shapes: the vertices' cells too
            if 0 <= cxy[0] < w and 0 <= cxy[1] < h:
                mask[cxy[1], cxy[0]] = 1
        iy, ix = np.nonzero(mask)
        cells = np.stack([ix + lo[0], iy + lo[1]], 1)
        members.append(cells)
        counts[cells[:, 0], cells[:, 1]] += 1
    K = int(max(counts.max() if decals else 1, 1))
    K = rc.bucket_capacity(K, k_minimum)
    lists = np.full((ncx * ncy, K), -1, np.int32)
    fill = np.zeros(ncx * ncy, np.int32)
    for i, cells in enumerate(members):
        flat = cells[:, 0] * ncy + cells[:, 1]
        lists[flat, fill[flat]] = i
        fill[flat] += 1
    return lists, (float(x0), float(y0), float(cell), ncx, ncy)


def road_sdf(road_polygon, *, x_range=(-40.0, 260.0), y_range=(-220.0, 220.0), res: float = 0.2):
    """Signed distance (metres, negative inside the road) on a raster indexed ``[ix, iy]``;
    returns ``(sdf, (x0, y0, res, nx, ny))``."""
    import cv2

    nx = int(round((x_range[1] - x_range[0]) / res))
    ny = int(round((y_range[1] - y_range[0]) / res))
    mask = np.zeros((ny, nx), np.uint8)
    polys = [road_polygon] if road_polygon.geom_type == "Polygon" else list(road_polygon.geoms)
    for p in polys:
        ext = ((np.asarray(p.exterior.coords) - [x_range[0], y_range[0]]) / res - 0.5) * 16
        cv2.fillPoly(mask, [np.round(ext).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
        for hole in p.interiors:
            h = ((np.asarray(hole.coords) - [x_range[0], y_range[0]]) / res - 0.5) * 16
            cv2.fillPoly(mask, [np.round(h).astype(np.int32)], 0, lineType=cv2.LINE_8, shift=4)
    inside = mask.astype(bool)
    # exact Euclidean distance (in cells) to the nearest cell of the other side
    d_out = cv2.distanceTransform((~inside).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_in = cv2.distanceTransform(inside.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    sdf = np.where(inside, -(d_in - 0.5) * res, (d_out - 0.5) * res)
    return sdf.T.astype(np.float32), (float(x_range[0]), float(y_range[0]), float(res), nx, ny)


@dataclasses.dataclass(frozen=True)
class BaseMaterials:
    """Scene-wide ground materials (linear albedo, LiDAR reflectivity, texture scales)."""

    asphalt: tuple[float, float, float]
    asphalt_rho: float
    asphalt_grain: float  # fine aggregate noise amplitude
    asphalt_blotch: float  # large-scale discoloration amplitude
    sidewalk: tuple[float, float, float]
    sidewalk_rho: float
    tile: float  # paver size, metres
    tile_angle: float
    verge: tuple[float, float, float]
    verge_rho: float
    verge_kind: int  # 0 grass, 1 dirt, 2 plaza
    sidewalk_width: float
    seed: float
    flat: bool = False  # no procedural texture (stones, paver tones and joints, verge patches;
    # asphalt grain and blotches are off through their amplitudes)

    def vector(self) -> np.ndarray:
        v = np.zeros(32, np.float32)
        v[0:3] = self.asphalt
        v[3], v[4], v[5] = self.asphalt_rho, self.asphalt_grain, self.asphalt_blotch
        v[6:9] = self.sidewalk
        v[9], v[10], v[11] = self.sidewalk_rho, self.tile, self.tile_angle
        v[12:15] = self.verge
        v[15], v[16], v[17], v[18] = self.verge_rho, self.verge_kind, self.sidewalk_width, self.seed
        v[19] = float(self.flat)
        return v


def draw_base_materials(rng: np.random.Generator, sidewalk_width: float) -> BaseMaterials:
    """Random scene materials: asphalt from fresh (albedo 0.05) to aged (0.18), tints, pavers,
    verge kind."""
    a = float(rng.uniform(0.05, 0.18))
    tint = rng.uniform(0.94, 1.06, 3)
    s = float(rng.uniform(0.22, 0.42))
    stint = rng.uniform(0.9, 1.1, 3) * np.array([1.0, 0.97, 0.92])
    kind = int(rng.choice(3, p=[0.5, 0.2, 0.3]))
    if kind == 0:
        verge = (rng.uniform(0.04, 0.1), rng.uniform(0.1, 0.2), rng.uniform(0.03, 0.07))
        verge_rho = float(rng.uniform(0.35, 0.55))
    elif kind == 1:
        g = rng.uniform(0.12, 0.25)
        verge = (g * 1.1, g, g * 0.8)
        verge_rho = float(rng.uniform(0.2, 0.35))
    else:
        g = rng.uniform(0.25, 0.45)
        verge = (g, g * 0.98, g * 0.95)
        verge_rho = float(rng.uniform(0.25, 0.4))
    return BaseMaterials(
        asphalt=tuple(float(a * t) for t in tint),
        # 905 nm: fresh asphalt 0.05-0.10, aged 0.10-0.20, tracking the tone
        asphalt_rho=float(np.clip(0.07 + 0.8 * (a - 0.05) + rng.normal(0.0, 0.015), 0.07, 0.22)),
        asphalt_grain=float(rng.uniform(0.15, 0.45)), asphalt_blotch=float(rng.uniform(0.05, 0.3)),
        sidewalk=tuple(float(s * t) for t in stint), sidewalk_rho=float(rng.uniform(0.25, 0.4)),
        tile=float(rng.choice([0.3, 0.4, 0.5, 0.6])), tile_angle=float(rng.uniform(0, math.pi)),
        verge=tuple(float(v) for v in verge), verge_rho=verge_rho, verge_kind=kind,
        sidewalk_width=float(sidewalk_width), seed=float(rng.uniform(0, 1000)))


def draw_wide_materials(S, sidewalk_width: float) -> BaseMaterials:
    """Randomized scene materials (``irujax.sim.domain.WIDE``, groups rendering and lidar):
    flat or textured ground, asphalt from fresh to concrete-light, bright or dark sidewalks
    and verges for the LiDAR."""
    rng = S.rng
    flat = S.choice("asphalt_texture") == "flat"
    a = S.uniform("asphalt_albedo")
    tint = rng.uniform(0.94, 1.06, 3)
    s = S.uniform("sidewalk_albedo")
    stint = rng.uniform(0.9, 1.1, 3) * np.array([1.0, 0.97, 0.92])
    kind = int(rng.choice(3, p=[0.5, 0.2, 0.3]))
    if kind == 0:
        verge = (rng.uniform(0.04, 0.1), rng.uniform(0.1, 0.2), rng.uniform(0.03, 0.07))
    elif kind == 1:
        g = rng.uniform(0.12, 0.25)
        verge = (g * 1.1, g, g * 0.8)
    else:
        g = rng.uniform(0.25, 0.45)
        verge = (g, g * 0.98, g * 0.95)
    # 905 nm asphalt reflectivity tracks the tone (fresh 0.05-0.10, aged 0.10-0.20), as in
    # the default draw, over the wider tone range
    asphalt_rho = float(np.clip(0.07 + 0.8 * (a - 0.05) + rng.normal(0.0, 0.015), 0.05, 0.3))
    return BaseMaterials(
        asphalt=tuple(float(a * t) for t in tint), asphalt_rho=asphalt_rho,
        asphalt_grain=0.0 if flat else float(rng.uniform(0.1, 0.5)),
        asphalt_blotch=0.0 if flat else float(rng.uniform(0.0, 0.35)),
        sidewalk=tuple(float(s * t) for t in stint), sidewalk_rho=S.uniform("sidewalk_rho"),
        tile=float(rng.choice([0.3, 0.4, 0.5, 0.6])), tile_angle=float(rng.uniform(0, math.pi)),
        verge=tuple(float(v) for v in verge), verge_rho=S.uniform("verge_rho"), verge_kind=kind,
        sidewalk_width=float(sidewalk_width), seed=float(rng.uniform(0, 1000)), flat=flat)


def build_tables(decals: list[L.Decal], road_polygon, materials: BaseMaterials) -> SurfaceTables:
    """Device tables of a layout's decals, road polygon (shapely) and base materials."""
    polys = [d for d in decals if d.shape == L.SHAPE_POLY]
    rings = [d for d in decals if d.shape == L.SHAPE_RING]
    bounds = _bounds(decals)
    plists, (cx0, cy0, cs, ncx, ncy) = bin_decals(polys, bounds=bounds)
    rlists, _ = bin_decals(rings, bounds=bounds)
    sdf, (sx0, sy0, sr, nsx, nsy) = road_sdf(road_polygon)
    geom = np.array([cx0, cy0, cs, ncx, ncy, sx0, sy0, sr, nsx, nsy], np.float32)
    return SurfaceTables(jnp.asarray(_pad_rows(decal_table(polys), 128).T), jnp.asarray(_pad_rows(plists, 16384, -1)),
                         jnp.asarray(_pad_rows(decal_table(rings), 32).T), jnp.asarray(_pad_rows(rlists, 16384, -1)),
                         jnp.asarray(sdf), jnp.asarray(geom), jnp.asarray(materials.vector()))


def _pad_rows(a: np.ndarray, minimum: int, fill=0):
    """Pads the first axis up to ``raycast.bucket_capacity`` (few compiles across scenes)."""
    n = a.shape[0]
    m = rc.bucket_capacity(n, minimum)
    out = np.full((m,) + a.shape[1:], fill, a.dtype)
    out[:n] = a
    return out


# ------------------------------------------------------------------------------------------
# Evaluation (JAX)
# ------------------------------------------------------------------------------------------


def _sdf_lookup(x, y, sdf, geom):
    x0, y0, res = geom[5], geom[6], geom[7]
    nx, ny = sdf.shape
    fx = jnp.clip((x - x0) / res - 0.5, 0.0, nx - 1.001)
    fy = jnp.clip((y - y0) / res - 0.5, 0.0, ny - 1.001)
    ix = jnp.floor(fx).astype(jnp.int32)
    iy = jnp.floor(fy).astype(jnp.int32)
    tx = fx - ix.astype(jnp.float32)
    ty = fy - iy.astype(jnp.float32)
    flat = sdf.reshape(-1)
    i00 = ix * ny + iy
    a = jnp.take(flat, i00)
    b = jnp.take(flat, i00 + ny)
    c = jnp.take(flat, i00 + 1)
    d = jnp.take(flat, i00 + ny + 1)
    return (a * (1 - tx) + b * tx) * (1 - ty) + (c * (1 - tx) + d * tx) * ty


def _base(x, y, footprint, t: SurfaceTables):
    """Base ground albedo (3 channels), reflectivity and region per point."""
    m = t.base
    seed = m[18]
    sd = _sdf_lookup(x, y, t.sdf, t.geometry)
    sw = m[17]
    region = jnp.where(sd < 0, REGION_ROAD, jnp.where(sd < sw, REGION_SIDEWALK, REGION_VERGE))
    # asphalt: fine aggregate grain, mid mottling, large blotches, bright stones, gutter
    grain = texture.fbm(x, y, 0.08, 3, 11.0, footprint) - 0.5
    mottle = texture.fbm(x, y, 1.2, 2, 23.0, footprint) - 0.5
    blotch = texture.fbm(x, y, 9.0, 2, 37.0, footprint) - 0.5
    stones = texture.value_noise(x, y, 0.02, jnp.float32(5.0))
    fine_vis = jnp.clip(2.0 - 2.0 * footprint / 0.01, 0.0, 1.0)
    k = 1.0 - m[19]  # texture on (1) or flat (0)
    stone = jnp.where(stones > 0.93, 0.6 * k, 0.0) * fine_vis
    f_asph = 1.0 + m[4] * grain + 0.5 * m[4] * mottle + m[5] * 2.0 * blotch + stone
    gutter = jnp.where(sd < 0, jnp.clip(1.0 + sd / 0.5, 0.0, 1.0), 0.0)
    f_asph = f_asph * (1.0 - 0.35 * gutter)
    rho_asph = m[3] * (1.0 + 0.5 * m[4] * grain + m[5] * blotch)
    # sidewalk pavers: tile grid with dark joints and per-tile tone
    ca, sa = jnp.cos(m[11]), jnp.sin(m[11])
    u = (ca * x + sa * y) / m[10]
    v = (-sa * x + ca * y) / m[10]
    fu, fv = u - jnp.floor(u), v - jnp.floor(v)
    joint = ((fu < 0.04) | (fv < 0.04)) & (footprint < 0.3 * m[10])
    tile_tone = texture.hash2(jnp.floor(u).astype(jnp.int32), jnp.floor(v).astype(jnp.int32),
                              jnp.int32(3)) - 0.5
    joint = joint & (m[19] < 0.5)
    f_side = ((1.0 + 0.25 * k * tile_tone + 0.3 * k * grain) * jnp.where(joint, 0.6, 1.0)
              * (1.0 + 0.3 * k * blotch))
    # verge: grass / dirt / plaza with coarse patchiness
    patch = texture.fbm(x, y, 3.0, 2, 53.0, footprint) - 0.5
    f_verge = 1.0 + 0.6 * k * patch + 0.4 * k * grain
    road = region == REGION_ROAD
    side = region == REGION_SIDEWALK
    chans = []
    for c in range(3):
        chans.append(jnp.clip(jnp.where(road, m[c] * f_asph, jnp.where(side, m[6 + c] * f_side,
                                                                         m[12 + c] * f_verge)), 0.0, 1.0))
    rho = jnp.where(road, rho_asph, jnp.where(side, m[9] * (1 + 0.2 * k * tile_tone),
                                              m[15] * (1 + 0.3 * k * patch)))
    del seed
    return chans, jnp.clip(rho, 0.01, 1.0), region.astype(jnp.int32)


def _box_cover(sd, inv_width):
    """Box-filtered coverage of the half-plane ``sd <= 0`` over a footprint ``1/inv_width``."""
    return jnp.clip(0.5 - sd * inv_width, 0.0, 1.0)


def _square_wave_integral(q, period, inv_period, on):
    """Integral over [0, q] of the periodic indicator ``(t mod period) < on``."""
    k = jnp.floor(q * inv_period)
    return k * on + jnp.minimum(q - k * period, on)


def _footprint(jac, soft):
    jux, juy, jvx, jvy = jac

    def inv_extent(nx, ny):
        e = jnp.abs(nx * jux + ny * juy) + jnp.abs(nx * jvx + ny * jvy)
        return 1.0 / (jnp.maximum(e, 1e-4) + soft)

    return inv_extent


def _paint_keep(r, x, y, keep_noise, wheel: bool):
    """Fraction of paint left by wear (1 for non-paint decals)."""
    if wheel:
        wper = r[_WPER]
        W = jnp.where(wper > 0, wper, 1.0)
        qw = r[_WDX] * x + r[_WDY] * y - r[_WOFF]
        mw = qw - W * jnp.floor(qw / W)
        dw = jnp.minimum(jnp.abs(mw - (0.5 * W - 0.85)), jnp.abs(mw - (0.5 * W + 0.85)))
        boost = jnp.where(wper > 0, jnp.clip(1.0 - (dw * 2.0) ** 2, 0.0, 1.0), 0.0)
        wear = r[_WEAR] * (0.6 + 1.6 * boost)
    else:
        wear = r[_WEAR] * 0.6
    keep = jnp.clip((keep_noise - wear) * (1.0 / 0.08) + 0.5, 0.0, 1.0)
    return jnp.where((r[_KIND] == L.DECAL_PAINT) & (wear > 0), keep, 1.0)


def _poly_coverage(x, y, jac, r, keep_noise):
    """Footprint coverage (no wear) and visible coverage of one polygon decal per point.

    ``r`` is the decal's columns, each (n,). Coverage is the box filter of the decal over the
    point's footprint parallelogram (spanned by ``jac``), computed separably: per edge the
    filtered half-plane, combined as ``1 - sum(1 - c_i)`` (exact for slabs, i.e. lines and
    bars), times the filtered dash / bar pattern (the exact integral of the square wave).
    """
    inv_extent = _footprint(jac, r[_SOFT])
    outside = jnp.zeros_like(x)
    for i in range(4):
        a, b, c = r[3 * i], r[3 * i + 1], r[3 * i + 2]
        outside = outside + (1.0 - _box_cover(a * x + b * y + c, inv_extent(a, b)))
    cov = jnp.clip(1.0 - outside, 0.0, 1.0)
    per = r[_PPER]
    has = per > 0
    P = jnp.where(has, per, 1.0)
    iP = 1.0 / P
    on = jnp.where(has, r[_PON], 1.0)
    iw = inv_extent(r[_PDX], r[_PDY])
    hw = 0.5 / iw
    q = r[_PDX] * x + r[_PDY] * y - r[_POFF]
    q0 = q - P * jnp.floor(q * iP)  # in [0, P): keeps the integral well conditioned
    f_pat = (_square_wave_integral(q0 + hw, P, iP, on) - _square_wave_integral(q0 - hw, P, iP, on)) * iw
    cov = cov * jnp.where(has, jnp.clip(f_pat, 0.0, 1.0), 1.0)
    return cov, cov * _paint_keep(r, x, y, keep_noise, True)


def _ring_coverage(x, y, jac, r, keep_noise):
    """As ``_poly_coverage`` for a ring / disc decal (a slab in the radial direction)."""
    inv_extent = _footprint(jac, r[_SOFT])
    dx, dy = x - r[_RCX], y - r[_RCY]
    rad = jnp.sqrt(dx * dx + dy * dy)
    irs = 1.0 / jnp.maximum(rad, 1e-6)
    iw = inv_extent(dx * irs, dy * irs)
    c_out = _box_cover(rad - r[_ROUT], iw)
    c_in = _box_cover(r[_RIN] - rad, iw)
    cov = jnp.clip(c_out + c_in - 1.0, 0.0, 1.0)
    return cov, cov * _paint_keep(r, x, y, keep_noise, False)


def _composite(carry, r, foot, cov, valid):
    """Composites one decal over the running (r, g, b, rho, retro, label, label_cov).

    Channels are separate (n,) arrays: XLA on CPU fuses those chains, whereas (n, 3)
    broadcasts materialise every step (measured ~10x slower).
    """
    ar, ag, ab, rho, retro, label, label_cov = carry
    cov = jnp.where(valid, cov, 0.0)
    foot = jnp.where(valid, foot, 0.0)
    kind = r[_KIND]
    paint = kind == L.DECAL_PAINT
    mult = kind == L.DECAL_MULTIPLY
    repl = kind == L.DECAL_REPLACE
    keep = 1.0 - cov

    def over(base, value):
        return jnp.where(mult, base * (keep + cov * value), base * keep + cov * value)

    ar, ag, ab = over(ar, r[24]), over(ag, r[25]), over(ab, r[26])
    rr = r[_RHO]
    rho = over(rho, rr)
    retro = jnp.where(paint, retro * keep + cov * r[_RETRO],
                      jnp.where(mult, retro * (keep + cov * rr), retro * keep))
    # label: the paint (map class, or distractor = background) covering most of the
    # footprint; a manhole cover over paint removes it
    take = (paint | repl) & (foot > label_cov)
    lab = r[_LABEL].astype(jnp.int32)
    label = jnp.where(take, jnp.where(paint, lab, 0), label)
    label_cov = jnp.where(take, foot, label_cov)
    return ar, ag, ab, rho, retro, label, label_cov


def _evaluate_chunk(x, y, jac4, t: SurfaceTables):
    jac = (jac4[:, 0], jac4[:, 1], jac4[:, 2], jac4[:, 3])
    fp = jnp.maximum(jnp.hypot(jac[0], jac[1]), jnp.hypot(jac[2], jac[3]))
    chans, rho, region = _base(x, y, fp, t)
    seed = t.base[18]
    wn = (0.65 * texture.value_noise(x, y, 0.25, seed + 101.0)
          + 0.35 * texture.value_noise(x, y, 0.07, seed + 202.0))
    wn = jnp.clip(0.5 + (wn - 0.5) * 1.6, 0.0, 1.0)  # spread towards [0, 1]
    g = t.geometry
    cx = jnp.floor((x - g[0]) / g[2])
    cy = jnp.floor((y - g[1]) / g[2])
    inside = (cx >= 0) & (cx < g[3]) & (cy >= 0) & (cy < g[4])
    cell = jnp.where(inside, cx * g[4] + cy, 0.0).astype(jnp.int32)
    carry = (chans[0], chans[1], chans[2], rho, jnp.zeros_like(rho),
             jnp.zeros(x.shape, jnp.int32), jnp.zeros_like(x))
    for lists, table, fn in ((t.poly_lists, t.poly_decals, _poly_coverage),
                             (t.ring_lists, t.ring_decals, _ring_coverage)):
        nq = table.shape[1]
        K = lists.shape[1]
        flat_lists = lists.reshape(-1)

        def body(carry, k, flat_lists=flat_lists, table=table, fn=fn, nq=nq, K=K):
            idx = jnp.where(inside, jnp.take(flat_lists, cell * K + k), -1)
            ci = jnp.clip(idx, 0, nq - 1)
            # one 1-D gather per column: XLA fuses these into the elementwise code (a 2-D row
            # gather is ~20x slower on CPU)
            r = [jnp.take(table[i], ci) for i in range(NUM_COLUMNS)]
            foot, cov = fn(x, y, jac, r, wn)
            return _composite(carry, r, foot, cov, idx >= 0), None

        carry, _ = jax.lax.scan(body, carry, jnp.arange(K, dtype=jnp.int32))
    ar, ag, ab, rho, retro, label, label_cov = carry
    albedo = jnp.clip(jnp.stack([ar, ag, ab], axis=-1), 0.0, 1.0)
    label = jnp.where(label_cov >= 0.5, label, 0)
    return albedo, rho, retro, label, region


def evaluate(
    xy: Float[Array, "n 2"],
    jacobian: Float[Array, "n 4"],
    tables: SurfaceTables,
    *,
    chunk: int = 1 << 18,
) -> SurfaceSample:
    """Ground appearance at planar points ``xy`` (sensor frame), box-filtered over footprints.

    Args:
      xy: (N, 2) ground points.
      jacobian: (N, 4) the footprint of each sample as two ground vectors ``[jux, juy, jvx,
        jvy]`` (a pixel's ground extent per image column and row, a LiDAR beam's spot, or a
        grid cell ``[cell, 0, 0, cell]``); coverage and labels are averages over it.
      tables: from ``build_tables``.
      chunk: points per sequential block (bounds the memory of intermediates).

    Returns:
      ``SurfaceSample``: linear RGB albedo, LiDAR diffuse reflectivity, retro amplitude, the
      map-class label of the paint covering at least half of the footprint (wear ignored:
      the label is the marking, as in a map), and the region code.
    """
    n = xy.shape[0]
    c = min(chunk, max(n, 1))
    pad = (-n) % c
    x = jnp.pad(xy[:, 0], (0, pad)).reshape(-1, c)
    y = jnp.pad(xy[:, 1], (0, pad)).reshape(-1, c)
    j = jnp.pad(jacobian, ((0, pad), (0, 0)), constant_values=0.01).reshape(-1, c, 4)
    out = jax.lax.map(lambda a: _evaluate_chunk(a[0], a[1], a[2], tables), (x, y, j))
    albedo, rho, retro, label, region = (o.reshape((-1,) + o.shape[2:])[:n] for o in out)
    return SurfaceSample(albedo, rho, retro, label, region)
