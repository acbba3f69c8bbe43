"""Pictures: class colours land on the pixels where the elements are (positions computed here)."""

import numpy as np
import pytest
from PIL import Image

from irujax import geometry
from irujax.export import bev_layout, render_bev, render_camera_overlay
from irujax.types import CLASS_COLORS_RGB, Calibration, GridSpec, MapClass, MapElement, VectorMap

GRID = GridSpec(x_min=10.0, y_min=-10.0, cell=0.1, nx=200, ny=200)


def _pred():
    return VectorMap(
        (
            MapElement(MapClass.LANE_DIVIDER, [[12.0, 5.0], [28.0, 5.0]]),
            MapElement(MapClass.LANE_DIVIDER, [[12.0, 8.0], [27.0, 1.0]]),  # oblique
            MapElement(MapClass.STOP_LINE, [[15.0, -8.0], [15.0, -2.0]]),
            MapElement(
                MapClass.PED_CROSSING, [[20.0, -8.0], [26.0, -8.0], [26.0, -3.0], [20.0, -3.0]]
            ),
        )
    )


def _gt():
    return VectorMap((MapElement(MapClass.LANE_DIVIDER, [[12.0, -5.0], [28.0, -5.0]]),))


def _png(path):
    return np.asarray(Image.open(path).convert("RGB")).astype(np.int64)


def _has_color_near(img, col, row, rgb, r=1):
    c, w = int(np.floor(col)), int(np.floor(row))
    patch = img[w - r : w + r + 1, c - r : c + r + 1]
    return bool(np.any(np.all(patch == np.asarray(rgb), axis=-1)))


def _bev(rng):
    return rng.uniform(0.0, 0.4, GRID.shape)


def test_bev_colours_at_element_pixels(tmp_path, rng):
    p = render_bev(tmp_path / "bev.png", _bev(rng), GRID, _pred(), gt=_gt(), title="t")
    img = _png(p)
    lay = bev_layout(GRID, panels=2)
    assert img.shape == (lay.height, lay.width, 3)
    samples = [
        (0, MapClass.LANE_DIVIDER, [(16.0, 5.0), (24.0, 5.0)]),
        (0, MapClass.LANE_DIVIDER, [(12.0 + 15.0 * f, 8.0 - 7.0 * f) for f in (0.2, 0.45, 0.8)]),
        (0, MapClass.STOP_LINE, [(15.0, -7.0), (15.0, -4.5), (15.0, -2.5)]),
        (0, MapClass.PED_CROSSING, [(20.0, -6.0), (23.0, -8.0), (26.0, -5.0), (22.0, -3.0)]),
        (1, MapClass.LANE_DIVIDER, [(14.0, -5.0), (26.0, -5.0)]),
    ]
    for panel, cls, pts in samples:
        for x, y in pts:
            col, row = lay.pixel(panel, x, y)
            assert _has_color_near(img, col, row, CLASS_COLORS_RGB[cls]), (panel, cls, x, y)
    # Off the map the picture is the grey intensity image (R = G = B) ...
    for x, y in [(33.0, 9.0), (11.0, -9.0), (18.0, 0.0)]:
        col, row = lay.pixel(0, x, y)
        r, g, b = img[int(row), int(col)]
        assert r == g == b
    # ... inside the crossing the fill tints it blue, and the GT panel does not show pred.
    col, row = lay.pixel(0, 23.0, -5.5)
    r, g, b = img[int(row), int(col)]
    assert b > r and b > g
    col, row = lay.pixel(1, 16.0, 5.0)
    assert not _has_color_near(img, col, row, CLASS_COLORS_RGB[MapClass.LANE_DIVIDER], r=2)


def test_bev_orientation_x_up_y_left(tmp_path, rng):
    lay = bev_layout(GRID, panels=1)
    near_right = lay.pixel(0, 11.0, -9.0)
    far_left = lay.pixel(0, 29.0, 9.0)
    assert far_left[1] < near_right[1]  # farther ahead = higher up (smaller row)
    assert far_left[0] < near_right[0]  # +y (left of the sensor) = left in the picture
    # The intensity image follows the same mapping: a bright cell shows where pixel() says.
    img = np.zeros(GRID.shape)
    i, j = int((27.05 - GRID.x_min) / GRID.cell), int((7.05 - GRID.y_min) / GRID.cell)
    img[i - 2 : i + 3, j - 2 : j + 3] = 1.0
    png = _png(render_bev(tmp_path / "o.png", img, GRID, VectorMap()))
    col, row = lay.pixel(0, 27.05, 7.05)
    assert np.all(png[int(row), int(col)] == 255)


def test_bev_png_bytes_are_deterministic(tmp_path, rng):
    bev = _bev(rng)
    a = render_bev(tmp_path / "a.png", bev, GRID, _pred()).read_bytes()
    b = render_bev(tmp_path / "b.png", bev, GRID, _pred()).read_bytes()
    assert a == b
    with pytest.raises(ValueError, match="bev_intensity"):
        render_bev(tmp_path / "c.png", np.zeros((5, 5)), GRID, _pred())
    assert not (tmp_path / "c.png").exists()


def _camera():
    # Camera at the LiDAR origin looking along +x: x_cam = -y, y_cam = -z, z_cam = x.
    R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    K = np.array([[1000.0, 0.0, 640.0], [0.0, 1000.0, 360.0], [0.0, 0.0, 1.0]])
    return Calibration(
        K=K, image_size=(1280, 720), T_cam_lidar=geometry.make_transform(R, [0.0, 0.0, 0.0])
    )


def _project(calib, xyz):
    pc = geometry.apply(calib.T_cam_lidar, np.atleast_2d(xyz))
    uvw = pc @ calib.K.T
    return uvw[:, :2] / uvw[:, 2:]


def test_camera_overlay_colours_at_projected_points(tmp_path):
    calib = _camera()
    plane = np.array([0.0, 0.0, 1.0, 6.0])  # ground at z = -6
    vm = VectorMap(
        (
            MapElement(MapClass.LANE_DIVIDER, [[12.0, 2.0], [40.0, 2.0]]),
            MapElement(MapClass.STOP_LINE, [[20.0, -3.0], [20.0, 3.0]]),
            MapElement(
                MapClass.PED_CROSSING, [[22.0, -5.0], [26.0, -5.0], [26.0, -1.0], [22.0, -1.0]]
            ),
            MapElement(
                MapClass.LANE_DIVIDER, [[-20.0, -2.0], [30.0, -2.0]]
            ),  # runs behind the camera
        )
    )
    base = np.full((720, 1280, 3), 90, dtype=np.uint8)
    out = _png(render_camera_overlay(tmp_path / "cam.png", base, calib, vm, plane))
    checks = [
        (MapClass.LANE_DIVIDER, [[30.0, 2.0, -6.0], [35.0, 2.0, -6.0]]),
        (MapClass.STOP_LINE, [[20.0, -1.5, -6.0], [20.0, 2.0, -6.0]]),
        (MapClass.PED_CROSSING, [[22.0, -3.0, -6.0], [24.0, -5.0, -6.0], [26.0, -4.0, -6.0]]),
        (MapClass.LANE_DIVIDER, [[18.0, -2.0, -6.0], [21.0, -2.0, -6.0]]),
    ]
    for cls, pts in checks:
        for uv in _project(calib, pts):
            assert _has_color_near(out, uv[0], uv[1], CLASS_COLORS_RGB[cls]), (cls, uv)
    # Nothing from behind the camera: above the horizon (v < cy) the image is untouched.
    assert np.all(out[:350] == 90)
    # The crossing's inside is tinted, outside it is not.
    u, v = _project(calib, [[24.0, -3.0, -6.0]])[0]
    px = out[int(v), int(u)]
    assert px[2] > px[0] and not np.all(px == 90)
    u, v = _project(calib, [[24.0, -8.0, -6.0]])[0]
    assert np.all(out[int(v), int(u)] == 90)


def test_camera_overlay_scales_calibration_and_is_deterministic(tmp_path):
    calib = _camera()
    plane = np.array([0.0, 0.0, 1.0, 6.0])
    vm = VectorMap((MapElement(MapClass.STOP_LINE, [[20.0, -3.0], [20.0, 3.0]]),))
    small = np.full((360, 640, 3), 90, dtype=np.uint8)
    a = render_camera_overlay(tmp_path / "a.png", small, calib, vm, plane)
    b = render_camera_overlay(tmp_path / "b.png", small, calib, vm, plane)
    assert a.read_bytes() == b.read_bytes()
    out = _png(a)
    uv = _project(calib.scaled(640, 360), [[20.0, 0.5, -6.0]])[0]
    assert _has_color_near(out, uv[0], uv[1], CLASS_COLORS_RGB[MapClass.STOP_LINE])
    with pytest.raises(ValueError, match="vertical"):
        render_camera_overlay(tmp_path / "c.png", small, calib, vm, [1.0, 0.0, 0.0, 3.0])
