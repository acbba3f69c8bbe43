"""irujax.stages.paint against scipy.ndimage / float64 references, jitted and eager, on seeded
scenes; what completion may and may not change; the pipeline's switch."""

import dataclasses
import inspect
import math

import jax
import numpy as np
import pytest

from irujax.stages import paint
from irujax.stages import ring_contrast as rc
from irujax.types import GridSpec, MapClass
from tests.reference import dense as ref

GRID = GridSpec(x_min=20.0, y_min=-12.0, cell=0.1, nx=240, ny=240)  # 20-44 m: bridged
MODES = {"eager": lambda f: f,
         "jit": lambda f: jax.jit(f, static_argnames=tuple(
             n for n in ("grid", "params", "connectivity") if n in inspect.signature(f).parameters))}
DIV, STOP, XING = int(MapClass.LANE_DIVIDER), int(MapClass.STOP_LINE), int(MapClass.PED_CROSSING)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("density", [0.3, 0.55, 0.7])
def test_connected_components_match_scipy(mode, connectivity, density):
    rng = np.random.default_rng(int(density * 100) + connectivity)
    mask = rng.random((47, 61)) < density
    got = np.asarray(MODES[mode](paint.connected_components)(mask, connectivity=connectivity))
    np.testing.assert_array_equal(got, ref.component_min_index(mask, connectivity))


def test_connected_components_of_a_long_spiral():
    """A path that winds back on itself needs many passes; the labels still converge."""
    m = np.zeros((41, 41), bool)
    lo, hi = 0, 40
    while lo < hi:
        m[lo, lo:hi + 1] = m[lo:hi + 1, hi] = m[hi, lo:hi + 1] = True
        m[lo + 2:hi + 1, lo] = True
        m[lo + 2, lo:lo + 3] = True
        lo, hi = lo + 2, hi - 2
    got = np.asarray(jax.jit(paint.connected_components)(m))
    np.testing.assert_array_equal(got, ref.component_min_index(m, 8))


def _features(paint_mask, height=None, rng=None):
    """Ring-contrast features: paint 6x its asphalt (log contrast 1.79), asphalt jittered
    around 1x, every cell occupied."""
    rng = rng or np.random.default_rng(0)
    f = np.zeros(paint_mask.shape + (4,), np.float32)
    log_c = np.where(paint_mask, math.log(6.0), 0.0) + 0.1 * rng.standard_normal(paint_mask.shape)
    f[..., 0] = log_c / rc.CONTRAST_SCALE
    f[..., 1] = 0.5
    f[..., 2] = 1.0
    f[..., 3] = (np.zeros(paint_mask.shape) if height is None else height) / rc.HEIGHT_SCALE
    return f


def _cells(grid, x0, x1, y0, y1):
    xs, ys = grid.cell_centers()
    return (xs[:, None] >= x0) & (xs[:, None] < x1) & (ys[None, :] >= y0) & (ys[None, :] < y1)


def _line(grid, p0, p1, width):
    xs, ys = grid.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    t = np.clip(((X - p0[0]) * d[0] + (Y - p0[1]) * d[1]) / (d @ d), 0, 1)
    dist = np.hypot(X - p0[0] - t * d[0], Y - p0[1] - t * d[1])
    return dist <= width / 2


def _scene():
    """A zebra of 8 bars 36-39 m away (0.5 m wide, running along x, 0.4 m gaps: bridged that
    far) with 2 bars labelled; a
    dashed divider along x, unlabelled; a thin line at 45 degrees, unlabelled; a bright
    strip on a kerb 0.15 m high; a region the network labelled half divider, half stop
    line."""
    g = GRID
    paint_mask = np.zeros(g.shape, bool)
    cls = np.zeros(g.shape, np.int32)
    bars = np.zeros(g.shape, bool)
    for k in range(8):
        bars |= _cells(g, 36.0, 39.0, -10.0 + 0.9 * k, -9.5 + 0.9 * k)
    paint_mask |= bars
    cls[bars & _cells(g, 36.0, 39.0, -10.0, -8.0)] = XING
    dashes = np.zeros(g.shape, bool)
    for k in range(4):
        dashes |= _cells(g, 21.0 + 4 * k, 23.0 + 4 * k, 3.0, 3.2)
    paint_mask |= dashes
    diagonal = _line(g, (22.0, -8.0), (26.0, -4.0), 0.2)
    paint_mask |= diagonal
    kerb = _cells(g, 20.0, 30.0, 8.0, 8.2)
    paint_mask |= kerb
    height = np.where(_cells(g, 20.0, 34.0, 7.9, 12.0), 0.15, 0.0)
    mixed = _cells(g, 30.0, 32.0, -10.0, -6.0)
    paint_mask |= mixed
    cls[mixed & _cells(g, 30.0, 31.0, -10.0, -6.0)] = DIV
    cls[mixed & _cells(g, 31.0, 32.0, -10.0, -6.0)] = STOP
    return cls, _features(paint_mask, height), dict(bars=bars, dashes=dashes, diagonal=diagonal,
                                                    kerb=kerb, mixed=mixed)  # fmt: skip


def _reference(cls, features, params=paint.PaintParams(), grid=GRID, missed_dividers=True,
               fill_classes=(1, 2, 3)):
    xs, ys = grid.cell_centers()
    kw = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)
          if f.name not in ("enabled", "camera", "direction_bins")}
    return ref.paint_complete(cls, features, xs, ys, contrast_scale=rc.CONTRAST_SCALE,
                              height_scale=rc.HEIGHT_SCALE, missed_dividers=missed_dividers,
                              fill_classes=fill_classes, **kw)  # fmt: skip


@pytest.mark.parametrize("mode", MODES)
def test_scene_is_completed_as_the_rules_say(mode):
    cls, feats, parts = _scene()
    got = np.asarray(MODES[mode](paint.complete)(cls, feats, grid=GRID))
    np.testing.assert_array_equal(got, _reference(cls, feats))
    assert np.all(got[parts["bars"]] == XING)          # the zebra completed from 2 bars
    assert np.all(got[parts["dashes"]] == DIV)         # dashes along the bars: a divider
    assert np.all(got[parts["diagonal"]] == 0)         # 45 degrees off every road direction
    assert np.all(got[parts["kerb"]] == 0)             # bright, but on a kerb
    np.testing.assert_array_equal(got[parts["mixed"]], cls[parts["mixed"]])  # split: untouched


@pytest.mark.parametrize("mode", MODES)
def test_completion_only_adds_no_divider(mode):
    """``missed_dividers=False`` (the camera branch's completion) stops after the regions the
    network labelled: the zebra is completed, no unlabelled line becomes a divider."""
    cls, feats, parts = _scene()
    fn = MODES[mode](lambda c, f: paint.complete(c, f, grid=GRID, missed_dividers=False))
    got = np.asarray(fn(cls, feats))
    np.testing.assert_array_equal(got, _reference(cls, feats, missed_dividers=False))
    assert np.all(got[parts["bars"]] == XING)
    assert np.all(got[parts["dashes"]] == 0) and np.all(got[parts["diagonal"]] == 0)
    full = np.asarray(paint.complete(cls, feats, grid=GRID))
    np.testing.assert_array_equal(got[got > 0], full[got > 0])  # a subset of the full rules


def test_without_any_road_direction_every_thin_line_is_a_divider():
    cls, feats, parts = _scene()
    cls = np.zeros_like(cls)
    got = np.asarray(paint.complete(cls, feats, grid=GRID))
    np.testing.assert_array_equal(got, _reference(cls, feats))
    assert np.all(got[parts["diagonal"]] == DIV) and np.all(got[parts["dashes"]] == DIV)
    assert np.all(got[parts["bars"]] == 0)  # 0.5 m bars are too wide for a divider


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_scenes_match_reference_and_keep_every_label(seed):
    """Random short segments of paint (widths 0.1-0.6 m, any direction, near and far from the
    sensor) and random labels on some of them."""
    rng = np.random.default_rng(seed)
    g = GridSpec(x_min=15.0, y_min=-15.0, cell=0.1, nx=300, ny=300)  # 15-46 m: bridging too
    paint_mask = np.zeros(g.shape, bool)
    cls = np.zeros(g.shape, np.int32)
    for _ in range(40):
        c = rng.uniform([16.0, -14.0], [44.0, 14.0])
        a = rng.uniform(0, np.pi)
        length = rng.uniform(0.5, 5.0)
        d = 0.5 * length * np.array([np.cos(a), np.sin(a)])
        seg = _line(g, c - d, c + d, rng.uniform(0.1, 0.6))
        seg &= rng.random(g.shape) < rng.uniform(0.5, 1.0)  # sparse returns
        paint_mask |= seg
        if rng.random() < 0.4:
            cls[seg & (rng.random(g.shape) < 0.5)] = rng.integers(1, 4)
    feats = _features(paint_mask, rng=rng)
    params = paint.PaintParams(direction_bins=3600)  # a fine histogram: exact angles
    got = np.asarray(jax.jit(paint.complete, static_argnames=("grid", "params"))(
        cls, feats, grid=g, params=params))
    want = _reference(cls, feats, params, grid=g)
    # float32 eigenvectors may put a borderline segment on the other side of a threshold
    assert np.mean(got != want) < 1e-3
    for fill in ((1, 2, 3), (XING,), (DIV, STOP)):  # steps 1-3 only: no eigenvectors
        only = np.asarray(paint.complete(cls, feats, grid=g, params=params,
                                         missed_dividers=False, fill_classes=fill))
        want = _reference(cls, feats, params, grid=g, missed_dividers=False, fill_classes=fill)
        np.testing.assert_array_equal(only, want)
        assert set(np.unique(only[only != cls])) <= set(fill)
    labelled = cls > 0
    np.testing.assert_array_equal(got[labelled], cls[labelled])
    changed = got != cls
    assert np.all(paint.paint_cells(feats, params)[changed])


def test_disabled_is_the_identity():
    cls, feats, _ = _scene()
    got = paint.complete(cls, feats, grid=GRID, params=paint.PaintParams(enabled=False))
    np.testing.assert_array_equal(np.asarray(got), cls)


def test_params_validate():
    with pytest.raises(ValueError, match="bridge_one_from"):
        paint.PaintParams(bridge_one_from=40.0, bridge_two_from=30.0)
    with pytest.raises(ValueError, match="min_contrast"):
        paint.PaintParams(min_contrast=0.0)


def test_pipeline_switch(monkeypatch):
    """``paint.enabled`` decides whether the LiDAR branch completes its labels."""
    from irujax import pipeline
    from irujax.stages import bev

    calls = []
    monkeypatch.setattr(paint, "complete", lambda cls, f, **kw: calls.append(kw) or cls)
    grid = GridSpec(x_min=10.0, y_min=-3.2, cell=0.1, nx=64, ny=64)
    state = bev.init(grid, 4)

    net = pipeline.segment.SegNet(None, {}, input_kind="intensity")
    monkeypatch.setattr(pipeline.segment, "segment_bev",
                        lambda net, image, min_confidence: np.zeros(image.shape[:2], np.int32))
    for enabled in (True, False):
        cfg = pipeline.PipelineConfig(grid=grid, paint=paint.PaintParams(enabled=enabled))
        pipeline.lidar_stage(state, net, cfg=cfg)
    assert len(calls) == 1 and calls[0]["grid"] == grid


@pytest.mark.parametrize("kind", ["intensity", "ring_contrast", "intensity+ring_contrast",
                                  "ring_contrast+intensity"])
def test_completion_reads_the_ring_contrast_features_of_any_network_input(kind):
    """A network reading the ring-contrast features hands its channels of them over; any other
    input has them computed: the same features either way."""
    from irujax import pipeline
    from irujax.stages import bev

    grid = GridSpec(x_min=10.0, y_min=-6.4, cell=0.1, nx=128, ny=128)
    rng = np.random.default_rng(3)
    count = (rng.random(grid.shape) < 0.7) * rng.integers(1, 5, grid.shape)
    stats = np.stack([rng.uniform(0.02, 0.6, grid.shape) * (count > 0), count,
                      (-1.7 + 0.05 * rng.standard_normal(grid.shape)) * (count > 0)], -1)
    stats = jax.numpy.asarray(stats, jax.numpy.float32)
    image = bev.network_input(stats, kind=kind, grid=grid)
    got = pipeline.ring_contrast_input(stats, image, kind, grid)
    want = bev.network_input(stats, kind="ring_contrast", grid=grid)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def _camera_state(grid, cls_votes, paint_mask, rng):
    """A BevState whose every cell holds 2 ground points, paint 6x as bright as asphalt, and
    camera votes: 3 for the class ``cls_votes`` gives, 3 background votes elsewhere."""
    from irujax.stages import bev

    count = np.full(grid.shape, 2, np.int32)
    inten = np.where(paint_mask, 0.6, 0.1) * (1.0 + 0.05 * rng.standard_normal(grid.shape))
    votes = np.zeros(grid.shape + (4,), np.int32)
    votes[..., 0] = np.where(cls_votes > 0, 0, 3)
    for c in (1, 2, 3):
        votes[..., c] = np.where(cls_votes == c, 3, 0)
    f32 = lambda a: jax.numpy.asarray(a, jax.numpy.float32)
    return bev.BevState(sum_intensity=f32(2 * inten), count=jax.numpy.asarray(count),
                        sum_dx=f32(np.full(grid.shape, 0.1)), sum_dy=f32(np.full(grid.shape, 0.1)),
                        sum_z=f32(np.full(grid.shape, -2 * 1.7)),
                        votes=jax.numpy.asarray(votes))  # fmt: skip


@pytest.mark.parametrize("mode", MODES)
def test_camera_cells_are_completed_along_the_paint(mode):
    """With ``paint.camera`` the camera branch's cells (after the LiDAR gate) are completed as
    ``complete(..., missed_dividers=False, fill_classes=(crossing,))`` says, on the
    ring-contrast features of the grid: the zebra, not the half-labelled dash; without it, or
    without ``paint.enabled``, they are the gated cells."""
    from irujax import fusion, segment
    from irujax.stages import bev

    cls, _, parts = _scene()
    rng = np.random.default_rng(5)
    paint_mask = parts["bars"] | parts["dashes"] | parts["diagonal"]
    cls = np.where(parts["mixed"], 0, cls)
    half_dash = parts["dashes"] & _cells(GRID, 21.0, 22.0, 3.0, 3.2)  # half of the first dash
    cls[half_dash] = DIV
    state = _camera_state(GRID, cls, paint_mask, rng)
    camera = segment.CameraParams()

    def fuse(params):
        fn = lambda s: fusion.fuse_cells(s, None, camera=camera, grid=GRID, paint_params=params)
        labels = MODES[mode](fn)(state)
        # every selected cell carries evidence (vectorization weighs its points by it)
        assert np.all(np.asarray(labels.support)[np.asarray(labels.selected)] > 0)
        return np.asarray(labels.camera)

    gated = fuse(None)  # the LiDAR gate keeps some of the 2 labelled bars' cells, no others
    assert np.mean(gated[parts["bars"] & (cls == XING)] == XING) > 0.5
    assert not np.any(gated[parts["bars"] & (cls == 0)])
    stats = bev.cell_stats(state.sum_intensity, state.count, state.sum_z)
    feats = np.asarray(bev.network_input(stats, kind=rc.INPUT_KIND, grid=GRID))
    want = _reference(gated, feats, missed_dividers=False, fill_classes=(XING,))
    got = fuse(paint.PaintParams())
    np.testing.assert_array_equal(got, want)
    assert np.all(got[parts["bars"]] == XING)              # the zebra completed from 2 bars
    np.testing.assert_array_equal(got[parts["dashes"]], gated[parts["dashes"]])  # crossings only
    assert np.any(gated[half_dash] == DIV) and not np.any(got[parts["diagonal"]])
    given = MODES[mode](lambda s, f: fusion.fuse_cells(
        s, None, camera=camera, grid=GRID, paint_params=paint.PaintParams(), paint_features=f))
    np.testing.assert_array_equal(np.asarray(given(state, jax.numpy.asarray(feats)).camera), got)
    for off in (paint.PaintParams(camera=False), paint.PaintParams(enabled=False)):
        np.testing.assert_array_equal(fuse(off), gated)


@pytest.mark.parametrize("mode", MODES)
def test_cell_labels_paint_is_the_road_level_paint_rule(mode):
    """``CellLabels.paint`` (the evidence ``irujax diff`` weighs): the paint rule of step 1
    with the evidence's contrast on the float64 reference features with the ``"road"``
    asphalt level, whatever either branch labelled; all False without a paint rule."""
    from irujax import fusion, segment
    from irujax.stages import bev

    cls, _, parts = _scene()
    rng = np.random.default_rng(11)
    paint_mask = parts["bars"] | parts["dashes"] | parts["diagonal"]
    state = _camera_state(GRID, np.zeros_like(cls), paint_mask, rng)
    params = paint.PaintParams()
    fn = lambda s: fusion.fuse_cells(s, None, camera=segment.CameraParams(), grid=GRID,
                                     paint_params=params)  # fmt: skip
    got = np.asarray(MODES[mode](fn)(state).paint)
    stats = np.asarray(bev.cell_stats(state.sum_intensity, state.count, state.sum_z), np.float64)
    occ = stats[..., 1] > 0
    xs, ys = GRID.cell_centers()
    f = ref.ring_contrast_features(
        np.where(occ, stats[..., 0], 0.0), occ, stats[..., 2], xs, ys, ring_width=rc.RING_WIDTH,
        bins=rc.BINS, floor=rc.INTENSITY_FLOOR, min_cells=rc.MIN_RING_CELLS,
        spread=rc.RING_SPREAD, contrast_range=rc.CONTRAST_RANGE,
        contrast_scale=rc.CONTRAST_SCALE, height_scale=rc.HEIGHT_SCALE, trims=rc.PLANE_TRIMS,
        seed_quantile=rc.SEED_QUANTILE, asphalt_cut=rc.ASPHALT_CUT, level_kind="road")
    want = (occ & (f[..., 0] * rc.CONTRAST_SCALE >= math.log(fusion.EVIDENCE_MIN_CONTRAST))
            & (np.abs(f[..., 3] * rc.HEIGHT_SCALE) <= params.max_height))
    # float32 bins: a cell within rounding of the contrast threshold may flip
    assert np.mean(got != want) < 1e-3
    assert got[paint_mask & occ].mean() > 0.95 and not got[~paint_mask].any()
    no_rule = MODES[mode](lambda s: fusion.fuse_cells(s, None, camera=segment.CameraParams(),
                                                      grid=GRID))(state)  # fmt: skip
    assert not np.asarray(no_rule.paint).any()
