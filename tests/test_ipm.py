"""Image-only frames: inverse perspective mapping (``pipeline.ipm_update``, ``ipm_plane``) and
how ``pipeline.map_chunks`` mixes them with LiDAR frames.

The reference (``ipm_votes_reference``) is a slow float64 NumPy loop over frames: lift every
cell centre onto the plane, project it with the frame's P, look its pixel up in the class
map, vote. Cells whose projection lies within 1e-3 px of a pixel edge (or whose depth is
within 1e-4 m of the near plane) are left out of the comparison: float32 and float64 may put
them in neighbouring pixels. Everything else must match exactly (votes are integers).
"""

import dataclasses

import jax
import numpy as np
import pytest

from irujax import pipeline, segment
from irujax.stages import bev
from irujax.stages.project import ProjectParams
from irujax.io.reader import assemble_chunk
from irujax.types import NUM_CLASSES, Frame, FrameRecord, GridSpec
from tests import pipeline_scene as scene

GRID = GridSpec(x_min=10.0, y_min=-8.0, cell=0.25, nx=160, ny=64)
CAL = scene.calibration(160, 90)
EDGE_PX = 1e-3
EDGE_NEAR_M = 1e-4


def _cfg(**kw):
    return pipeline.PipelineConfig(grid=GRID, chunk_size=4, point_bucket=4096, **kw)


@pytest.fixture(scope="module")
def nets():
    return scene.networks(CAL, GRID)


def _frame(k, *, points=True, image=True, rng=None):
    rec = FrameRecord(f"{k:06d}", "0000", "test", None, None, None, None, CAL)
    pts = inten = None
    if points:
        pts, inten = scene.lidar_points(rng, spacing=0.2)
    img = scene.render_image(CAL) if image else None
    if image and k % 2:  # a second look: the right half darkened (less paint seen)
        img = img.copy()
        img[:, img.shape[1] // 2 :] //= 3
    return Frame(rec, pts, inten, img)


def _chunk(frames, cfg):
    return assemble_chunk(frames, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                          image_size=CAL.image_size), len(frames)  # fmt: skip


def ipm_votes_reference(class_maps, P, has_image, plane, grid, near, image_size):
    """(nx, ny, C) votes of the cell centres on ``plane`` and the (nx, ny) frames that saw
    each cell; plus an (nx, ny) mask of cells too close to a pixel edge to compare. ``P``
    projects into images of ``image_size`` = (W, H); a class map of another size (multi-scale
    inference) is looked up at the same place in the view, pixel centres kept."""
    xs, ys = grid.cell_centers()
    X, Y = np.meshgrid(xs.astype(np.float64), ys.astype(np.float64), indexing="ij")
    a, b, c, d = np.asarray(plane, np.float64)
    Z = -(a * X + b * Y + d) / c
    hom = np.stack([X, Y, Z, np.ones_like(X)], -1)
    votes = np.zeros((*grid.shape, NUM_CLASSES), np.int64)
    seen = np.zeros(grid.shape, np.int64)
    edge = np.zeros(grid.shape, bool)
    for f in range(len(class_maps)):
        if not has_image[f]:
            continue
        h, w = class_maps[f].shape
        sx, sy = w / image_size[0], h / image_size[1]
        S = np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1]])
        q = hom @ (S @ np.asarray(P[f], np.float64)).T
        depth = q[..., 2]
        front = depth > near
        u = np.where(front, q[..., 0] / np.where(front, depth, 1.0), -1.0)
        v = np.where(front, q[..., 1] / np.where(front, depth, 1.0), -1.0)
        inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        cls = np.full(grid.shape, -1)
        iu, iv = np.floor(u).astype(int), np.floor(v).astype(int)
        cls[inside] = class_maps[f][iv[inside], iu[inside]]
        for i, j in zip(*np.nonzero(cls >= 0)):
            votes[i, j, cls[i, j]] += 1
            seen[i, j] += 1
        edge |= (np.abs(u - np.round(u)) < EDGE_PX) | (np.abs(v - np.round(v)) < EDGE_PX)
        edge |= np.abs(depth - near) < EDGE_NEAR_M
    return votes, seen, edge


def _weight_reference(count, lidar_frames):
    if lidar_frames == 0:
        return np.ones_like(count)
    mean = np.floor(count / lidar_frames + 0.5).astype(np.int64)  # half up
    return np.where(count > 0, np.maximum(mean, 1), 0)


def test_ipm_plane_is_the_median_of_the_frames_that_found_ground():
    rng = np.random.default_rng(3)
    n = rng.normal(0, 0.03, (7, 3)) + [0, 0, 1]
    planes = np.c_[n / np.linalg.norm(n, axis=1, keepdims=True), rng.uniform(1.5, 1.9, 7)]
    ground = np.array([5, 0, 9, 12, 0, 3, 8])
    p, k = pipeline.ipm_plane(planes, ground, ipm_ground_z=-1.7)
    ref = np.median(planes[ground > 0], axis=0)
    np.testing.assert_allclose(p, ref / np.linalg.norm(ref[:3]), rtol=1e-12)
    assert k == 5 and p[2] > 0
    # a plane given with its normal pointing down is the same plane
    p2, _ = pipeline.ipm_plane(-planes, ground, ipm_ground_z=-1.7)
    np.testing.assert_allclose(p2, p, rtol=1e-12)
    p0, k0 = pipeline.ipm_plane(planes, np.zeros(7, int), ipm_ground_z=-2.25)
    assert p0.tolist() == [0.0, 0.0, 1.0, 2.25] and k0 == 0
    assert pipeline.ipm_plane(np.zeros((0, 4)), np.zeros(0), ipm_ground_z=-1.7)[1] == 0


@pytest.mark.parametrize("scales", [(1,), (1, 2)], ids=["1x", "1x+2x"])
@pytest.mark.parametrize("lidar_frames", [0, 3], ids=["no-lidar", "with-lidar"])
@pytest.mark.parametrize("jit", [True, False], ids=["jit", "eager"])
def test_ipm_update_matches_the_numpy_reference(nets, lidar_frames, jit, scales):
    cfg = _cfg(camera=segment.CameraParams(inference_scales=scales))
    cam, _ = nets
    frames = [_frame(0, points=False), _frame(1, points=False),
              _frame(2, points=False, image=False)]  # the last one has nothing to project
    chunk, _ = _chunk(frames, cfg)
    rng = np.random.default_rng(lidar_frames)
    state = bev.init(GRID, NUM_CLASSES)
    count = np.where(rng.random(GRID.shape) < 0.7, rng.integers(1, 40, GRID.shape), 0)
    state = state._replace(count=jax.numpy.asarray(count, jax.numpy.int32),
                           votes=jax.numpy.asarray(rng.integers(0, 5, state.votes.shape),
                                                   jax.numpy.int32))  # fmt: skip
    plane = np.array([0.01, -0.02, 1.0, 1.65])
    plane = plane / np.linalg.norm(plane[:3])
    fn = pipeline.ipm_update_jit if jit else pipeline.ipm_update
    new, out = fn(state, chunk, cam, jax.numpy.asarray(plane, jax.numpy.float32),
                  jax.numpy.int32(lidar_frames), cfg=cfg)  # fmt: skip
    class_maps = np.asarray(pipeline.camera_stage(chunk, cam, cfg=cfg))
    votes, seen, edge = ipm_votes_reference(class_maps, chunk.P, chunk.has_image, plane, GRID,
                                            ProjectParams().near, CAL.image_size)  # fmt: skip
    assert seen.sum() > 1000 and (votes[..., 1:].sum() > 50)  # the scene's paint is seen
    w = _weight_reference(count, lidar_frames)
    got = np.asarray(new.votes) - np.asarray(state.votes)
    ok = ~edge
    assert ok.mean() > 0.95
    np.testing.assert_array_equal(got[ok], (votes * w[..., None])[ok])
    if lidar_frames:  # votes only: the LiDAR branch's input is untouched
        for k in ("sum_intensity", "count", "sum_dx", "sum_dy", "sum_z"):
            np.testing.assert_array_equal(np.asarray(getattr(new, k)),
                                          np.asarray(getattr(state, k)), err_msg=k)
        assert got[count == 0].sum() == 0  # no vote where the LiDAR saw no ground
    else:  # each seen cell is one ground point at its centre on the plane
        dn = np.asarray(new.count) - count
        np.testing.assert_array_equal(dn[ok], seen[ok])
        xs, ys = GRID.cell_centers()
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        z = -(plane[0] * X + plane[1] * Y + plane[3]) / plane[2]
        np.testing.assert_allclose(np.asarray(new.sum_z)[ok], (z * dn)[ok], rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(np.asarray(new.sum_dx)[ok], (0.5 * GRID.cell * dn)[ok],
                                   rtol=1e-6)  # fmt: skip
        np.testing.assert_array_equal(np.asarray(new.sum_intensity), 0.0)
    np.testing.assert_allclose(np.asarray(out.planes)[:3], np.tile(plane, (3, 1)), rtol=1e-6)
    assert np.asarray(out.camera_votes)[2] == 0  # the frame without an image saw nothing


@pytest.fixture(scope="module")
def mixed(nets):
    """Two LiDAR + image frames, one image-only frame, and maps with and without it."""
    rng = np.random.default_rng(0)
    lidar = [_frame(0, rng=rng), _frame(1, rng=rng)]
    image_only = [_frame(3, points=False)]
    cfg = _cfg()
    cam, bev_net = nets

    def run(cfg, with_lidar=True, with_image=True):
        return pipeline.map_chunks(
            [_chunk(lidar, cfg)] if with_lidar else [], cfg=cfg, camera=cam, bev_net=bev_net,
            ipm_chunks=(lambda: [_chunk(image_only, cfg)]) if with_image else None)  # fmt: skip

    return run, cfg, lidar, image_only


def test_map_projection_is_the_projection_of_images_read_at_the_class_map_size(nets):
    """A class map finer than the chunk's images (multi-scale inference) is looked up through
    the projection the reader gives images read at the class map's size."""
    cfg = _cfg()
    frames = [_frame(0, points=False), _frame(1, points=False)]
    small, _ = _chunk(frames, cfg)
    size2 = (2 * CAL.image_size[0], 2 * CAL.image_size[1])
    frames2 = [dataclasses.replace(f, image=np.repeat(np.repeat(f.image, 2, 0), 2, 1))
               for f in frames]  # fmt: skip
    big = assemble_chunk(frames2, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                         image_size=size2)  # fmt: skip
    cmap = jax.numpy.zeros((small.images.shape[0], size2[1], size2[0]), jax.numpy.int32)
    got = np.asarray(pipeline.map_projection(small, cmap))
    np.testing.assert_allclose(got, big.P, rtol=2e-6, atol=1e-4)
    assert not np.allclose(got, small.P)
    # a class map of the images' own size uses their projection as it is
    np.testing.assert_array_equal(np.asarray(pipeline.map_projection(big, cmap)), big.P)


def test_an_image_only_frame_in_fusion_changes_camera_votes_only(mixed, nets):
    run, cfg, lidar, image_only = mixed
    base, more = run(cfg, with_image=False), run(cfg)
    assert (base.frames_used, more.frames_used) == (2, 3)
    for k in ("sum_intensity", "count", "sum_dx", "sum_dy", "sum_z"):
        np.testing.assert_array_equal(np.asarray(getattr(more.state, k)),
                                      np.asarray(getattr(base.state, k)), err_msg=k)
    # the LiDAR branch's cells are the same; the votes grew by the reference's, on the plane
    # of the LiDAR frames, weighted by each cell's ground points per LiDAR frame
    np.testing.assert_array_equal(np.asarray(more.labels.lidar), np.asarray(base.labels.lidar))
    plane, k = pipeline.ipm_plane(base.planes, np.ones(2), ipm_ground_z=cfg.ipm_ground_z)
    assert k == 2 and abs(-plane[3] - scene.GROUND_Z) < 0.02
    assert more.vector_map.meta["ipm"]["frames"] == 1
    np.testing.assert_allclose(more.vector_map.meta["ipm"]["plane"], plane, atol=1e-6)
    chunk, _ = _chunk(image_only, cfg)
    cam, _ = nets
    class_maps = np.asarray(pipeline.camera_stage(chunk, cam, cfg=cfg))
    votes, _, edge = ipm_votes_reference(class_maps, chunk.P, chunk.has_image,
                                         np.asarray(plane, np.float32), GRID, ProjectParams().near,
                                         CAL.image_size)
    count = np.asarray(base.state.count)
    got = np.asarray(more.state.votes) - np.asarray(base.state.votes)
    want = votes * _weight_reference(count, 2)[..., None]
    np.testing.assert_array_equal(got[~edge], want[~edge])
    assert want[..., 1:].sum() > 0
    assert np.asarray(more.planes).shape == (3, 4)
    assert "ipm" not in {e.source for e in more.vector_map.elements}


def test_ipm_ground_z_matters_only_without_lidar(mixed):
    run, cfg, _, _ = mixed
    low = dataclasses.replace(cfg, ipm_ground_z=-3.0)
    # with LiDAR frames the image-only frame lands on their plane, whatever ipm_ground_z says
    np.testing.assert_array_equal(np.asarray(run(cfg).state.votes),
                                  np.asarray(run(low).state.votes))
    # without, on z = ipm_ground_z: the camera alone, elements from "ipm"
    a, b = run(cfg, with_lidar=False), run(low, with_lidar=False)
    assert a.vector_map.meta["ipm"]["plane"] == [0.0, 0.0, 1.0, 1.7]
    assert b.vector_map.meta["ipm"]["plane"] == [0.0, 0.0, 1.0, 3.0]
    assert a.vector_map.meta["modality"] == "camera" and "inverse perspective" in a.modality_note
    assert not np.array_equal(np.asarray(a.state.votes), np.asarray(b.state.votes))
    assert {e.source for e in a.vector_map.elements} == {"ipm"}
    # the scene's road is at -1.7 m: on that plane what is found as a divider lies on one
    divs = a.vector_map.of_class(1)
    assert len(divs) >= 1
    for e in divs:
        assert np.all(np.min(np.abs(e.xy[:, 1:2] - np.array(scene.DIVIDERS_Y)[None]), axis=1) < 0.3)
