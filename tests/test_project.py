"""irujax.stages.project against the float64 reference, both backends, jitted and eager, vmapped."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irujax.stages import project
from irujax.types import Calibration
from tests.reference import dense as ref

# float32 projection: u' = fx x + cx z ~ 1e5 at 50 m carries ~1e-2 absolute rounding; divided by
# w ~ 50 that is ~2e-4 px. Points closer than AMBIGUOUS_PX to a pixel edge or image border (or
# within AMBIGUOUS_W of the near plane) may land on the other side and are excluded from the
# exact comparisons of masks and classes.
UV_ATOL = 2e-3
AMBIGUOUS_PX = 1e-3
AMBIGUOUS_W = 1e-5

MODES = {"eager": lambda f: f, "jit": jax.jit}
SIZES = [0, 1, 7, 255, 256, 257, 10_000]
CASES = [(n, "some") for n in SIZES] + [(n, m) for n in (0, 257) for m in ("all", "none")]
W, H = 1920, 1080


def roadside_calibration(pitch_deg=12.0, yaw_deg=3.0, image_size=(W, H)):
    """A DAIR-like camera: non-square pixels, looking down into the intersection (+x)."""
    K = np.array([[2180.0, 0, 960.0], [0, 2200.0, 540.0], [0, 0, 1.0]])
    base = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])  # lidar (x fwd, z up) -> cam (z fwd)
    p, y = np.radians(pitch_deg), np.radians(yaw_deg)
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    Ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    T = np.eye(4)
    T[:3, :3] = Rx @ Ry @ base
    T[:3, 3] = [0.1, -0.3, 0.2]
    return Calibration(K=K, image_size=image_size, T_cam_lidar=T)


def scene_points(rng, n):
    """Ground-ish points in front of the pole, some behind the camera, some far off to the side."""
    x = rng.uniform(-10, 80, n)
    y = rng.uniform(-40, 40, n)
    z = rng.uniform(-3, 2, n)
    return np.c_[x, y, z].astype(np.float32)


def make_mask(rng, n, kind):
    return {"all": np.ones(n, bool), "none": np.zeros(n, bool)}.get(kind, rng.random(n) < 0.7)


def unambiguous(uv_ref, w_ref, near, width, height):
    """Points whose visibility and pixel cannot flip under float32 rounding."""
    front = np.any(uv_ref != -1.0, axis=1)  # valid and w > near
    edge = ref.pixel_edge_margin(uv_ref) > AMBIGUOUS_PX
    edge &= (np.abs(uv_ref[:, 0] - width) > AMBIGUOUS_PX) & (
        np.abs(uv_ref[:, 1] - height) > AMBIGUOUS_PX
    )
    return (np.abs(w_ref - near) > AMBIGUOUS_W) & (edge | ~front)


@pytest.mark.parametrize("backend", project.BACKENDS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("n", "mask"), CASES)
def test_project_and_lookup_match_reference(device, rng, n, mask, mode, backend):
    calib = roadside_calibration()
    P = calib.projection.astype(np.float32)
    pts = scene_points(rng, n)
    valid = make_mask(rng, n, mask)
    params = project.ProjectParams(near=0.1, backend=backend)
    proj = MODES[mode](functools.partial(project.project_points, width=W, height=H, params=params))
    uv, vis = proj(pts, valid, P)
    uv_ref, vis_ref, w_ref = ref.project_points(pts, valid, P, W, H, 0.1)
    ok = unambiguous(uv_ref, w_ref, 0.1, W, H)
    assert uv.dtype == jnp.float32 and vis.dtype == jnp.bool_
    np.testing.assert_array_equal(np.asarray(vis)[ok], vis_ref[ok])
    front = valid & (w_ref > 0.1 + AMBIGUOUS_W)
    np.testing.assert_allclose(np.asarray(uv)[front], uv_ref[front], rtol=1e-5, atol=UV_ATOL)
    np.testing.assert_array_equal(np.asarray(uv)[~valid], -1.0)
    cmap = rng.integers(0, 4, (H, W)).astype(np.int32)
    look = MODES[mode](functools.partial(project.lookup_classes, backend=backend))
    cls = np.asarray(look(cmap, uv, vis))
    cls_ref = ref.lookup_classes(cmap, uv_ref, vis_ref)
    np.testing.assert_array_equal(cls[ok], cls_ref[ok])
    assert np.all(cls[~np.asarray(vis)] == -1)
    if n >= 1000:
        assert ok.mean() > 0.99 and vis_ref.sum() > 100  # the comparison covers real work


def test_backends_agree_exactly_off_edges(device):
    rng = np.random.default_rng(1)
    calib = roadside_calibration()
    P = calib.projection.astype(np.float32)
    pts = scene_points(rng, 20_000)
    valid = np.ones(len(pts), bool)
    cmap = rng.integers(0, 4, (H, W)).astype(np.int32)
    out = {}
    for backend in project.BACKENDS:
        fn = jax.jit(
            functools.partial(project.camera_classes, params=project.ProjectParams(backend=backend))
        )
        out[backend] = [np.asarray(a) for a in fn(pts, valid, P, cmap)]
    uv_ref, _, w_ref = ref.project_points(pts, valid, P, W, H, 0.1)
    ok = unambiguous(uv_ref, w_ref, 0.1, W, H)
    np.testing.assert_array_equal(out["jnp"][0][ok], out["warp"][0][ok])
    np.testing.assert_array_equal(out["jnp"][1][ok], out["warp"][1][ok])


def test_scaled_calibration_at_network_resolution(device):
    """Class maps at the network's size are looked up through Calibration.scaled(w, h)."""
    rng = np.random.default_rng(2)
    net_w, net_h = 512, 288
    calib = roadside_calibration().scaled(net_w, net_h)
    P = calib.projection.astype(np.float32)
    pts = scene_points(rng, 5000)
    valid = np.ones(len(pts), bool)
    cmap = rng.integers(0, 4, (net_h, net_w)).astype(np.int32)
    cls, vis = jax.jit(project.camera_classes)(pts, valid, P, cmap)
    uv_ref, vis_ref, w_ref = ref.project_points(pts, valid, P, net_w, net_h, 0.1)
    ok = unambiguous(uv_ref, w_ref, 0.1, net_w, net_h)
    np.testing.assert_array_equal(np.asarray(vis)[ok], vis_ref[ok])
    np.testing.assert_array_equal(
        np.asarray(cls)[ok], ref.lookup_classes(cmap, uv_ref, vis_ref)[ok]
    )
    # a full-resolution point projects to the same place, scaled (pixel centres kept)
    # (float64 both ways: a full-resolution pixel maps to the scaled one, pixel centres kept)
    uv_net, _, _ = ref.project_points(pts, valid, calib.projection, net_w, net_h, 0.1)
    uv_full, _, _ = ref.project_points(pts, valid, roadside_calibration().projection, W, H, 0.1)
    sx, sy = net_w / W, net_h / H
    np.testing.assert_allclose(
        uv_net[vis_ref, 0], (uv_full[vis_ref, 0] + 0.5) * sx - 0.5, atol=1e-6
    )
    np.testing.assert_allclose(
        uv_net[vis_ref, 1], (uv_full[vis_ref, 1] + 0.5) * sy - 0.5, atol=1e-6
    )


def test_points_behind_camera_or_at_near_plane_are_hidden(device):
    P = np.array([[100.0, 0, 50, 0], [0, 100.0, 40, 0], [0, 0, 1.0, 0]], np.float32)
    pts = np.array([[0, 0, 10.0], [0, 0, -10.0], [0, 0, 0.1], [0, 0, 0.0], [0, 0, 0.2]], np.float32)
    for backend in project.BACKENDS:
        uv, vis = project.project_points(
            pts,
            np.ones(5, bool),
            P,
            100,
            80,
            params=project.ProjectParams(near=0.1, backend=backend),
        )
        # w = z here: 10 in front, -10 behind, 0.1 on the (strict) near plane, 0, 0.2 in front
        assert np.asarray(vis).tolist() == [True, False, False, False, True]
        np.testing.assert_array_equal(np.asarray(uv)[1:4], -1.0)


def test_pixel_convention_floor(device):
    """Pixel (c, r) covers u in [c, c+1): u = 2.999 -> column 2, u = 3.0 -> column 3."""
    P = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]], np.float32)  # u = x, v = y
    pts = np.array(
        [
            [2.999, 0.5, 0],
            [3.0, 0.5, 0],
            [0.0, 0.0, 0],
            [9.999, 4.999, 0],
            [10.0, 1.0, 0],
            [-0.001, 1.0, 0],
        ],
        np.float32,
    )
    cmap = np.arange(50, dtype=np.int32).reshape(5, 10)  # value = 10 * row + col
    for backend in project.BACKENDS:
        params = project.ProjectParams(near=0.5, backend=backend)
        cls, vis = project.camera_classes(pts, np.ones(6, bool), P, cmap, params=params)
        assert np.asarray(cls).tolist() == [2, 3, 0, 49, -1, -1]


@pytest.mark.parametrize("backend", project.BACKENDS)
def test_vmap_batch_equals_loop_over_reference(device, backend):
    rng = np.random.default_rng(4)
    B, n = 3, 3000
    Ps = np.stack(
        [roadside_calibration(pitch_deg=8 + 4 * b, yaw_deg=-5 + 5 * b).projection for b in range(B)]
    ).astype(np.float32)
    pts = np.stack([scene_points(rng, n) for _ in range(B)])
    valid = rng.random((B, n)) < 0.8
    cmaps = rng.integers(0, 4, (B, H, W)).astype(np.int32)
    params = project.ProjectParams(backend=backend)
    cls, vis = jax.jit(functools.partial(project.camera_classes_batch, params=params))(
        pts, valid, Ps, cmaps
    )
    uvb, visb = jax.jit(
        functools.partial(project.project_points_batch, width=W, height=H, params=params)
    )(pts, valid, Ps)
    for b in range(B):
        uv_ref, vis_ref, w_ref = ref.project_points(pts[b], valid[b], Ps[b], W, H, 0.1)
        ok = unambiguous(uv_ref, w_ref, 0.1, W, H)
        assert vis_ref.sum() > 100
        np.testing.assert_array_equal(np.asarray(vis[b])[ok], vis_ref[ok])
        np.testing.assert_array_equal(np.asarray(visb[b])[ok], vis_ref[ok])
        np.testing.assert_allclose(
            np.asarray(uvb[b])[vis_ref & ok], uv_ref[vis_ref & ok], rtol=1e-5, atol=UV_ATOL
        )
        np.testing.assert_array_equal(
            np.asarray(cls[b])[ok], ref.lookup_classes(cmaps[b], uv_ref, vis_ref)[ok]
        )


@pytest.mark.parametrize("backend", project.BACKENDS)
def test_compiles_once_for_repeated_shapes(device, backend):
    traces = 0
    params = project.ProjectParams(backend=backend)

    def fn(p, v, P, m):
        nonlocal traces
        traces += 1
        return project.camera_classes(p, v, P, m, params=params)

    jf = jax.jit(fn)
    rng = np.random.default_rng(0)
    P = roadside_calibration().projection.astype(np.float32)
    for _ in range(3):
        jf(scene_points(rng, 128), np.ones(128, bool), P, np.zeros((H, W), np.int32))
    assert traces == 1


def test_bad_inputs_raise():
    bad = (ValueError, TypeError)  # TypeError: the tests' jaxtyping hook sees it first
    with pytest.raises(bad, match="points"):
        project.project_points(np.zeros((3, 2), np.float32), np.ones(3, bool), np.eye(3, 4), 10, 10)
    with pytest.raises(bad, match="P"):
        project.project_points(np.zeros((3, 3), np.float32), np.ones(3, bool), np.eye(3), 10, 10)
    with pytest.raises(ValueError, match="backend"):
        project.ProjectParams(backend="cuda")
    with pytest.raises(ValueError, match="near"):
        project.ProjectParams(near=-1.0)
