"""The NumPy/SciPy baseline computes what the jitted pipeline computes (same inputs)."""

import jax
import numpy as np
import pytest

from irujax import reference_pipeline as ref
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
    # the same ground points land in the same cells (RANSAC differs only in its samples); a
    # point within float32 rounding of a cell edge may fall on either side (XLA may evaluate
    # the division differently from NumPy), so a handful of neighbouring cells trade a point
    ref_count = out["state"].count.reshape(cfg.grid.shape)
    ours = np.asarray(res.state.count)
    assert ref_count.sum() == ours.sum()
    assert np.abs(ref_count - ours).sum() <= 1e-4 * ours.sum()
    ref_votes = out["state"].votes.reshape(*cfg.grid.shape, -1)
    assert np.abs(ref_votes - np.asarray(res.state.votes)).sum() <= 1e-4 * ours.sum()
    sel = np.asarray(res.labels.selected).reshape(3, -1)
    assert (out["selected"] != sel).sum() <= 1e-3 * sel.sum()
    both = sel.any(0) & (ref_count.ravel() == ours.ravel())
    np.testing.assert_allclose(out["state"].sum_x.reshape(-1)[both] / out["state"].count[both],
                               np.asarray(res.labels.centroid).reshape(-1, 3)[both, 0], atol=1e-4)  # fmt: skip
    assert set(secs) == {"ground", "projection+lookup", "gridding", "fusion", "outliers", "clustering"}
    # clustering of the kept stop-line points: one cluster, as in the pipeline's map
    p, lab = out["labels"][1]
    assert len(np.unique(lab[lab >= 0])) == 1
