"""The Warp bridges in ``kernels/`` called directly: conventions, batching, isolation."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from kernels import bev as kbev
from kernels import neighbors as knb
from kernels import projection as kproj
from tests.conftest import REPO_ROOT
from tests.reference import dense as ref


def test_kernels_package_never_imports_irujax():
    code = (
        "import sys, kernels.bev, kernels.neighbors, kernels.projection\n"
        "bad = [m for m in sys.modules if m == 'irujax' or m.startswith('irujax.')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, check=True, capture_output=True)


def test_bridges_are_built_once():
    """``wp.jax_kernel`` caches by kernel and options: asking again gives the import-time one."""
    import warp as wp

    again = wp.jax_kernel(
        kbev._scatter_sum_count, num_outputs=2, in_out_argnames=["sum_out", "count_out"]
    )
    assert again is kbev.scatter_sum_count


def test_knn_bridge_ignores_rows_past_num_valid(device):
    rng = np.random.default_rng(0)
    pts = rng.random((300, 3)).astype(np.float32)
    n = 210
    mean, count = jax.jit(lambda p, nv: knb.knn_mean_distance(p, nv, 7, 0.05))(
        pts, np.array([n], np.int32)
    )
    d, _ = cKDTree(pts[:n].astype(np.float64)).query(pts[:n].astype(np.float64), 7)
    np.testing.assert_allclose(np.asarray(mean[:n]), d.mean(1), rtol=1e-5, atol=1e-6)
    assert (np.asarray(count[:n]) == 7).all()
    assert (np.asarray(mean[n:]) == 0).all() and (np.asarray(count[n:]) == 0).all()
    # fewer valid rows than k: every valid row uses all of them
    mean3, count3 = knb.knn_mean_distance(jnp.asarray(pts), jnp.array([3], jnp.int32), 7, 0.05)
    assert np.asarray(count3[:3]).tolist() == [3, 3, 3]


def test_connected_components_bridge_roots(device):
    pts = np.array(
        [[0, 0, 0], [3, 0, 0], [0.4, 0, 0], [3.3, 0, 0], [0.8, 0, 0], [9, 9, 9]], np.float32
    )
    (root,) = jax.jit(lambda p, nv: knb.connected_components(p, nv, 0.5))(
        pts, np.array([5], np.int32)
    )
    assert np.asarray(root).tolist() == [0, 1, 0, 1, 0, -1]


def test_scatter_bridge_with_inner_batch_under_vmap(device):
    """Vmap over an outer axis of a call that already has an inner frame axis (B = 2)."""
    rng = np.random.default_rng(1)
    V, B, N, nx, ny = 3, 2, 400, 7, 5
    pts = (
        np.c_[
            rng.uniform(0, nx, (V * B * N, 1)),
            rng.uniform(0, ny, (V * B * N, 1)),
            np.zeros((V * B * N, 1)),
        ]
        .astype(np.float32)
        .reshape(V, B, N, 3)
    )
    val = rng.random((V, B, N)).astype(np.float32)
    valid = rng.random((V, B, N)) < 0.7

    def call(p, v, m):
        return kbev.scatter_sum_count(
            p,
            v,
            m,
            0.0,
            0.0,
            1.0,
            nx,
            ny,
            jnp.zeros((B, nx, ny), jnp.float32),
            jnp.zeros((B, nx, ny), jnp.int32),
        )

    s, c = jax.jit(jax.vmap(call))(pts, val, valid)
    for a in range(V):
        for b in range(B):
            s_ref, c_ref = ref.scatter_sum(pts[a, b], val[a, b], valid[a, b], 0.0, 0.0, 1.0, nx, ny)
            np.testing.assert_array_equal(np.asarray(c[a, b]), c_ref)
            np.testing.assert_allclose(np.asarray(s[a, b]), s_ref, rtol=1e-5, atol=1e-5)


def test_projection_bridge_per_frame_matrices(device):
    """Each frame of the batch axis uses its own P (not frame 0's)."""
    pts = np.tile(np.array([[[0.0, 0.0, 10.0]]], np.float32), (3, 1, 1))
    Ps = np.stack(
        [np.array([[100.0, 0, 10 * (b + 1), 0], [0, 100.0, 20, 0], [0, 0, 1, 0]]) for b in range(3)]
    ).astype(np.float32)
    uv, vis = kproj.project_points(
        jnp.asarray(pts), jnp.ones((3, 1), bool), jnp.asarray(Ps), 100, 100, 0.1
    )
    assert np.asarray(uv)[:, 0, 0].tolist() == [10.0, 20.0, 30.0]
    uv_v, _ = jax.vmap(
        lambda p, P: kproj.project_points(p[None], jnp.ones((1, 1), bool), P[None], 100, 100, 0.1)
    )(pts, Ps)
    assert np.asarray(uv_v)[:, 0, 0, 0].tolist() == [10.0, 20.0, 30.0]


def test_bridges_pass_the_transfer_guard(device):
    """No hidden host round-trips in the jitted program (inputs placed on the device first)."""
    rng = np.random.default_rng(2)
    pts = jax.device_put(rng.random((500, 3)).astype(np.float32), device)
    nv = jax.device_put(np.array([500], np.int32), device)
    f = jax.jit(
        lambda p, n: (
            knb.knn_mean_distance(p, n, 5, 0.1)[0],
            knb.connected_components(p, n, 0.1)[0],
        )
    )
    f(pts, nv)  # compile outside the guard
    with jax.transfer_guard("disallow"):
        m, r = f(pts, nv)
        m.block_until_ready()
    assert jax.device_get(m).shape == (500,)


def test_non_finite_points_terminate_and_stay_alone(device):
    """A NaN or inf point neither hangs the k-NN growth loop nor links to anything.

    (The stages' inputs should never hold one; it gets mean distance 0 and no neighbours.)
    """
    rng = np.random.default_rng(3)
    pts = rng.random((50, 3)).astype(np.float32)
    pts[7] = np.nan
    pts[8] = (np.inf, 0.0, 0.0)
    nv = np.array([50], np.int32)
    mean, count = knb.knn_mean_distance(jnp.asarray(pts), jnp.asarray(nv), 5, 0.1)
    assert float(mean[7]) == 0.0 and int(count[7]) == 0
    assert np.isfinite(np.asarray(mean)).all()
    finite = np.isfinite(pts).all(1)
    d, _ = cKDTree(pts[finite].astype(np.float64)).query(pts[finite].astype(np.float64), 5)
    # finite points: exact k-NN among the finite points (the non-finite ones are never within r)
    np.testing.assert_allclose(np.asarray(mean)[finite], d.mean(1), rtol=1e-5, atol=1e-6)
    (root,) = knb.connected_components(jnp.asarray(pts), jnp.asarray(nv), 10.0)
    root = np.asarray(root)
    assert root[7] == 7 and root[8] == 8 and (root[finite] == 0).all()
