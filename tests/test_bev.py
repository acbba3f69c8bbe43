"""irujax.stages.bev against the float64 np.add.at reference, both backends, jitted and eager."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irujax.stages import bev
from irujax.types import GridSpec
from tests.reference import dense as ref

# Tolerances for float32 outputs vs the float64 reference. Sums of n values in [0, 1] (or of
# in-cell offsets < cell) accumulate one float32 rounding per addition: |err| <= n * eps32 * |sum|;
# the cells here hold at most a few hundred points, so rtol 1e-5 and a small atol cover it.
# z sums carry |z| ~ 2 m per point.
TOL = {
    "sum_intensity": dict(rtol=1e-5, atol=1e-5),
    "sum_dx": dict(rtol=1e-5, atol=1e-5),
    "sum_dy": dict(rtol=1e-5, atol=1e-5),
    "sum_z": dict(rtol=1e-5, atol=1e-4),
    "mean": dict(rtol=1e-6, atol=1e-6),
    "centroid": dict(rtol=0, atol=1e-5),  # metres; offsets keep it at float32 resolution of x
}

GRID = GridSpec(x_min=10.0, y_min=-30.0, cell=0.1, nx=17, ny=23)  # awkward, non-square
MODES = {"eager": lambda f: f, "jit": jax.jit}
SIZES = [0, 1, 7, 255, 256, 257, 10_000]
# every size with a random mask; all-valid and none-valid masks on a few sizes
CASES = [(n, "some") for n in SIZES] + [(n, m) for n in (0, 257) for m in ("all", "none")]


def grid_points(rng, n, grid, frac_outside=0.1, margin=0.05):
    """Points at least ``margin * cell`` from every cell edge; about frac_outside off the grid."""
    i = rng.integers(-3, grid.nx + 3, n)
    j = rng.integers(-3, grid.ny + 3, n)
    keep_in = rng.random(n) >= frac_outside
    i = np.where(keep_in, np.clip(i, 0, grid.nx - 1), i)
    j = np.where(keep_in, np.clip(j, 0, grid.ny - 1), j)
    u = margin + (1 - 2 * margin) * rng.random((n, 2))
    x = grid.x_min + (i + u[:, 0]) * grid.cell
    y = grid.y_min + (j + u[:, 1]) * grid.cell
    z = -1.7 + 0.05 * rng.standard_normal(n)
    return np.c_[x, y, z].astype(np.float32)


def make_mask(rng, n, kind):
    if kind == "all":
        return np.ones(n, bool)
    if kind == "none":
        return np.zeros(n, bool)
    return rng.random(n) < 0.6


def grid_args(grid):
    return grid.x_min, grid.y_min, grid.cell, grid.nx, grid.ny


@pytest.mark.parametrize("backend", bev.BACKENDS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("n", "mask"), CASES)
def test_scatter_sum_matches_reference(device, rng, n, mask, mode, backend):
    pts = grid_points(rng, n, GRID)
    val = rng.random(n).astype(np.float32)
    valid = make_mask(rng, n, mask)
    fn = MODES[mode](functools.partial(bev.scatter_sum, grid=GRID, backend=backend))
    s, c = fn(jnp.asarray(pts), jnp.asarray(val), jnp.asarray(valid))
    s_ref, c_ref = ref.scatter_sum(pts, val, valid, *grid_args(GRID))
    assert s.dtype == jnp.float32 and c.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(c), c_ref)
    np.testing.assert_allclose(np.asarray(s), s_ref, **TOL["sum_intensity"])
    m, c2 = jax.jit(functools.partial(bev.scatter_mean, grid=GRID, backend=backend))(
        jnp.asarray(pts), jnp.asarray(val), jnp.asarray(valid)
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        m_ref = np.where(c_ref > 0, s_ref / np.maximum(c_ref, 1), 0.0)
    np.testing.assert_allclose(np.asarray(m), m_ref, **TOL["mean"])


def test_paper_cell_size_on_cropped_grid(device):
    """0.01 m cells (the paper's) on a 10 m x 10 m crop: 1000 x 1000 cells."""
    rng = np.random.default_rng(3)
    grid = GridSpec.from_bounds(35.0, 45.0, -5.0, 5.0, 0.01)
    assert grid.shape == (1000, 1000)
    pts = grid_points(rng, 20_000, grid, margin=0.1)
    val = rng.random(len(pts)).astype(np.float32)
    valid = np.ones(len(pts), bool)
    s_ref, c_ref = ref.scatter_sum(pts, val, valid, *grid_args(grid))
    for backend in bev.BACKENDS:
        s, c = jax.jit(functools.partial(bev.scatter_sum, grid=grid, backend=backend))(
            jnp.asarray(pts), jnp.asarray(val), jnp.asarray(valid)
        )
        np.testing.assert_array_equal(np.asarray(c), c_ref)
        np.testing.assert_allclose(np.asarray(s), s_ref, **TOL["sum_intensity"])


def test_uniform_points_agree_off_cell_edges(device):
    """Uniform points: both backends and the float64 reference agree off the cell edges.

    Every point more than 1e-4 m from a cell edge must land in the same cell (float32
    resolution of x ~ 70 m is 8e-6 m, so only the nearest ones may differ).
    """
    rng = np.random.default_rng(5)
    g = GRID
    n = 5000
    pts = np.c_[
        rng.uniform(g.x_min - 0.2, g.x_max + 0.2, n),
        rng.uniform(g.y_min - 0.2, g.y_max + 0.2, n),
        rng.normal(-1.7, 0.1, n),
    ].astype(np.float32)
    valid = np.ones(n, bool)
    ij_ref, inside_ref = ref.cell_indices(pts, valid, *grid_args(g))
    flat_ref = np.where(inside_ref, ij_ref[:, 0] * g.ny + ij_ref[:, 1], -1)
    safe = ref.cell_edge_margin(pts, g.x_min, g.y_min, g.cell) > 1e-4
    assert safe.mean() > 0.99 and inside_ref.mean() > 0.6
    ij = np.asarray(jax.jit(functools.partial(bev.cell_indices, grid=g))(pts, valid)[0])
    np.testing.assert_array_equal(ij[safe], ij_ref[safe])
    ids = np.arange(g.nx * g.ny, dtype=np.int32).reshape(g.shape)  # a cell map of flat ids
    for backend in bev.BACKENDS:
        flat = np.asarray(bev.lookup_cells(ids, pts, valid, grid=g, backend=backend))
        np.testing.assert_array_equal(flat[safe], flat_ref[safe])


def test_nan_and_huge_coordinates_are_dropped(device):
    pts = np.array([[np.nan, 0.0, 0.0], [1e30, -1e30, 0.0], [10.05, -29.95, 0.0]], np.float32)
    for backend in bev.BACKENDS:
        _, c = bev.scatter_sum(
            pts, np.ones(3, np.float32), np.ones(3, bool), grid=GRID, backend=backend
        )
        assert int(c.sum()) == 1 and int(c[0, 0]) == 1


def test_calling_twice_does_not_accumulate(device, rng):
    pts = grid_points(rng, 300, GRID)
    val = rng.random(300).astype(np.float32)
    valid = np.ones(300, bool)
    fn = jax.jit(functools.partial(bev.scatter_sum, grid=GRID, backend="warp"))
    a = [np.asarray(x) for x in fn(pts, val, valid)]
    b = [np.asarray(x) for x in fn(pts, val, valid)]
    # float atomics on a GPU add in any order: sums agree to rounding, counts exactly
    np.testing.assert_allclose(a[0], b[0], **TOL["sum_intensity"])
    np.testing.assert_array_equal(a[1], b[1])
    s_ref, c_ref = ref.scatter_sum(pts, val, valid, *grid_args(GRID))
    np.testing.assert_array_equal(b[1], c_ref)
    st = bev.init(GRID, 4)
    upd = jax.jit(functools.partial(bev.update, grid=GRID, backend="warp"))
    cls = np.zeros(300, np.int32)
    s1 = upd(st, pts, val, valid, cls)
    s2 = upd(st, pts, val, valid, cls)
    np.testing.assert_array_equal(np.asarray(s1.count), np.asarray(s2.count))
    np.testing.assert_array_equal(np.asarray(s2.count), c_ref)
    assert int(st.count.sum()) == 0  # the input state is untouched


@pytest.mark.parametrize("backend", bev.BACKENDS)
def test_vmap_equals_loop_over_reference(device, backend):
    """The vmap trap (STYLE 3.3): per-frame scatters must stay in their own frame."""
    rng = np.random.default_rng(11)
    B, n = 3, 700
    pts = np.stack([grid_points(rng, n, GRID) for _ in range(B)])
    val = rng.random((B, n)).astype(np.float32)
    valid = rng.random((B, n)) < 0.8
    fn = jax.jit(jax.vmap(functools.partial(bev.scatter_sum, grid=GRID, backend=backend)))
    s, c = fn(pts, val, valid)
    for b in range(B):
        s_ref, c_ref = ref.scatter_sum(pts[b], val[b], valid[b], *grid_args(GRID))
        np.testing.assert_array_equal(np.asarray(c[b]), c_ref)
        np.testing.assert_allclose(np.asarray(s[b]), s_ref, **TOL["sum_intensity"])
    cmap = rng.integers(0, 4, GRID.shape).astype(np.int32)
    look = jax.jit(
        jax.vmap(
            functools.partial(bev.lookup_cells, grid=GRID, backend=backend), in_axes=(None, 0, 0)
        )
    )
    out = look(cmap, pts, valid)
    for b in range(B):
        np.testing.assert_array_equal(
            np.asarray(out[b]),
            ref.lookup_cells(cmap, pts[b], valid[b], GRID.x_min, GRID.y_min, GRID.cell),
        )


@pytest.mark.parametrize("backend", bev.BACKENDS)
def test_permutation_invariance(device, backend):
    rng = np.random.default_rng(2)
    n = 2000
    pts = grid_points(rng, n, GRID)
    val = rng.random(n).astype(np.float32)
    valid = rng.random(n) < 0.7
    perm = rng.permutation(n)
    fn = jax.jit(functools.partial(bev.scatter_sum, grid=GRID, backend=backend))
    s, c = fn(pts, val, valid)
    sp, cp = fn(pts[perm], val[perm], valid[perm])
    np.testing.assert_array_equal(np.asarray(c), np.asarray(cp))
    np.testing.assert_allclose(np.asarray(s), np.asarray(sp), **TOL["sum_intensity"])


@pytest.mark.parametrize("backend", bev.BACKENDS)
@pytest.mark.parametrize("mode", MODES)
def test_update_chunked_equals_reference(device, backend, mode):
    rng = np.random.default_rng(7)
    B, n, C = 4, 257, 4
    pts = np.stack([grid_points(rng, n, GRID) for _ in range(B)])
    inten = rng.random((B, n)).astype(np.float32)
    valid = rng.random((B, n)) < 0.8
    cls = rng.integers(-1, C + 1, (B, n)).astype(np.int32)  # includes -1 and an out-of-range C
    upd = MODES[mode](functools.partial(bev.update, grid=GRID, backend=backend))
    whole = upd(bev.init(GRID, C), pts, inten, valid, cls)
    state = bev.init(GRID, C)
    for b in range(B):  # one frame at a time, (N,) inputs
        state = upd(state, pts[b], inten[b], valid[b], cls[b])
    want = ref.bev_accumulate(pts, inten, valid, cls, *grid_args(GRID), C)
    for got in (whole, state):
        np.testing.assert_array_equal(np.asarray(got.count), want["count"])
        np.testing.assert_array_equal(np.asarray(got.votes), want["votes"])
        for name in ("sum_intensity", "sum_dx", "sum_dy", "sum_z"):
            np.testing.assert_allclose(np.asarray(getattr(got, name)), want[name], **TOL[name])
    cen, occ = bev.cell_centroids(whole, grid=GRID)
    occ_ref = want["count"] > 0
    np.testing.assert_array_equal(np.asarray(occ), occ_ref)
    p64 = pts.reshape(-1, 3).astype(np.float64)
    ij, inside = ref.cell_indices(p64, valid.reshape(-1), *grid_args(GRID))
    sums = np.zeros((*GRID.shape, 3))
    np.add.at(sums, (ij[inside, 0], ij[inside, 1]), p64[inside])
    cen_ref = sums[occ_ref] / want["count"][occ_ref][:, None]
    np.testing.assert_allclose(np.asarray(cen)[occ_ref], cen_ref, **TOL["centroid"])


def test_accumulator_namedtuple_and_backends_agree(device):
    rng = np.random.default_rng(9)
    n = 1000
    pts = grid_points(rng, n, GRID)
    inten = rng.random(n).astype(np.float32)
    valid = np.ones(n, bool)
    cls = rng.integers(-1, 4, n).astype(np.int32)
    outs = []
    for backend in bev.BACKENDS:
        acc = bev.accumulator(GRID, 4, backend=backend)
        outs.append(jax.jit(acc.update)(acc.init(), pts, inten, valid, cls))
    np.testing.assert_array_equal(np.asarray(outs[0].count), np.asarray(outs[1].count))
    np.testing.assert_array_equal(np.asarray(outs[0].votes), np.asarray(outs[1].votes))


def test_bev_image_is_invariant_to_frame_count(device):
    rng = np.random.default_rng(4)
    n = 500
    pts = grid_points(rng, n, GRID)
    inten = rng.random(n).astype(np.float32)
    valid = np.ones(n, bool)
    cls = np.full(n, -1, np.int32)
    upd = jax.jit(functools.partial(bev.update, grid=GRID))
    one = upd(bev.init(GRID, 4), pts, inten, valid, cls)
    many = upd(
        bev.init(GRID, 4),
        np.stack([pts] * 5),
        np.stack([inten] * 5),
        np.stack([valid] * 5),
        np.stack([cls] * 5),
    )
    a = np.asarray(bev.bev_image(one.sum_intensity, one.count))
    b = np.asarray(bev.bev_image(many.sum_intensity, many.count))
    assert a.shape == (*GRID.shape, 2) and a.dtype == np.float32
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(a[..., 1], (np.asarray(one.count) > 0).astype(np.float32))
    s_ref, c_ref = ref.scatter_sum(pts, inten, valid, *grid_args(GRID))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(c_ref > 0, s_ref / np.maximum(c_ref, 1), 0.0)
    np.testing.assert_allclose(a[..., 0], mean, **TOL["mean"])
    assert a[..., 0].min() >= 0 and a[..., 0].max() <= 1


@pytest.mark.parametrize("backend", bev.BACKENDS)
@pytest.mark.parametrize("n", [0, 1, 257])
def test_lookup_cells(device, backend, n):
    rng = np.random.default_rng(n)
    pts = grid_points(rng, n, GRID, frac_outside=0.3)
    valid = rng.random(n) < 0.7
    cmap = rng.integers(0, 4, GRID.shape).astype(np.int32)
    for mode in MODES.values():
        got = mode(functools.partial(bev.lookup_cells, grid=GRID, backend=backend))(
            cmap, pts, valid
        )
        np.testing.assert_array_equal(
            np.asarray(got), ref.lookup_cells(cmap, pts, valid, GRID.x_min, GRID.y_min, GRID.cell)
        )


@pytest.mark.parametrize("backend", bev.BACKENDS)
def test_compiles_once_for_repeated_shapes(device, backend):
    traces = 0

    def fn(p, v, m, c):
        nonlocal traces
        traces += 1
        return bev.update(bev.init(GRID, 4), p, v, m, c, grid=GRID, backend=backend)

    jf = jax.jit(fn)
    rng = np.random.default_rng(0)
    for _ in range(3):
        jf(
            grid_points(rng, 64, GRID),
            rng.random(64).astype(np.float32),
            np.ones(64, bool),
            np.zeros(64, np.int32),
        )
    assert traces == 1


# Under the test suite's jaxtyping hook a wrong shape or dtype is caught by the annotation
# (TypeCheckError, a TypeError) before the stage's own ValueError; both name the argument.
BAD = (ValueError, TypeError)


def test_bad_inputs_raise():
    with pytest.raises(BAD, match="points"):
        bev.scatter_sum(
            np.zeros((4, 2), np.float32), np.zeros(4, np.float32), np.ones(4, bool), grid=GRID
        )
    with pytest.raises(BAD, match="valid"):
        bev.scatter_sum(
            np.zeros((4, 3), np.float32), np.zeros(4, np.float32), np.ones(4, np.int32), grid=GRID
        )
    with pytest.raises(ValueError, match="backend"):
        bev.scatter_sum(
            np.zeros((4, 3), np.float32),
            np.zeros(4, np.float32),
            np.ones(4, bool),
            grid=GRID,
            backend="cuda",
        )
    with pytest.raises(ValueError, match="grid"):
        bev.update(
            bev.init(GridSpec(nx=3, ny=3), 2),
            np.zeros((4, 3), np.float32),
            np.zeros(4, np.float32),
            np.ones(4, bool),
            np.zeros(4, np.int32),
            grid=GRID,
        )
