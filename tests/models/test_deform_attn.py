"""Multi-scale deformable attention against a float64 loop over grid_sample taps."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irujax.models import deform_attn
from tests.reference import segnet as ref

ATOL = 2e-5  # float32 products of O(1) values summed over <= 2 levels x 3 points x 4 taps


def _inputs(rng, shapes, q=7, heads=2, points=3, dh=3, b=2):
    values = [rng.normal(size=(b, h, w, heads, dh)).astype(np.float32) for h, w in shapes]
    # locations spill past the border (down to -0.3, up to 1.3) so zero padding is exercised,
    # and some sit exactly on pixel centres / edges (u integer or half-integer)
    loc = rng.uniform(-0.3, 1.3, size=(b, q, heads, len(shapes), points, 2)).astype(np.float32)
    loc[0, 0, 0, 0, 0] = [0.5 / shapes[0][1], 0.5 / shapes[0][0]]  # exactly pixel (0, 0)
    loc[0, 1, 0, 0, 0] = [0.0, 1.0]  # image corner
    w = rng.uniform(size=(b, q, heads, len(shapes), points)).astype(np.float32)
    return values, loc, w


@pytest.mark.parametrize("shapes", [((3, 5),), ((4, 6), (2, 3)), ((1, 1), (5, 2))])
@pytest.mark.parametrize("jit", [False, True])
def test_core_matches_reference(shapes, jit, rng):
    values, loc, w = _inputs(rng, shapes)
    fn = jax.jit(deform_attn.ms_deform_attn_core) if jit else deform_attn.ms_deform_attn_core
    got = fn([jnp.asarray(v) for v in values], jnp.asarray(loc), jnp.asarray(w))
    want = ref.ms_deform_attn(values, loc.astype(np.float64), w.astype(np.float64))
    np.testing.assert_allclose(np.asarray(got), want, atol=ATOL, rtol=1e-5)


def test_far_outside_reads_zero_and_centre_reads_value(rng):
    v = rng.normal(size=(1, 4, 4, 1, 2)).astype(np.float32)
    loc = np.array([[[[[5.0, 5.0], [-2.0, 0.5], [(2 + 0.5) / 4, (1 + 0.5) / 4]]]]], np.float32)
    w = np.ones((1, 1, 1, 3), np.float32)
    got = deform_attn.bilinear_sample(jnp.asarray(v), jnp.asarray(loc), jnp.asarray(w))
    # only the third point (exactly at pixel row 1, column 2) contributes
    np.testing.assert_allclose(np.asarray(got)[0, 0, 0], v[0, 1, 2, 0], atol=1e-6)


def test_gradient_wrt_locations_matches_finite_differences(rng):
    """The learned offsets get gradients through the bilinear weights."""
    values, _, w = _inputs(rng, ((4, 5),), q=3, b=1)
    # random locations (no sample on a pixel centre, where the bilinear weights have a kink)
    loc = rng.uniform(-0.1, 1.1, size=(1, 3, 2, 1, 3, 2)).astype(np.float32)
    vals = [jnp.asarray(v) for v in values]

    def f(loc_):
        return jnp.sum(deform_attn.ms_deform_attn_core(vals, loc_, jnp.asarray(w)) ** 2)

    g = np.asarray(jax.grad(f)(jnp.asarray(loc)))
    eps = 1e-3
    loc64 = loc.astype(np.float64)
    for idx in [(0, 0, 0, 0, 0, 0), (0, 1, 1, 0, 2, 1), (0, 2, 0, 0, 1, 0)]:
        lp, lm = loc64.copy(), loc64.copy()
        lp[idx] += eps
        lm[idx] -= eps
        fp = np.sum(ref.ms_deform_attn(values, lp, w.astype(np.float64)) ** 2)
        fm = np.sum(ref.ms_deform_attn(values, lm, w.astype(np.float64)) ** 2)
        np.testing.assert_allclose(g[idx], (fp - fm) / (2 * eps), rtol=2e-2, atol=2e-3)


def test_reference_points_are_cell_centres():
    pts = deform_attn.reference_points(((2, 3), (1, 1)))
    np.testing.assert_allclose(pts[:3], [[1 / 6, 0.25], [0.5, 0.25], [5 / 6, 0.25]])
    np.testing.assert_allclose(pts[-1], [0.5, 0.5])
    assert pts.shape == (7, 2)
