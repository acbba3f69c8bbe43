"""Whole simulated sequences: determinism, the io reader, and alignment of GT with the data.

One tiny sequence (320x180 images, 3 frames, a reduced beam table) is written twice per
session and shared by the tests of this module.
"""

import hashlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from irujax.io import load_frame, open_dataset, read_v2x_map
from irujax.sim.scene import SceneParams, make_scene
from irujax.sim.sequence import LABEL_DIR, simulate_sequence
from irujax.types import MapClass

SEED = 4242
SIZE = (320, 180)
FRAMES = 3
PARAMS = SceneParams(busy=0.6, lidar_azimuth_step=0.5, lidar_density_scale=0.2, lidar_lines=200)


def _scene():
    return make_scene(SEED, frames=FRAMES, image_size=SIZE, params=PARAMS)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root_a = tmp_path_factory.mktemp("seq_a") / "data"
    root_b = tmp_path_factory.mktemp("seq_b") / "data"
    scene = _scene()
    out = simulate_sequence(root_a, scene, report=True)
    simulate_sequence(root_b, _scene())
    return scene, root_a, root_b, out


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in ("report.json", "report.txt")}


def test_same_seed_gives_identical_bytes(written):
    _, a, b, _ = written
    da, db = _digest(a), _digest(b)
    assert da.keys() == db.keys()
    assert len([k for k in da if k.endswith(".jpg")]) == FRAMES
    assert da == db


def test_reader_reads_the_simulated_dataset(written):
    scene, root, _, _ = written
    seqs = open_dataset(root)
    assert len(seqs) == 1 and len(seqs[0]) == FRAMES
    seq = seqs[0]
    assert seq.intersection == scene.intersection and seq.map_path is not None
    assert not seq.pairing.dropped_image_ids and not seq.pairing.dropped_pointcloud_ids
    for rec in seq.records:
        f = load_frame(rec)
        assert f.image.shape == (SIZE[1], SIZE[0], 3)
        assert f.points.shape[0] > 1000
        assert 0.0 <= f.intensity.min() and f.intensity.max() <= 1.0
        np.testing.assert_allclose(rec.calibration.K, scene.camera.K, rtol=1e-12)
        np.testing.assert_allclose(rec.calibration.T_cam_lidar, scene.camera.T_cam_lidar, atol=1e-12)
        assert rec.image_timestamp_us - rec.pointcloud_timestamp_us in range(0, 100_000)
    # the V2X-Seq map in the world frame comes back onto the sensor-frame ground truth
    vm = read_v2x_map(seq.map_path, T_world_lidar=scene.T_world_lidar)
    got = sorted(np.round(e.xy, 3).tobytes() for e in vm)
    want = sorted(np.round(e.xy, 3).tobytes() for e in scene.gt_map)
    assert len(got) == len(want)
    for e in vm:
        ref = [g for g in scene.gt_map if g.element_id == e.element_id][0]
        np.testing.assert_allclose(e.xy, ref.xy, atol=1e-4)


def test_label_images_hold_only_map_classes(written):
    _, root, _, _ = written
    pngs = sorted((root / "infrastructure-side" / LABEL_DIR).glob("*.png"))
    assert len(pngs) == FRAMES
    for p in pngs:
        lab = np.asarray(Image.open(p))
        assert lab.dtype == np.uint8 and lab.shape == (SIZE[1], SIZE[0])
        assert set(np.unique(lab)) <= {0, 1, 2, 3}


def gt_samples(scene, cls, step=0.15, r_min=15.0, r_max=65.0):
    """Points along GT lines in the sensor frame, ``r_min`` to ``r_max`` from the pole."""
    out = []
    for e in scene.gt_map.of_class(cls):
        p = e.points
        if cls == MapClass.PED_CROSSING:
            # the outline runs along the outer edges of the first and last bar (p0 -> p3 across
            # the road); sample the centre line of every bar
            ev = (p[3] - p[0]) / np.linalg.norm(p[3] - p[0])
            period = e.attributes["bar_width"] + e.attributes["bar_gap"]
            for k in range(e.attributes["bars"]):
                off = (k * period + 0.5 * e.attributes["bar_width"]) * ev
                a, b = p[0] + off, p[1] + off
                n = max(2, int(np.linalg.norm(b[:2] - a[:2]) / step))
                t = np.linspace(0.05, 0.95, n)[:, None]
                out.append(a + t * (b - a))
            continue
        for a, b in zip(p[:-1], p[1:]):
            n = max(2, int(np.linalg.norm(b[:2] - a[:2]) / step))
            t = np.linspace(0, 1, n)[:, None]
            out.append(a + t * (b - a))
    if not out:
        return np.zeros((0, 3))
    q = np.concatenate(out)
    r = np.hypot(q[:, 0], q[:, 1])
    return q[(r > r_min) & (r < r_max)]


def _project(scene, pts):
    calib = scene.calibration
    hom = np.c_[pts, np.ones(len(pts))] @ calib.projection.T
    z = hom[:, 2]
    uv = hom[:, :2] / np.maximum(z, 1e-6)[:, None]
    W, H = calib.image_size
    ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    return np.round(uv).astype(int), ok


def test_gt_lines_land_on_labelled_and_bright_paint(written):
    scene, root, _, _ = written
    seq = open_dataset(root)[0]
    lab = np.asarray(Image.open(root / "infrastructure-side" / LABEL_DIR / "000000.png"))
    img = load_frame(seq.records[0]).image.astype(np.float64).mean(axis=2)
    hits = brighter = total = 0
    for cls in (MapClass.LANE_DIVIDER, MapClass.STOP_LINE, MapClass.PED_CROSSING):
        pts = gt_samples(scene, cls, r_max=90.0)
        uv, ok = _project(scene, pts)
        # labels mark paint covering half a pixel or more: at 320 px wide a 10-15 cm line is
        # wide enough out to ~40 m of camera depth
        depth = (np.c_[pts, np.ones(len(pts))] @ scene.camera.T_cam_lidar[2])
        ok &= depth < 40.0
        for u, v in uv[ok]:
            win = lab[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2]  # +-1 px: rounding, thin lines
            total += 1  # samples hidden by vehicles or objects count as misses
            if np.any(win == int(cls)):
                hits += 1
                ring = img[max(v - 12, 0):v + 13, max(u - 12, 0):u + 13]
                ring_lab = lab[max(v - 12, 0):v + 13, max(u - 12, 0):u + 13]
                if np.any(ring_lab == 0) and img[v, u] > np.median(ring[ring_lab == 0]):
                    brighter += 1
    assert total > 100
    assert hits / total > 0.85, (hits, total)
    # worn-away paint stays labelled (labels are the marking) but is not bright: most is
    assert brighter / max(hits, 1) > 0.7, (brighter, hits)


def test_gt_lines_land_on_high_intensity_returns(written):
    scene, root, _, _ = written
    f = load_frame(open_dataset(root)[0].records[0])
    from scipy.spatial import cKDTree

    lines = np.concatenate([gt_samples(scene, c, step=0.05) for c in (MapClass.LANE_DIVIDER, MapClass.STOP_LINE)])
    tree = cKDTree(lines[:, :2])
    pts = f.points
    r = np.hypot(pts[:, 0], pts[:, 1])
    ground = np.abs(pts[:, 2] - scene.ground_z(pts[:, 0], pts[:, 1])) < 0.15
    d, _ = tree.query(pts[:, :2])
    sel = ground & (r > 15) & (r < 65)
    on = sel & (d < 0.04)
    off = sel & (d > 0.8) & (d < 3.0)
    assert on.sum() > 30 and off.sum() > 300
    assert np.median(f.intensity[on]) > 2.0 * np.median(f.intensity[off])


def test_occluders_differ_between_frames(written):
    scene, root, _, _ = written
    seq = open_dataset(root)[0]
    a, b = (load_frame(r) for r in (seq.records[0], seq.records[-1]))
    assert len(scene.traffic.agents) > 5
    ia, ib = a.image.astype(int), b.image.astype(int)
    assert np.mean(np.abs(ia - ib).max(axis=2) > 30) > 0.001  # moving vehicles changed pixels
    za = a.points[np.abs(a.points[:, 2] - scene.ground_z(a.points[:, 0], a.points[:, 1])) > 0.4]
    zb = b.points[np.abs(b.points[:, 2] - scene.ground_z(b.points[:, 0], b.points[:, 1])) > 0.4]
    from scipy.spatial import cKDTree

    d, _ = cKDTree(zb).query(za)
    assert np.mean(d > 0.3) > 0.02  # some raised returns moved


def test_report_densities_and_contrast(written):
    _, root, _, out = written
    rep = out["report"]
    assert (root / "report.txt").exists()
    rows = rep["bands"]
    dens = [r["single_frame_density"] for r in rows]
    assert all(d > 0 for d in dens) and dens[0] > dens[-1]
    contrast = [r["paint_asphalt_contrast"] for r in rows if r["paint_asphalt_contrast"] is not None]
    assert contrast and min(contrast) > 1.5
    pooled = [r[f"{FRAMES}_frame_density"] for r in rows]
    assert all(p >= d for p, d in zip(pooled, dens))


def test_gt_map_is_clipped_to_the_annotated_region(written):
    from irujax.sim.layout import MAP_REGION

    scene = written[0]
    gt = scene.gt_map
    x0, y0, x1, y1 = MAP_REGION
    for e in gt:
        if e.cls != MapClass.PED_CROSSING:
            assert np.all((e.xy[:, 0] >= x0 - 1e-6) & (e.xy[:, 0] <= x1 + 1e-6))
            assert np.all((e.xy[:, 1] >= y0 - 1e-6) & (e.xy[:, 1] <= y1 + 1e-6))
    xy = np.concatenate([e.xy for e in gt])
    inside = (xy[:, 0] > 10) & (xy[:, 0] < 70) & (np.abs(xy[:, 1]) < 30)
    assert inside.mean() > 0.5
    # the ground truth lies on the ground surface
    for e in gt:
        np.testing.assert_allclose(e.points[:, 2], scene.ground_z(e.points[:, 0], e.points[:, 1]), atol=1e-9)
