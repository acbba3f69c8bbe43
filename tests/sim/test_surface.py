"""Ground surface: box-filtered decal coverage, labels and binning against float64 references."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely

from irujax.sim import layout as L
from irujax.sim import surface as S

N_SUB = 48  # reference sub-samples per footprint axis: sampling error ~ 1/48


def _ref_inside(d: L.Decal, x, y):
    """float64 point-in-decal (polygon or ring) times the periodic pattern."""
    if d.shape == L.SHAPE_POLY:
        v = np.asarray(d.verts, float)
        inside = np.ones_like(x, bool)
        for i in range(len(v)):
            p, q = v[i], v[(i + 1) % len(v)]
            inside &= (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0]) >= 0
    else:
        cx, cy, ri, ro = d.ring
        r = np.hypot(x - cx, y - cy)
        inside = (r >= ri) & (r <= ro)
    if d.pattern is not None:
        dx, dy, off, per, on = d.pattern
        q = dx * x + dy * y - off
        inside &= np.mod(q, per) < on
    return inside


def _ref_coverage(d, xy, jac):
    a = (np.arange(N_SUB) + 0.5) / N_SUB - 0.5
    A, B = np.meshgrid(a, a, indexing="ij")
    out = np.zeros(len(xy))
    for k, (p, j) in enumerate(zip(xy, jac)):
        x = p[0] + A * j[0] + B * j[2]
        y = p[1] + A * j[1] + B * j[3]
        out[k] = _ref_inside(d, x, y).mean()
    return out


def _tables(decals):
    mats = S.draw_base_materials(np.random.default_rng(0), 3.0)
    return S.build_tables(decals, shapely.box(-100, -100, 100, 100), mats)


def _paint(verts, *, pattern=None, label=1, albedo=(0.8, 0.7, 0.6), wear=0.0):
    return L.Decal(kind=L.DECAL_PAINT, shape=L.SHAPE_POLY, verts=L._ccw(np.asarray(verts, float)),
                   pattern=pattern, label=label, albedo=albedo, rho=0.6, retro=1.0, wear=wear)


def _rect(cx, cy, L_, W, ang):
    c, s = math.cos(ang), math.sin(ang)
    R = np.array([[c, -s], [s, c]])
    return np.array([cx, cy]) + (np.array([[-L_, -W], [L_, -W], [L_, W], [-L_, W]]) / 2) @ R.T


def _eval(xy, jac, tables, jit):
    fn = (lambda a, b, t: S.evaluate(a, b, t, chunk=256))
    fn = jax.jit(fn) if jit else fn
    return fn(jnp.asarray(xy, jnp.float32), jnp.asarray(jac, jnp.float32), tables)


def _coverage_via_albedo(out, base_albedo, decal_albedo):
    """Recovers the coverage c from albedo = base (1 - c) + decal c (channel 0)."""
    a = np.asarray(out.albedo, np.float64)[:, 0]
    return (a - base_albedo) / (decal_albedo - base_albedo)


@pytest.mark.parametrize("jit", [False, True])
def test_axis_aligned_coverage_is_exact(jit, rng):
    """Square footprints over axis-aligned lines, bars and dashes: the separable box filter is
    the exact area fraction."""
    decals = [
        _paint(_rect(0.0, 0.0, 8.0, 0.15, 0.0)),  # a 15 cm line along x
        # a zebra whose outline edges lie in gaps, as the layout builds it
        _paint(_rect(0.0, 5.0, 6.0, 3.6, 0.0), pattern=(0.0, 1.0, 3.5, 1.05, 0.45), label=3),
        _paint(_rect(0.0, -5.0, 12.0, 0.12, 0.0), pattern=(1.0, 0.0, -6.0, 6.0, 2.0)),  # dashes
    ]
    tables = _tables(decals)
    n = 400
    xy = np.c_[rng.uniform(-6.5, 6.5, n), rng.choice([0.0, 5.0, -5.0], n) + rng.uniform(-1.7, 1.7, n)]
    cell = rng.uniform(0.02, 0.4, n)
    jac = np.c_[cell, np.zeros(n), np.zeros(n), cell]
    out = _eval(xy, jac, tables, jit)
    # compare the label rule and the coverage-derived label against the reference per decal
    ref = np.stack([_ref_coverage(d, xy, jac) for d in decals], 1)
    best = ref.max(1)
    lab_ref = np.where(best >= 0.5, np.array([1, 3, 1])[ref.argmax(1)], 0)
    clear = np.abs(best - 0.5) > 0.05
    np.testing.assert_array_equal(np.asarray(out.label)[clear], lab_ref[clear])
    # exact coverage through the albedo mix (base albedo varies; use a neutral base)
    base = np.asarray(S._base(jnp.asarray(xy[:, 0], jnp.float32), jnp.asarray(xy[:, 1], jnp.float32),
                              jnp.asarray(cell, jnp.float32), tables)[0][0], np.float64)
    cov = (np.asarray(out.albedo, np.float64)[:, 0] - base) / (0.8 - base)
    np.testing.assert_allclose(cov, ref.max(1), atol=0.035)  # 1/48 sampling + float32


def test_rotated_footprints_are_close(rng):
    """Pixel-like parallelogram footprints over rotated lines: approximate but close."""
    ang = 0.6
    d = _paint(_rect(0.0, 0.0, 10.0, 0.12, ang))
    tables = _tables([d])
    n = 300
    t = rng.uniform(-4, 4, n)
    off = rng.uniform(-0.4, 0.4, n)
    xy = np.c_[t * math.cos(ang) - off * math.sin(ang), t * math.sin(ang) + off * math.cos(ang)]
    jac = np.c_[rng.uniform(0.01, 0.05, n), rng.uniform(-0.01, 0.01, n), rng.uniform(-0.05, 0.05, n),
                rng.uniform(0.05, 0.4, n)]
    out = _eval(xy, jac, tables, True)
    base = np.asarray(S._base(jnp.asarray(xy[:, 0], jnp.float32), jnp.asarray(xy[:, 1], jnp.float32),
                              jnp.asarray(np.hypot(jac[:, 2], jac[:, 3]), jnp.float32), tables)[0][0])
    cov = (np.asarray(out.albedo)[:, 0] - base) / (0.8 - base)
    ref = _ref_coverage(d, xy, jac)
    err = np.abs(cov - ref)
    assert err.mean() < 0.04 and err.max() < 0.25, (err.mean(), err.max())


def test_rings_and_multiply_decals(rng):
    ring = L.Decal(kind=L.DECAL_REPLACE, shape=L.SHAPE_RING, ring=(2.0, 3.0, 0.2, 0.4), albedo=(0.1, 0.1, 0.1),
                   rho=0.2)
    patch = L.Decal(kind=L.DECAL_MULTIPLY, shape=L.SHAPE_POLY, verts=L._ccw(_rect(-3.0, -3.0, 2.0, 2.0, 0.3)),
                    albedo=(0.5, 0.5, 0.5), rho=0.5)
    tables = _tables([patch, ring])
    xy = np.array([[2.0, 3.3], [2.0, 3.0], [-3.0, -3.0], [20.0, 20.0]])
    jac = np.tile([0.01, 0, 0, 0.01], (4, 1))
    out = _eval(xy, jac, tables, False)
    base_alb, base_rho, _ = S._base(*(jnp.asarray(v, jnp.float32) for v in (xy[:, 0], xy[:, 1], jac[:, 0])),
                                    tables)
    base0 = np.asarray(base_alb[0])
    a = np.asarray(out.albedo)[:, 0]
    np.testing.assert_allclose(a[0], 0.1, atol=1e-6)  # inside the ring: replaced
    np.testing.assert_allclose(a[1], base0[1], atol=1e-6)  # ring hole: base
    np.testing.assert_allclose(a[2], 0.5 * base0[2], rtol=1e-5)  # patch multiplies
    np.testing.assert_allclose(np.asarray(out.rho)[2], 0.5 * np.asarray(base_rho)[2], rtol=1e-5)
    np.testing.assert_allclose(a[3], base0[3], atol=1e-6)
    assert np.asarray(out.label).tolist() == [0, 0, 0, 0]


def test_label_ignores_wear_but_albedo_does_not(rng):
    """Labels describe the marking; wear removes paint from the image but not the label."""
    d = _paint(_rect(0.0, 0.0, 20.0, 4.0, 0.2), wear=0.6)
    tables = _tables([d])
    xy = np.c_[rng.uniform(-5, 5, 2000), rng.uniform(-1, 1, 2000)]
    jac = np.tile([0.01, 0, 0, 0.01], (2000, 1))
    out = _eval(xy, jac, tables, True)
    assert np.all(np.asarray(out.label) == 1)
    a = np.asarray(out.albedo)[:, 0]
    worn = np.mean(a < 0.5)
    assert 0.1 < worn < 0.9, worn  # a substantial, partial fraction of the paint is gone


def test_distractor_paint_is_background(rng):
    arrow = _paint(_rect(0.0, 0.0, 3.0, 0.3, 0.0), label=0)
    tables = _tables([arrow])
    out = _eval(np.array([[0.0, 0.0], [0.5, 0.0]]), np.tile([0.01, 0, 0, 0.01], (2, 1)), tables, False)
    assert np.asarray(out.label).tolist() == [0, 0]
    np.testing.assert_allclose(np.asarray(out.albedo)[:, 0], 0.8, atol=1e-6)
    assert np.all(np.asarray(out.retro) > 0.9)


def test_binning_lists_every_touching_decal(rng):
    decals = []
    for _ in range(40):
        c = rng.uniform(-20, 20, 2)
        decals.append(_paint(_rect(c[0], c[1], rng.uniform(0.1, 12), rng.uniform(0.05, 3), rng.uniform(0, 3))))
    lists, (x0, y0, cell, ncx, ncy) = S.bin_decals(decals)
    polys = [shapely.Polygon(d.verts) for d in decals]
    for i in range(ncx):
        for j in range(ncy):
            box = shapely.box(x0 + i * cell, y0 + j * cell, x0 + (i + 1) * cell, y0 + (j + 1) * cell)
            touching = {k for k, p in enumerate(polys) if p.intersects(box)}
            listed = set(lists[i * ncy + j][lists[i * ncy + j] >= 0].tolist())
            assert touching <= listed, (i, j, touching - listed)
            row = lists[i * ncy + j]
            assert list(row[row >= 0]) == sorted(row[row >= 0])  # draw order


def test_road_sdf_sign_and_distance():
    road = shapely.box(0, -5, 50, 5)
    sdf, (x0, y0, res, nx, ny) = S.road_sdf(road, x_range=(-10, 60), y_range=(-20, 20), res=0.2)
    xs = x0 + (np.arange(nx) + 0.5) * res
    ys = y0 + (np.arange(ny) + 0.5) * res
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = shapely.points(X.ravel(), Y.ravel())
    d = shapely.distance(pts, road.boundary).reshape(X.shape)
    inside = shapely.contains_xy(road, X.ravel(), Y.ravel()).reshape(X.shape)
    ref = np.where(inside, -d, d)
    assert np.all(np.sign(sdf[np.abs(ref) > 0.3]) == np.sign(ref[np.abs(ref) > 0.3]))
    np.testing.assert_allclose(sdf, ref, atol=0.3)  # 1.5 cells: rasterised polygon edges


def test_bucket_capacity_is_the_first_doubling_at_or_above(rng):
    from irujax.sim.raycast import bucket_capacity

    for n in [0, 1, *rng.integers(1, 200_000, 200).tolist()]:
        for minimum in (1, 4, 32, 16384):
            cap = bucket_capacity(n, minimum)
            k = max(0, math.ceil(math.log2(max(n, 1) / minimum)))  # float64 reference
            assert cap == minimum * 2**k and cap >= n
            assert cap == minimum or cap // 2 < n  # the first one: half of it is too small
    with pytest.raises(ValueError, match="minimum"):
        bucket_capacity(3, 0)


def test_padding_to_larger_buckets_does_not_change_the_surface(rng):
    """The shapes of the tables are bucketed so scenes of different sizes share compiled
    programs; padding entries (decal id -1, zero decal rows, unused cells) must contribute
    nothing: the same points evaluate bit for bit the same with every table padded further."""
    decals = [_paint(_rect(*rng.uniform(-8, 8, 2), rng.uniform(0.2, 5), rng.uniform(0.1, 1),
                           rng.uniform(0, 3)), wear=float(rng.uniform(0, 0.5)))
              for _ in range(25)]
    t = _tables(decals)
    assert t.poly_lists.shape[1] in (4, 8, 16, 32, 64) and t.poly_decals.shape[1] == 128
    grown = t._replace(
        poly_decals=jnp.pad(t.poly_decals, ((0, 0), (0, 128))),
        poly_lists=jnp.pad(t.poly_lists, ((0, t.poly_lists.shape[0]), (0, 4)), constant_values=-1),
        ring_lists=jnp.pad(t.ring_lists, ((0, 0), (0, 4)), constant_values=-1))
    xy = rng.uniform(-10, 10, (2000, 2))
    jac = np.tile([0.02, 0.0, 0.0, 0.02], (2000, 1))
    a, b = _eval(xy, jac, t, True), _eval(xy, jac, grown, True)
    for name in a._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))
