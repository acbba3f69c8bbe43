"""Per-distance-band IoU and ground-point density per band, against brute force."""

import math

import numpy as np
import pytest

from irujax.metrics import bands
from irujax.metrics import evaluation as metrics
from irujax.metrics.rasterize import Patch
from irujax.types import GridSpec
from tests.eval.maps import dataset
from tests.eval.reference import CLASSES, _instances


def test_band_iou_vs_per_pixel_reference():
    preds, gts = dataset(21, n=2)
    p = metrics.MetricParams(resolution=0.5, thickness=3, maptr_thresholds=())
    r = metrics.evaluate(preds, gts, params=p)
    # pixel centres of the 120 x 120 canvas in the sensor frame
    col, row = np.meshgrid(np.arange(120), np.arange(120))
    x = 10.0 + (col + 0.5) * 0.5
    y = -30.0 + (row + 0.5) * 0.5
    rng_m = np.sqrt(x**2 + y**2)
    inter = np.zeros((5, 3), int)
    union = np.zeros((5, 3), int)
    for pm, gm in zip(preds, gts, strict=True):
        pi = _instances(pm, (40.0, 0.0), 60.0, 60.0, 0.5, 3)
        gi = _instances(gm, (40.0, 0.0), 60.0, 60.0, 0.5, 3)
        for c in range(3):
            a = np.zeros((120, 120), bool)
            b = np.zeros((120, 120), bool)
            for k, _, mask in pi:
                a |= mask if k == c else False
            for k, _, mask in gi:
                b |= mask if k == c else False
            for k, (lo, hi) in enumerate(bands.DISTANCE_BANDS):
                inb = (rng_m >= lo) & (rng_m < hi)
                inter[k, c] += int((a & b & inb).sum())
                union[k, c] += int(((a | b) & inb).sum())
    for k, band in enumerate(bands.DISTANCE_BANDS):
        block = r["distance_bands"][bands.band_key(band)]
        for c, name in enumerate(CLASSES):
            assert block["per_class"][name]["intersect_pixels"] == inter[k, c]
            assert block["per_class"][name]["union_pixels"] == union[k, c]
            want = inter[k, c] / union[k, c] if union[k, c] else None
            assert block["per_class"][name]["iou"] == want
        ious = [inter[k, c] / union[k, c] for c in range(3) if union[k, c]]
        assert block["mIoU"] == pytest.approx(np.mean(ious) if ious else None)
    # bands partition part of the canvas: band counts never exceed the totals
    for c, name in enumerate(CLASSES):
        assert union[:, c].sum() <= r["per_class"][name]["union_pixels"]


def test_sector_area_full_ring_and_patch():
    a = bands.SectorArea(patch=None)
    assert a.area((15.0, 25.0)) == pytest.approx(math.pi * (25**2 - 15**2), rel=1e-9)
    # ring restricted to the default patch x in [10, 70), y in [-30, 30): vs a fine-grid integral
    a = bands.SectorArea(patch=Patch())
    h = 0.02
    xs = np.arange(10.0 + h / 2, 70.0, h)
    ys = np.arange(-30.0 + h / 2, 30.0, h)
    r = np.hypot(xs[:, None], ys[None, :])
    for lo, hi in bands.DISTANCE_BANDS:
        grid = np.count_nonzero((r >= lo) & (r < hi)) * h * h
        assert a.area((lo, hi)) == pytest.approx(grid, rel=2e-4)
    # a 100 degree FOV cuts the near band (which the patch does not)
    fov = bands.SectorArea(patch=Patch(), azimuth_deg=(-50.0, 50.0))
    assert fov.area((15.0, 25.0)) < a.area((15.0, 25.0))
    ring = bands.SectorArea(patch=None, azimuth_deg=(-50.0, 50.0))
    assert ring.area((15.0, 25.0)) == pytest.approx(math.pi * (25**2 - 15**2) * 100 / 360, rel=1e-6)


def test_ground_point_density_counts_and_area():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform([0, -40], [80, 40], (20000, 2)), rng.normal(-6, 0.05, 20000)]
    area = bands.SectorArea(patch=Patch(), azimuth_deg=(-50.0, 50.0))
    out = bands.ground_point_density(pts, area=area, num_frames=2)
    x, y = pts[:, 0], pts[:, 1]
    r = np.hypot(x, y)
    az = np.degrees(np.arctan2(y, x))
    inside = (x >= 10) & (x < 70) & (y >= -30) & (y < 30) & (az >= -50) & (az <= 50)
    for lo, hi in bands.DISTANCE_BANDS:
        row = out[bands.band_key((lo, hi))]
        n = int(np.count_nonzero(inside & (r >= lo) & (r < hi)))
        assert row["points"] == n
        assert row["density_per_m2"] == pytest.approx(n / (2 * row["area_m2"]))
    # uniform points over 80 x 80 m: the density is ~ 20000 / 6400 per m^2 (per frame: half)
    for row in out.values():
        assert row["density_per_m2"] == pytest.approx(20000 / 6400 / 2, rel=0.12)
    # a list of chunks is pooled
    assert bands.ground_point_density([pts[:5000], pts[5000:]], area=area, num_frames=2) == out


def test_cell_area_density():
    grid = GridSpec()
    mask = np.zeros(grid.shape, bool)
    mask[:, 250:350] = True  # a 10 m wide road along x (y in [-5, 5))
    area = bands.CellArea(grid, mask)
    xs, ys = grid.cell_centers()
    rr = np.hypot(xs[:, None], ys[None, :])
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(10, 70, 5000), rng.uniform(-30, 30, 5000)]
    out = bands.ground_point_density(pts, area=area)
    for lo, hi in bands.DISTANCE_BANDS:
        row = out[bands.band_key((lo, hi))]
        assert row["area_m2"] == pytest.approx(
            np.count_nonzero(mask & (rr >= lo) & (rr < hi)) * 0.01
        )
        i = np.floor((pts[:, 0] - 10) / 0.1).astype(int)
        j = np.floor((pts[:, 1] + 30) / 0.1).astype(int)
        ok = mask[i, j] & (rr[i, j] >= lo) & (rr[i, j] < hi)
        assert row["points"] == int(ok.sum())
    with pytest.raises(ValueError):
        bands.CellArea(grid, np.zeros((3, 3), bool))


def test_evaluate_reports_density():
    preds, gts = dataset(2, n=1)
    pts = np.random.default_rng(0).uniform([10, -30], [70, 30], (3000, 2))
    r = metrics.evaluate(
        preds, gts, params=metrics.MetricParams(maptr_thresholds=()), ground_points=[pts]
    )
    gd = r["ground_density"]
    assert gd["area"]["kind"] == "sector" and gd["num_frames"] == 1
    assert sum(v["points"] for v in gd["per_band"].values()) <= 3000
    assert set(gd["per_band"]) == {"15-25", "25-35", "35-45", "45-55", "55-65"}


def test_band_validation():
    with pytest.raises(ValueError):
        bands.validate_bands([(25.0, 15.0)])
    with pytest.raises(ValueError):
        bands.SectorArea(azimuth_deg=(50.0, -50.0))
