"""Shared maps for the export tests."""

import numpy as np
import pytest

from irujax import geometry
from irujax.types import MapClass, MapElement, VectorMap


def sample_map(*, with_3d: bool = False) -> VectorMap:
    """A small sensor-frame map with every class, styles, odd attributes and ids."""
    els = [
        MapElement(
            MapClass.LANE_DIVIDER,
            [[20.0, 1.75], [35.5, 1.80], [60.25, 3.1]],
            0.93,
            "fusion",
            40,
            "lane_divider-0",
            {"style": "dashed", "rms": 0.04, "pieces": 7},
        ),
        MapElement(
            MapClass.LANE_DIVIDER,
            [[20.0, -1.75], [60.0, -1.70]],
            0.71,
            "lidar",
            40,
            "lane_divider-1",
            {"style": "solid"},
        ),
        MapElement(
            MapClass.STOP_LINE,
            [[18.6, -6.0], [18.55, 7.0]],
            0.88,
            "camera",
            40,
            "stop_line-0",
            {"num_points": 312},
        ),
        MapElement(
            MapClass.PED_CROSSING,
            [[12.0, -7.0], [17.0, -7.0], [17.1, 7.0], [12.0, 7.0]],
            0.97,
            "fusion",
            40,
            "ped_crossing-0",
            {"area": 70.3},
        ),
    ]
    if with_3d:
        els.append(
            MapElement(
                MapClass.LANE_DIVIDER,
                [[25.0, 8.0, -1.7], [45.0, 8.5, -1.75]],
                0.5,
                "fusion",
                40,
                "lane_divider-3d",
                {"style": "solid"},
            )
        )
    return VectorMap(tuple(els), meta={"intersection": "synthetic-01", "frames_used": 40})


def T_world_lidar() -> np.ndarray:
    """A roadside pose: yaw 120 degrees, slight tilt, far from the world origin."""
    R = geometry.rotation_z(np.radians(120.0)) @ geometry.orthonormalize(
        np.array([[1.0, 0.0, 0.01], [0.0, 1.0, -0.02], [-0.01, 0.02, 1.0]])
    )
    return geometry.make_transform(R, [2636.4, 1745.2, 21.3])


ORIGIN = (39.7915, 116.4937)


@pytest.fixture
def vmap():
    return sample_map()


def assert_same_elements(
    a: VectorMap, b: VectorMap, *, atol: float = 0.0, ring_may_reverse: bool = False
):
    assert len(a) == len(b)
    for ea, eb in zip(a, b, strict=True):
        assert ea.cls == eb.cls and ea.element_id == eb.element_id and ea.source == eb.source
        assert ea.frames_used == eb.frames_used
        assert ea.confidence == eb.confidence
        pa, pb = ea.points, eb.points
        assert pa.shape == pb.shape, (ea.element_id, pa.shape, pb.shape)
        if atol == 0.0:
            assert np.array_equal(pa, pb), (ea.element_id, pa, pb)
        else:
            np.testing.assert_allclose(pa, pb, atol=atol, rtol=0)
        assert dict(ea.attributes) == dict(eb.attributes)
