"""Cross-modal agreement and the calibration check, against float64 NumPy references and on
the analytic scene (known paint, known calibration)."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from irujax import agreement, calibcheck, segment
from irujax.stages import ground, project
from irujax.pipeline import PipelineConfig
from irujax.types import Calibration
from tests import pipeline_scene as scene


def _paint_reference(pts, inten, g, k=agreement.PAINT_CONTRAST, w=agreement.RING_WIDTH_M,
                     min_n=agreement.MIN_RING_POINTS):  # fmt: skip
    """float64, one ring at a time with np.sort."""
    pts = pts.astype(np.float64)
    ring = np.minimum(np.floor(np.hypot(pts[:, 0], pts[:, 1]) / w), agreement.NUM_RINGS - 1)
    out = np.zeros(len(pts), bool)
    for r in np.unique(ring[g]):
        m = g & (ring == r)
        v = np.sort(inten[m].astype(np.float64))
        if len(v) < min_n:
            continue
        out[m] = inten[m].astype(np.float64) > k * v[(len(v) - 1) // 2]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lidar_paint_matches_reference(seed):
    rng = np.random.default_rng(seed)
    n = 3000
    pts = np.c_[rng.uniform(-60, 60, (n, 2)), rng.normal(-1.7, 0.05, n)].astype(np.float32)
    inten = rng.lognormal(np.log(0.08), 0.4, n)
    bright = rng.random(n) < 0.05
    inten[bright] *= rng.uniform(2, 10, bright.sum())
    inten = np.clip(inten, 0, 1).astype(np.float32)
    g = rng.random(n) < 0.8
    got = np.asarray(agreement.lidar_paint(pts, inten, g))
    ref = _paint_reference(pts, inten, g)
    np.testing.assert_array_equal(got, ref)
    assert 0 < ref.sum() < bright.sum() + 50  # bright points, mostly; none off the ground
    assert not got[~g].any()


def test_histogram_and_scores_match_reference():
    rng = np.random.default_rng(3)
    n = 2000
    pts = np.c_[rng.uniform(-80, 80, (n, 2)), np.zeros(n)].astype(np.float32)
    paint = rng.random(n) < 0.3
    cls = rng.integers(-1, 4, n)
    h = np.asarray(agreement.histogram(pts, paint, cls))
    d = np.hypot(pts[:, 0], pts[:, 1]).astype(np.float64)
    band = np.digitize(d, agreement.DISTANCE_BANDS_M[1:-1])
    ref = np.zeros_like(h)
    for i in range(n):
        if cls[i] >= 0:
            ref[int(paint[i]), cls[i], band[i]] += 1
    np.testing.assert_array_equal(h, ref)
    s = agreement.scores(h)
    cam = (cls > 0)
    assert s["camera_supported"] == round(np.sum(cam & paint) / np.sum(cam), 4)
    assert s["lidar_supported"] == round(np.sum(paint & cam) / np.sum(paint & (cls >= 0)), 4)
    far = band == 3
    assert s["lidar_supported_by_band"]["60m+"] == round(
        np.sum(paint & cam & far) / np.sum(paint & (cls >= 0) & far), 4)
    assert agreement.scores(agreement.empty_histogram())["camera_supported"] is None


def test_rotation_matches_scipy():
    rng = np.random.default_rng(4)
    for d in rng.uniform(-5, 5, (5, 3)):
        ref = Rotation.from_euler("ZYX", d, degrees=True).as_matrix()
        np.testing.assert_allclose(np.asarray(calibcheck.rotation(d))[:3, :3], ref, atol=1e-6)


def _yawed(cal: Calibration, yaw_deg: float) -> Calibration:
    """``cal`` with its extrinsic rotated by ``yaw_deg`` about the LiDAR's z axis."""
    D = np.eye(4)
    D[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    return Calibration(K=cal.K, image_size=cal.image_size, T_cam_lidar=cal.T_cam_lidar @ D)


@pytest.fixture(scope="module")
def scene_frame():
    rng = np.random.default_rng(5)
    cal = scene.calibration(320, 180)
    img = scene.render_image(cal)
    pts, inten = scene.lidar_points(rng, spacing=0.12)
    _, g = ground.fit_ground_plane(pts, np.ones(len(pts), bool), params=PipelineConfig().ground)
    return cal, img, pts, inten, np.asarray(g)


def _camera_classes(cal, img, pts, g):
    net = segment.split_network(scene.FixedCameraNet(scene.stop_line_rows(cal),
                                                         height=cal.image_size[1]),
                                 {"input_size": list(cal.image_size)})  # fmt: skip
    cmap = segment.segment_camera(net, img[None], min_confidence=0.5)[0]
    cls, _ = project.camera_classes(pts, g, cal.projection, cmap)
    return np.asarray(cls)


@pytest.mark.slow
def test_agreement_on_the_scene_falls_with_a_wrong_calibration(scene_frame):
    cal, img, pts, inten, g = scene_frame
    paint = np.asarray(agreement.lidar_paint(pts, inten, g))
    truth = scene.paint_class(pts[:, 0], pts[:, 1]) > 0
    assert np.mean(truth[paint]) > 0.99 and np.mean(paint[truth & g]) > 0.95
    good = agreement.scores(agreement.histogram(pts, paint, _camera_classes(cal, img, pts, g)))
    bad = agreement.scores(agreement.histogram(pts, paint,
                                               _camera_classes(_yawed(cal, 2.0), img, pts, g)))
    assert good["lidar_supported"] > 0.5 and good["camera_supported"] > 0.5
    assert bad["lidar_supported"] < 0.5 * good["lidar_supported"]


def test_check_recovers_a_one_degree_yaw(scene_frame):
    cal, img, pts, inten, g = scene_frame
    net = segment.split_network(scene.FixedCameraNet(scene.stop_line_rows(cal),
                                                         height=cal.image_size[1]),
                                 {"input_size": list(cal.image_size)})  # fmt: skip
    prob = np.asarray(calibcheck._paint_probability_jit(net, img[None]))[0]
    stored = _yawed(cal, -1.0)  # the stored extrinsic is off by -1 degree of yaw
    ev = calibcheck.stack_evidence([calibcheck.frame_evidence(pts, inten, g, prob,
                                                              stored.projection)])
    res = calibcheck.search(ev, calibcheck.CheckParams(range_deg=1.5, coarse_steps=7,
                                                          refine_levels=2))
    assert res.warn
    assert abs(res.best_deg[0] - 1.0) < 0.2 and abs(res.best_deg[1]) < 0.3
    assert res.score_best > res.score_stored
    # the true calibration is left alone
    ok = calibcheck.search(calibcheck.stack_evidence(
        [calibcheck.frame_evidence(pts, inten, g, prob, cal.projection)]),
        calibcheck.CheckParams(range_deg=1.5, coarse_steps=7, refine_levels=1))
    assert not ok.warn and ok.offset_deg < 0.3


def _transform_reference(d):
    D = np.eye(4)
    D[:3, :3] = Rotation.from_euler("ZYX", d[:3], degrees=True).as_matrix()
    D[:3, 3] = d[3:6] if len(d) == 6 else 0.0
    return D


def test_transform_rotates_then_translates():
    rng = np.random.default_rng(14)
    p = rng.normal(size=(20, 3)) * 10
    for d in np.c_[rng.uniform(-3, 3, (4, 3)), rng.uniform(-0.5, 0.5, (4, 3))]:
        D = np.asarray(calibcheck.transform(d), np.float64)
        np.testing.assert_allclose(D, _transform_reference(d), atol=1e-6)
        want = p @ Rotation.from_euler("ZYX", d[:3], degrees=True).as_matrix().T + d[3:]
        np.testing.assert_allclose((np.c_[p, np.ones(20)] @ D.T)[:, :3], want, atol=1e-4)
    np.testing.assert_array_equal(np.asarray(calibcheck.transform(d[:3])),
                                  np.asarray(calibcheck.rotation(d[:3])))


def test_check_corrects_a_translated_extrinsic(scene_frame):
    """The stored extrinsic moved 0.3 m sideways and 0.2 m down: the check warns, and its
    corrected extrinsic puts the LiDAR's paint points back where the true one does (a small
    translation and a small rotation look alike for far points, so the test judges the
    correction by the reprojection, not by the split between the two)."""
    cal, img, pts, inten, g = scene_frame
    net = segment.split_network(scene.FixedCameraNet(scene.stop_line_rows(cal),
                                                         height=cal.image_size[1]),
                                 {"input_size": list(cal.image_size)})  # fmt: skip
    prob = np.asarray(calibcheck._paint_probability_jit(net, img[None]))[0]
    err = _transform_reference(np.array([0, 0, 0, 0.0, 0.3, -0.2]))
    stored = Calibration(K=cal.K, image_size=cal.image_size, T_cam_lidar=cal.T_cam_lidar @ err)
    ev = calibcheck.stack_evidence([calibcheck.frame_evidence(pts, inten, g, prob,
                                                              stored.projection)])
    params = calibcheck.CheckParams(range_deg=1.0, coarse_steps=7, refine_levels=2, range_m=0.4)
    res = calibcheck.search(ev, params)
    assert res.warn and res.score_best > res.score_stored

    paint = np.asarray(agreement.lidar_paint(pts, inten, g))
    hom = np.c_[pts[paint], np.ones(int(paint.sum()))].astype(np.float64)

    def pixels(P):
        q = hom @ np.asarray(P, np.float64).T
        return q[:, :2] / q[:, 2:3]

    truth = pixels(cal.projection)
    front = (hom @ np.asarray(cal.projection, np.float64).T)[:, 2] > 0.1
    fixed = np.asarray(stored.projection, np.float64) @ _transform_reference(res.delta)
    before = np.median(np.linalg.norm(pixels(stored.projection) - truth, axis=1)[front])
    after = np.median(np.linalg.norm(pixels(fixed) - truth, axis=1)[front])
    assert before > 2.0 and after < 0.35 * before
    # rotations only absorb most of it here (3.2 -> 0.79 px against 0.75 px with the
    # translation, at the time of writing), but agree measurably less
    rot_only = calibcheck.search(ev, dataclasses.replace(params, range_m=0.0))
    assert rot_only.best_m == (0.0, 0.0, 0.0)
    assert rot_only.score_best < res.score_best - 0.005


def _scores_reference(ev, deltas):
    """float64 NumPy: project, keep visible points, bilinear sample (centres at +0.5, edges
    clamped), paint mean minus asphalt mean, summed over frames."""
    out = []
    for d in deltas:
        D = _transform_reference(np.asarray(d, np.float64))
        tot = np.zeros(4)
        for f in range(ev.P.shape[0]):
            img = np.asarray(ev.paint_prob[f], np.float64)
            h, w = img.shape
            P = np.asarray(ev.P[f], np.float64) @ D
            for k, (pts, val) in enumerate(((ev.paint, ev.paint_valid),
                                            (ev.asphalt, ev.asphalt_valid))):
                p = np.asarray(pts[f], np.float64)[np.asarray(val[f])]
                q = np.c_[p, np.ones(len(p))] @ P.T
                ok = q[:, 2] > 0.1
                uv = q[ok, :2] / q[ok, 2:3]
                vis = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
                x = np.clip(uv[vis, 0] - 0.5, 0, w - 1)
                y = np.clip(uv[vis, 1] - 0.5, 0, h - 1)
                x0 = np.clip(np.floor(x).astype(int), 0, w - 2)
                y0 = np.clip(np.floor(y).astype(int), 0, h - 2)
                fx, fy = x - x0, y - y0
                v = ((img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy)
                     + (img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx) * fy)
                tot[2 * k] += v.sum()
                tot[2 * k + 1] += vis.sum()
        out.append(tot[0] / max(tot[1], 1) - tot[2] / max(tot[3], 1))
    return np.array(out)


def test_calibration_scores_match_reference():
    rng = np.random.default_rng(6)
    cal = scene.calibration(64, 36)
    frames = []
    for _ in range(2):
        pts = np.c_[rng.uniform(12, 40, (300, 1)), rng.uniform(-6, 6, (300, 1)),
                    np.full((300, 1), scene.GROUND_Z)].astype(np.float32)  # fmt: skip
        frames.append((pts[:40], pts[40:], rng.random((36, 64)).astype(np.float32),
                       cal.projection.astype(np.float32)))  # fmt: skip
    ev = calibcheck.stack_evidence(frames)
    deltas = np.r_[np.zeros((1, 3)), rng.uniform(-2, 2, (4, 3))]
    got = np.asarray(calibcheck.scores_jit(ev, deltas))
    np.testing.assert_allclose(got, _scores_reference(ev, deltas), atol=2e-4)
    six = np.c_[rng.uniform(-2, 2, (4, 3)), rng.uniform(-0.4, 0.4, (4, 3))]
    got = np.asarray(calibcheck.scores(ev, six))  # not jitted
    np.testing.assert_allclose(got, _scores_reference(ev, six), atol=2e-4)
