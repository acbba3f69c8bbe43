"""The pipeline's plumbing on an analytic scene with fixed-weight networks.

Checks that data-level fusion (ground points -> pixels -> class), the BEV branch, their union,
SOR, clustering and vectorization put the dividers and the stop line where the scene has
them, per modality, and that chunking does not change the accumulated result.
"""

import dataclasses

import jax
import numpy as np
import pytest
from shapely.geometry import LineString

from irujax import fusion, pipeline, segment
from irujax.io.reader import assemble_chunk, frame_slots
from irujax.types import Frame, FrameRecord, MapClass
from tests import pipeline_scene as scene


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(0)
    cal = scene.calibration()
    img = scene.render_image(cal)
    out = []
    for i in range(3):
        pts, inten = scene.lidar_points(rng)
        rec = FrameRecord(f"{i:06d}", "0000", "test", None, None, None, None, cal)
        out.append(Frame(rec, pts, inten, img))
    return out


@pytest.fixture(scope="module")
def nets(frames):
    return scene.networks(frames[0].calibration)


def _cfg(**kw):
    return pipeline.PipelineConfig(grid=scene.GRID, chunk_size=2, point_bucket=4096, **kw)


def _chunks(frames, cfg):
    size = frames[0].calibration.image_size
    for s in range(0, len(frames), cfg.chunk_size):
        part = frames[s : s + cfg.chunk_size]
        yield assemble_chunk(part, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                             image_size=size), len(part)  # fmt: skip


def _run(frames, nets, **kw):
    cfg = _cfg(**kw)
    cam, bev_net = nets
    return pipeline.map_chunks(_chunks(frames, cfg), cfg=cfg, camera=cam, bev_net=bev_net)


def _dividers(vmap):
    return [e for e in vmap.elements if e.cls == MapClass.LANE_DIVIDER]


def test_fusion_maps_dividers_and_stop_line(frames, nets):
    res = _run(frames, nets)
    divs = _dividers(res.vector_map)
    assert len(divs) == 2
    for e, y in zip(sorted(divs, key=lambda e: e.xy[0, 1]), scene.DIVIDERS_Y):
        truth = LineString([(scene.X_RANGE[0], y), (scene.X_RANGE[1], y)])
        assert truth.hausdorff_distance(LineString(e.xy)) < 0.6  # ends within a cell or two
        assert np.all(np.abs(e.xy[:, 1] - y) < 0.1)
    stops = res.vector_map.of_class(MapClass.STOP_LINE)
    assert len(stops) == 1
    xy = stops[0].xy
    assert np.all(np.abs(xy[:, 0] - scene.STOP_LINE_X) < 0.25)
    assert np.ptp(xy[:, 1]) > 5.0
    assert res.frames_used == 3
    np.testing.assert_allclose(res.planes[:, :3], [[0, 0, 1]] * 3, atol=2e-3)
    # plane a x + b y + c z + d = 0 with (a, b, c) ~ (0, 0, 1): z = -d
    np.testing.assert_allclose(-res.planes[:, 3], scene.GROUND_Z, atol=0.02)


def test_camera_branch_only_sees_its_field_of_view(frames, nets):
    res = _run(frames, nets, modality="camera")
    labels = jax.device_get(res.labels)
    assert not np.any(labels.lidar)
    # the camera branch labels cells exactly where projected ground points are paint pixels
    xs, ys = scene.GRID.cell_centers()
    cam_paint = labels.camera == 1
    truth = scene.paint_class(xs[:, None] + 0 * ys[None], ys[None, :] + 0 * xs[:, None]) > 0
    occupied = np.asarray(res.state.count) > 0
    precision = (cam_paint & truth).sum() / max(cam_paint.sum(), 1)
    assert precision > 0.8
    assert cam_paint.sum() > 0.3 * (truth & occupied).sum()
    assert all(e.source == "camera" for e in res.vector_map.elements)
    assert len(_dividers(res.vector_map)) == 2


def test_intensity_gate_removes_camera_smear(frames, nets):
    """Without the LiDAR gate the camera's stop line is a pixel row deep (~0.9 m of road);
    with it, the stop-line cells stay on the paint."""
    xs, _ = scene.GRID.cell_centers()
    off_paint = {}
    for contrast in (0.0, 1.5):
        res = _run(frames, nets, modality="camera",
                   camera=segment.CameraParams(min_intensity_contrast=contrast))  # fmt: skip
        ii, _ = np.nonzero(np.asarray(res.labels.camera) == 2)
        # paint covers |x - 30| < 0.2; a cell centre beyond 0.25 holds no paint at all
        off_paint[contrast] = np.mean(np.abs(xs[ii] - scene.STOP_LINE_X) > 0.25)
    assert off_paint[0.0] > 0.2
    assert off_paint[1.5] < 0.05


def test_lidar_branch_only(frames, nets):
    res = _run(frames, nets, modality="lidar")
    labels = jax.device_get(res.labels)
    assert not np.any(labels.camera)
    assert len(res.vector_map.of_class(MapClass.STOP_LINE)) == 1
    assert len(_dividers(res.vector_map)) >= 2


def test_chunking_does_not_change_the_accumulation(frames, nets):
    a = _run(frames, nets, modality="lidar")
    cfg = dataclasses.replace(_cfg(modality="lidar"), chunk_size=3)
    b = pipeline.map_chunks(_chunks(frames, cfg), cfg=cfg, camera=nets[0], bev_net=nets[1])
    np.testing.assert_array_equal(np.asarray(a.state.count), np.asarray(b.state.count))
    np.testing.assert_allclose(np.asarray(a.state.sum_intensity), np.asarray(b.state.sum_intensity),
                               rtol=1e-5, atol=1e-5)  # fmt: skip


def test_frame_slots_rule():
    got = [frame_slots(n, 10) for n in range(1, 11)]
    assert got == [1, 2, 4, 4, 8, 8, 8, 8, 10, 10]
    assert [frame_slots(n, 16) for n in (1, 3, 9, 16)] == [1, 4, 16, 16]
    with pytest.raises(ValueError, match="1..10"):
        frame_slots(11, 10)
    with pytest.raises(ValueError, match="1..10"):
        frame_slots(0, 10)


def test_short_chunk_maps_as_if_padded_to_the_full_chunk(frames, nets):
    """3 frames in a chunk of 8: 4 slots; padding to all 8 slots by hand changes no number."""
    cfg = dataclasses.replace(_cfg(), chunk_size=8)
    size = frames[0].calibration.image_size
    short = assemble_chunk(frames, chunk_size=8, point_bucket=cfg.point_bucket, image_size=size)
    assert short.points.shape[0] == 4 and not short.valid[3].any() and not short.has_image[3]
    full = pipeline.Chunk(*(np.concatenate([a, np.zeros((4, *a.shape[1:]), a.dtype)])
                            for a in short))  # fmt: skip
    cam, bev_net = nets
    a = pipeline.map_chunks([(short, 3)], cfg=cfg, camera=cam, bev_net=bev_net)
    b = pipeline.map_chunks([(full, 3)], cfg=cfg, camera=cam, bev_net=bev_net)
    for name in ("count", "votes", "sum_intensity", "sum_dx", "sum_dy", "sum_z"):
        np.testing.assert_array_equal(np.asarray(getattr(a.state, name)),
                                      np.asarray(getattr(b.state, name)), err_msg=name)
    np.testing.assert_array_equal(np.asarray(a.planes), np.asarray(b.planes))
    assert len(a.vector_map.elements) == len(b.vector_map.elements) > 0


def test_camera_cell_classes_rule():
    votes = np.zeros((1, 4, 4), np.int32)
    votes[0, 0] = [0, 3, 0, 0]  # all for class 1
    votes[0, 1] = [4, 3, 0, 0]  # 3/7 < 0.5
    votes[0, 2] = [1, 2, 2, 0]  # tie 1 vs 2 -> 1, 2/5 < 0.5 -> none
    votes[0, 3] = [0, 1, 0, 2]  # class 3 wins
    got = np.asarray(fusion.camera_cell_classes(votes, segment.CameraParams()))
    assert got.tolist() == [[1, 0, 0, 3]]
    got = np.asarray(fusion.camera_cell_classes(votes, segment.CameraParams(min_fraction=0.4)))
    assert got.tolist() == [[1, 1, 1, 3]]


def _contrast_reference(image: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """float64, one window offset at a time: each occupied cell's mean intensity over the
    mean of the occupied cells in the window x window square around it (zero padding)."""
    inten, occ = image[..., 0].astype(np.float64), image[..., 1].astype(np.float64)
    r = window // 2
    pi, po = np.pad(inten * occ, r), np.pad(occ, r)
    num, den = np.zeros_like(inten), np.zeros_like(occ)
    nx, ny = occ.shape
    for di in range(window):
        for dj in range(window):
            num += pi[di:di + nx, dj:dj + ny]
            den += po[di:di + nx, dj:dj + ny]
    ok = (den > 0) & (num > 0)
    return np.where(ok, inten / np.where(ok, num / np.maximum(den, 1), 1), 0), ok


@pytest.mark.parametrize("window", [1, 5, 21])
@pytest.mark.parametrize("jit", [False, True])
def test_intensity_contrast_matches_reference(window, jit):
    rng = np.random.default_rng(window)
    occ = rng.random((70, 53)) < 0.5
    occ[:30, :20] = False  # an empty block: background undefined near its middle
    image = np.stack([np.where(occ, rng.gamma(2.0, 10.0, occ.shape), 0), occ], -1).astype(np.float32)
    fn = jax.jit(fusion.intensity_contrast, static_argnums=1) if jit else fusion.intensity_contrast
    got, defined = fn(jax.numpy.asarray(image), window)
    want, want_defined = _contrast_reference(image, window)
    np.testing.assert_array_equal(np.asarray(defined), want_defined)
    assert not want_defined.all() and want_defined.any()
    np.testing.assert_allclose(np.asarray(got), want, rtol=2e-5, atol=1e-6)


def test_serialized_programs_map_exactly_what_jit_maps(frames, nets, tmp_path, monkeypatch):
    """map_chunks' chunk and finish programs exported by one process and loaded by a fresh
    one (irujax.programs) give the same grid, labels and map as the plain jit."""
    from irujax import programs

    cfg = _cfg()
    monkeypatch.setattr(programs, "exported_dir", lambda: None)
    ref = pipeline.map_chunks(_chunks(frames, cfg), cfg=cfg, camera=nets[0], bev_net=nets[1])
    monkeypatch.setattr(programs, "exported_dir", lambda: tmp_path / "exported")
    results, loaded = [], []
    for _ in range(2):  # the first exports, the second (a "new process") loads
        progs = {name: programs.Program(name, getattr(pipeline, name), ("cfg",))
                 for name in ("chunk_update", "finish")}  # fmt: skip
        monkeypatch.setattr(pipeline, "chunk_update_program", progs["chunk_update"])
        monkeypatch.setattr(pipeline, "finish_program", progs["finish"])
        results.append(pipeline.map_chunks(_chunks(frames, cfg), cfg=cfg, camera=nets[0],
                                           bev_net=nets[1]))  # fmt: skip
        loaded.append({k: (p.exported, p.loaded) for k, p in progs.items()})
    # one chunk program per chunk shape (a short last chunk has its own), one finish
    assert loaded[0]["finish"] == (1, 0) and loaded[0]["chunk_update"][0] >= 1
    assert loaded[1] == {k: (0, n) for k, (n, _) in loaded[0].items()}
    for res in results:
        for x, y in zip(jax.tree.leaves((res.state, res.labels)),
                        jax.tree.leaves((ref.state, ref.labels)), strict=True):  # fmt: skip
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert [e.element_id for e in res.vector_map.elements] == \
            [e.element_id for e in ref.vector_map.elements]
        for a, b in zip(res.vector_map.elements, ref.vector_map.elements, strict=True):
            np.testing.assert_array_equal(a.points, b.points)
