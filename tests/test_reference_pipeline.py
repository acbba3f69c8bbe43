"""The NumPy/SciPy baseline computes what the jitted pipeline computes (same inputs)."""

import jax
import numpy as np
import pytest

from eval import reference_pipeline as ref
from irujax import pipeline
from tests import pipeline_scene as scene
from tests.test_pipeline import _cfg, _chunks


@pytest.fixture(scope="module")
def inputs():
    from irujax.types import Frame, FrameRecord

    rng = np.random.default_rng(1)
    cal = scene.calibration()
    img = scene.render_image(cal)
    frames = []
    for i in range(3):
        pts, inten = scene.lidar_points(rng)
        frames.append(Frame(FrameRecord(f"{i:06d}", "0", "t", None, None, None, None, cal),
                            pts, inten, img))  # fmt: skip
    return frames, scene.networks(cal)


def test_reference_matches_pipeline(inputs):
    frames, (cam, bev_net) = inputs
    cfg = _cfg()
    chunks = list(_chunks(frames, cfg))
    class_maps = [np.asarray(jax.jit(pipeline.camera_stage, static_argnames="cfg")(c, cam, cfg=cfg))
                  for c, _ in chunks]  # fmt: skip
    res = pipeline.map_chunks(iter(chunks), cfg=cfg, camera=cam, bev_net=bev_net)
    lidar = np.asarray(res.labels.lidar)
    out, secs = ref.reference_geometry(chunks, class_maps, lidar, cfg)
    # the same ground points land in the same cells (RANSAC differs only in its samples)
    np.testing.assert_array_equal(out["state"].count.reshape(cfg.grid.shape), np.asarray(res.state.count))
    np.testing.assert_array_equal(out["state"].votes.reshape(*cfg.grid.shape, -1), np.asarray(res.state.votes))
    sel = np.asarray(res.labels.selected).reshape(3, -1)
    np.testing.assert_array_equal(out["selected"], sel)
    ours = np.asarray(res.labels.centroid).reshape(-1, 3)[sel.any(0)]
    np.testing.assert_allclose(out["state"].sum_x.reshape(-1)[sel.any(0)] /
                               out["state"].count[sel.any(0)], ours[:, 0], atol=1e-4)  # fmt: skip
    assert set(secs) == {"ground", "projection+lookup", "gridding", "fusion", "outliers", "clustering"}
    # clustering of the kept stop-line points: one cluster, as in the pipeline's map
    p, lab = out["labels"][1]
    assert len(np.unique(lab[lab >= 0])) == 1
