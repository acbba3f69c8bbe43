"""The data model: class table, calibration, grids and vector maps."""

import dataclasses

import numpy as np
import pytest

from irujax import geometry
from irujax.types import (
    CLASS_NAMES,
    MAP_CLASSES,
    Calibration,
    GridSpec,
    MapClass,
    MapElement,
    VectorMap,
    class_id,
)


def _K():
    return np.array([[2186.4, 0, 968.7], [0, 2332.2, 542.4], [0, 0, 1.0]])


def test_class_table_is_one_numbering():
    assert CLASS_NAMES == ("background", "lane_divider", "stop_line", "ped_crossing")
    assert [int(c) for c in MAP_CLASSES] == [1, 2, 3]
    assert class_id("ped_crossing") is MapClass.PED_CROSSING
    with pytest.raises(ValueError):
        class_id("curb")


def test_calibration_keeps_raw_and_rigid_rotation():
    R = geometry.rotation_z(0.3) @ np.diag([1.0, 0.83, 1.0])  # DAIR-like non-orthonormal
    T = geometry.make_transform(R, [0.1, -6.0, 7.0])
    cal = Calibration(K=_K(), image_size=(1920, 1080), T_cam_lidar=T)
    np.testing.assert_array_equal(cal.T_cam_lidar, T)
    Rr = cal.T_cam_lidar_rigid[:3, :3]
    np.testing.assert_allclose(Rr @ Rr.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rr) == pytest.approx(1.0)
    np.testing.assert_array_equal(cal.T_cam_lidar_rigid[:3, 3], T[:3, 3])


def test_orthonormalize_rejects_reflection_and_singular():
    with pytest.raises(ValueError, match="reflection"):
        geometry.orthonormalize(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="singular"):
        geometry.orthonormalize(np.diag([1.0, 1.0, 0.0]))


def test_scaled_calibration_maps_pixel_centres():
    T = geometry.make_transform(np.eye(3), [0, 0, 0])
    cal = Calibration(K=_K(), image_size=(1920, 1080), T_cam_lidar=T)
    small = cal.scaled(480, 270)
    p = np.array([1.0, -0.5, 20.0])
    uv = cal.K @ p
    uv = uv[:2] / uv[2]
    uv_small = small.K @ p
    uv_small = uv_small[:2] / uv_small[2]
    np.testing.assert_allclose(uv_small, (uv + 0.5) / 4 - 0.5, rtol=0, atol=1e-9)


def test_invert_is_general_inverse():
    rng = np.random.default_rng(1)
    T = geometry.make_transform(rng.normal(size=(3, 3)) + 3 * np.eye(3), rng.normal(size=3))
    np.testing.assert_allclose(geometry.invert(T) @ T, np.eye(4), atol=1e-12)


def test_grid_spec_bounds():
    g = GridSpec.from_bounds(0.0, 10.05, -1.0, 1.0, 0.1)
    assert g.shape == (101, 20)
    xs, ys = g.cell_centers()
    assert xs[0] == pytest.approx(0.05) and ys[-1] == pytest.approx(0.95)


def test_map_element_validates_and_freezes():
    e = MapElement("stop_line", [[0, 0], [1, 0]])
    assert e.cls is MapClass.STOP_LINE and e.points.dtype == np.float64
    with pytest.raises(ValueError):
        e.points[0, 0] = 3.0
    with pytest.raises(ValueError):
        MapElement(MapClass.LANE_DIVIDER, [[0, 0], [np.nan, 1]])
    with pytest.raises(ValueError):
        MapElement(MapClass.BACKGROUND, [[0, 0], [1, 1]])
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.confidence = 0.5


def test_vector_map_transform_and_counts():
    m = VectorMap(
        (
            MapElement(1, [[0, 0], [10, 0]]),
            MapElement(3, [[0, 0], [1, 0], [1, 1]]),
        )
    )
    T = geometry.make_transform(geometry.rotation_z(np.pi / 2), [5, 0, 0])
    w = m.transformed(T, "world")
    np.testing.assert_allclose(w.elements[0].points, [[5, 0], [5, 10]], atol=1e-12)
    assert w.frame == "world" and m.counts() == {"lane_divider": 1, "stop_line": 0, "ped_crossing": 1}
