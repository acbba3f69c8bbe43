"""The analytic ray caster against a float64 per-ray reference, jitted and eager."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irujax.sim import raycast as rc
from tests.sim import reference_sim as ref

# float32 arithmetic on distances up to ~100 m: a few 1e-5 relative.
T_RTOL = 2e-5
T_ATOL = 2e-4


def _scene(rng, nb=7, nc=5, ns=3):
    boxes = [
        (
            np.array([rng.uniform(5, 40), rng.uniform(-15, 15), rng.uniform(-1.5, 1.0)]),
            rng.uniform(0.2, 3.0, 3),
            rng.uniform(-math.pi, math.pi),
        )
        for _ in range(nb)
    ]
    cyls = []
    for _ in range(nc):
        z0 = rng.uniform(-2.0, 0.0)
        cyls.append((rng.uniform([5, -15], [40, 15]), np.array([z0, z0 + rng.uniform(0.5, 6)]),
                     rng.uniform(0.1, 1.5)))
    sphs = [(np.array([rng.uniform(5, 40), rng.uniform(-15, 15), rng.uniform(-1, 4)]),
             rng.uniform(0.3, 3.0)) for _ in range(ns)]
    a = rng.uniform(-math.pi, math.pi)
    coef = np.array([-1.7, rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01),
                     rng.uniform(-2e-3, 2e-3), math.cos(a), math.sin(a), rng.uniform(-5, 5)])
    return boxes, cyls, sphs, coef


def _prims(boxes, cyls, sphs, extra_capacity=2):
    nb, nc, ns = len(boxes), len(cyls), len(sphs)
    return rc.Prims(
        rc.make_boxes([b[0] for b in boxes], [b[1] for b in boxes], [b[2] for b in boxes],
                      capacity=nb + extra_capacity),
        rc.make_cylinders([c[0] for c in cyls], [c[1] for c in cyls], [c[2] for c in cyls],
                          capacity=nc + extra_capacity),
        rc.make_spheres([s[0] for s in sphs], [s[1] for s in sphs], capacity=ns + extra_capacity),
    )


def _rays(rng, n, boxes, cyls, sphs):
    o = np.array([0.0, 0.0, 4.5]) + rng.normal(0, 0.3, (n, 3))
    # aim at random primitive centres (with scatter) so that most rays hit something
    targets = [b[0] for b in boxes] + [np.r_[c[0], c[1].mean()] for c in cyls] + [s[0] for s in sphs]
    tgt = np.array(targets)[rng.integers(0, len(targets), n)] + rng.normal(0, 1.5, (n, 3))
    d = tgt - o
    # a fifth of the rays: anywhere (ground, sky)
    k = n // 5
    d[:k] = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


def _ref_normal(p, kind, index, boxes, cyls, sphs, coef):
    if kind == rc.KIND_GROUND:
        z0, sx, sy, k, ax, ay, c = coef
        q = ax * p[0] + ay * p[1] - c
        n = np.array([-(sx + 2 * k * q * ax), -(sy + 2 * k * q * ay), 1.0])
        return n / np.linalg.norm(n), False
    if kind == rc.KIND_BOX:
        c, h, y = boxes[index]
        R = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
        lo = R.T @ (p - c)
        r = np.abs(lo) / h
        i = int(np.argmax(r))
        ambiguous = np.sort(r)[-2] > 1 - 1e-3
        nl = np.zeros(3)
        nl[i] = np.sign(lo[i])
        return R @ nl, ambiguous
    if kind == rc.KIND_CYLINDER:
        cxy, zr, r = cyls[index]
        rho = math.hypot(p[0] - cxy[0], p[1] - cxy[1])
        at_cap = min(abs(p[2] - zr[0]), abs(p[2] - zr[1])) < 1e-3
        at_side = abs(rho - r) < 1e-3 * max(r, 1)
        if at_cap and not at_side:
            return np.array([0, 0, 1.0 if abs(p[2] - zr[1]) < abs(p[2] - zr[0]) else -1.0]), False
        return np.array([(p[0] - cxy[0]) / rho, (p[1] - cxy[1]) / rho, 0.0]), at_cap
    c, r = sphs[index]
    return (p - c) / np.linalg.norm(p - c), False


def _check(hit, o, d, boxes, cyls, sphs, coef, t_max):
    t, kind, index = ref.cast(o, d, boxes, cyls, sphs, coef, t_max)
    t_j = np.asarray(hit.t, np.float64)
    k_j = np.asarray(hit.kind)
    i_j = np.asarray(hit.index)
    n_j = np.asarray(hit.normal, np.float64)
    checked = 0
    for r in range(len(o)):
        cands = ref.all_candidate_ts(o[r], d[r], boxes, cyls, sphs, coef)
        finite = [c for c in cands if c < t_max]
        # skip near ties between two surfaces and grazing hits at t_max
        if len(finite) >= 2 and finite[1] - finite[0] < 1e-3 * max(1.0, finite[0]):
            continue
        if finite and abs(finite[0] - t_max) < 1e-2:
            continue
        checked += 1
        assert k_j[r] == kind[r], (r, k_j[r], kind[r], t_j[r], t[r])
        assert i_j[r] == index[r], r
        if math.isinf(t[r]):
            assert math.isinf(t_j[r])
            np.testing.assert_array_equal(n_j[r], 0.0)
            continue
        np.testing.assert_allclose(t_j[r], t[r], rtol=T_RTOL, atol=T_ATOL)
        p = o[r] + t[r] * d[r]
        n_ref, ambiguous = _ref_normal(p, kind[r], index[r], boxes, cyls, sphs, coef)
        if not ambiguous:
            np.testing.assert_allclose(n_j[r], n_ref, atol=2e-3)
    assert checked > 0.8 * len(o)
    return kind


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cast_matches_reference(jit, seed):
    rng = np.random.default_rng(seed)
    boxes, cyls, sphs, coef = _scene(rng)
    o, d = _rays(rng, 300, boxes, cyls, sphs)
    prims = _prims(boxes, cyls, sphs)
    ground = rc.Ground(jnp.asarray(coef, jnp.float32))
    t_max = 150.0
    fn = (lambda a, b, p, g: rc.cast(a, b, p, g, t_max=t_max))
    fn = jax.jit(fn) if jit else fn
    hit = fn(jnp.asarray(o, jnp.float32), jnp.asarray(d, jnp.float32), prims, ground)
    kind = _check(hit, o, d, boxes, cyls, sphs, coef, t_max)
    # the scene must exercise every kind
    assert set(np.unique(kind)) >= {rc.KIND_NONE, rc.KIND_GROUND, rc.KIND_BOX, rc.KIND_CYLINDER,
                                     rc.KIND_SPHERE}


def test_cast_without_ground_and_shadow_origins():
    """Shadow rays start on surfaces: no self hit; without ground only objects count."""
    rng = np.random.default_rng(5)
    boxes, cyls, sphs, coef = _scene(rng)
    o, d = _rays(rng, 200, boxes, cyls, sphs)
    prims = _prims(boxes, cyls, sphs)
    ground = rc.Ground(jnp.asarray(coef, jnp.float32))
    first = rc.cast(jnp.asarray(o, jnp.float32), jnp.asarray(d, jnp.float32), prims, ground)
    t = np.asarray(first.t, np.float64)
    ok = np.isfinite(t)
    p = (o + np.where(ok, t, 0)[:, None] * d)[ok]
    sun = np.array([0.3, -0.4, 0.8])
    sun /= np.linalg.norm(sun)
    sd = np.broadcast_to(sun, p.shape).copy()
    hit = rc.cast(jnp.asarray(p, jnp.float32), jnp.asarray(sd, jnp.float32), prims, None)
    _check(hit, p, sd, boxes, cyls, sphs, None, 1000.0)


@pytest.mark.parametrize("jit", [False, True])
def test_binned_with_all_candidates_equals_cast(jit):
    rng = np.random.default_rng(3)
    boxes, cyls, sphs, coef = _scene(rng)
    o, d = _rays(rng, 256, boxes, cyls, sphs)
    prims = _prims(boxes, cyls, sphs)
    ground = rc.Ground(jnp.asarray(coef, jnp.float32))
    T, P = 8, 32
    nb = prims.boxes.center.shape[0]
    nc = prims.cylinders.center.shape[0]
    # every tile lists every primitive, in a shuffled order, plus empty slots
    bc = np.stack([np.r_[rng.permutation(nb), -1] for _ in range(T)]).astype(np.int32)
    cc = np.stack([np.r_[-1, rng.permutation(nc)] for _ in range(T)]).astype(np.int32)
    oj = jnp.asarray(o.reshape(T, P, 3), jnp.float32)
    dj = jnp.asarray(d.reshape(T, P, 3), jnp.float32)
    fn = (lambda *a: rc.cast_binned(*a, t_max=150.0))
    fn = jax.jit(fn) if jit else fn
    hb = fn(oj, dj, prims, ground, jnp.asarray(bc), jnp.asarray(cc))
    hc = rc.cast(oj.reshape(-1, 3), dj.reshape(-1, 3), prims, ground, t_max=150.0)
    np.testing.assert_array_equal(np.asarray(hb.kind).ravel(), np.asarray(hc.kind))
    np.testing.assert_array_equal(np.asarray(hb.index).ravel(), np.asarray(hc.index))
    np.testing.assert_allclose(np.asarray(hb.t).ravel(), np.asarray(hc.t), rtol=1e-6)  # fusion ulps
    _check(rc.Hit(*(np.asarray(x).reshape((-1,) + np.asarray(x).shape[2:]) for x in hb)),
           o, d, boxes, cyls, sphs, coef, 150.0)


def test_binned_restricts_to_candidates():
    """A tile whose candidate list omits a box does not see it (the lists are honoured)."""
    boxes = [(np.array([20.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.0)]
    prims = _prims(boxes, [], [], extra_capacity=1)
    o = jnp.zeros((2, 1, 3), jnp.float32)
    d = jnp.asarray(np.tile([1.0, 0.0, 0.0], (2, 1, 1)), jnp.float32)
    bc = jnp.asarray([[0], [-1]], jnp.int32)
    cc = jnp.full((2, 1), -1, jnp.int32)
    h = rc.cast_binned(o, d, prims, None, bc, cc)
    np.testing.assert_allclose(np.asarray(h.t)[:, 0], [19.0, np.inf])
    assert np.asarray(h.kind)[:, 0].tolist() == [rc.KIND_BOX, rc.KIND_NONE]


def test_ground_height_matches_reference(rng):
    coef = np.array([-1.7, 0.004, -0.003, 1e-3, 0.6, 0.8, 2.0])
    x, y = rng.uniform(-50, 50, 100), rng.uniform(-50, 50, 100)
    z = rc.ground_height(jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32),
                         rc.Ground(jnp.asarray(coef, jnp.float32)))
    np.testing.assert_allclose(np.asarray(z), ref.ground_z(coef, x, y), rtol=1e-5, atol=1e-5)
