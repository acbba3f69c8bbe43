"""GeoJSON export: local metres (exact round trip) and strict RFC 7946 lon/lat (<= 1 mm)."""

import json
import math

import numpy as np
import pyproj
import pytest
import shapely

from irujax import geometry
from irujax.errors import DataFormatError, MissingDataError
from irujax.export import read_geojson, read_map, write_geojson
from irujax.types import MapClass, MapElement, VectorMap
from tests.export.conftest import ORIGIN, T_world_lidar, assert_same_elements, sample_map


def test_local_metres_round_trip_is_exact(tmp_path, vmap):
    p = write_geojson(tmp_path / "m.geojson", vmap)
    obj = json.loads(p.read_text())
    assert obj["type"] == "FeatureCollection"
    assert (
        obj["irujax:frame"] == "virtual_lidar"
        and "crs" in obj
        and "not RFC 7946" in obj["irujax:note"]
    )
    back = read_geojson(p)
    assert back.frame == "virtual_lidar"
    assert_same_elements(vmap, back)
    assert dict(back.meta) == dict(vmap.meta)


def test_file_is_readable_by_shapely_as_the_same_geometry(tmp_path, vmap):
    p = write_geojson(tmp_path / "m.geojson", vmap)
    obj = json.loads(p.read_text())
    for e, feat in zip(vmap, obj["features"], strict=True):
        g = shapely.from_geojson(json.dumps(feat["geometry"]))
        props = feat["properties"]
        assert props["class"] == e.cls.name.lower() and props["class_id"] == int(e.cls)
        assert props["confidence"] == e.confidence and props["source"] == e.source
        assert props["frames_used"] == e.frames_used and props["element_id"] == e.element_id
        assert props["style"] == e.attributes.get("style")
        if e.is_polygon:
            ring = feat["geometry"]["coordinates"][0]
            assert ring[0] == ring[-1]  # closed, as RFC 7946 requires
            assert g.exterior.is_ccw  # right-hand rule
            assert g.equals(shapely.Polygon(e.xy))
        else:
            assert g.equals(shapely.LineString(e.xy))


def test_lonlat_is_strict_rfc7946_and_round_trips(tmp_path, vmap):
    p = write_geojson(tmp_path / "m.geojson", vmap, origin_latlon=ORIGIN)
    obj = json.loads(p.read_text())
    assert obj["irujax:frame"] == "wgs84" and "crs" not in obj
    assert obj["irujax:origin_latlon"] == list(ORIGIN)
    assert "x taken as east" in obj["irujax:axes"]
    for feat in obj["features"]:
        coords = feat["geometry"]["coordinates"]
        coords = coords[0] if feat["geometry"]["type"] == "Polygon" else coords
        for lon, lat in coords:
            assert abs(lon - ORIGIN[1]) < 0.01 and abs(lat - ORIGIN[0]) < 0.01
    back = read_geojson(p)
    assert back.frame == "virtual_lidar"
    assert_same_elements(vmap, back, atol=1e-3)
    err = max(float(np.abs(a.points - b.points).max()) for a, b in zip(vmap, back, strict=True))
    assert err < 1e-6


def test_lonlat_positions_match_geodesics(tmp_path):
    # Independent check of placement: distance and bearing from the origin on the WGS84
    # ellipsoid (pyproj.Geod) equal the local east/north vector (azimuthal equidistant).
    T = T_world_lidar()
    pts = np.array([[30.0, 0.0], [40.0, 12.0], [55.0, -20.0]])
    vm = VectorMap((MapElement(MapClass.LANE_DIVIDER, pts),))
    for T_ in (None, T):
        p = write_geojson(tmp_path / "g.geojson", vm, origin_latlon=ORIGIN, T_world_lidar=T_)
        coords = np.array(json.loads(p.read_text())["features"][0]["geometry"]["coordinates"])
        R = np.eye(3) if T_ is None else geometry.orthonormalize(T_[:3, :3])
        en = (np.c_[pts, np.zeros(3)] @ R.T)[:, :2]
        geod = pyproj.Geod(ellps="WGS84")
        az, _, dist = geod.inv(
            np.full(3, ORIGIN[1]), np.full(3, ORIGIN[0]), coords[:, 0], coords[:, 1]
        )
        np.testing.assert_allclose(dist, np.linalg.norm(en, axis=1), atol=1e-6)
        want_az = np.degrees(np.arctan2(en[:, 0], en[:, 1]))
        np.testing.assert_allclose((np.asarray(az) - want_az + 180) % 360 - 180, 0.0, atol=1e-7)


def test_rotation_from_T_world_lidar_and_3d_heights(tmp_path):
    T = T_world_lidar()
    vm = sample_map(with_3d=True)
    p = write_geojson(tmp_path / "m.geojson", vm, origin_latlon=ORIGIN, T_world_lidar=T)
    obj = json.loads(p.read_text())
    assert "rotated" in obj["irujax:axes"]
    f3 = obj["features"][-1]
    assert len(f3["geometry"]["coordinates"][0]) == 2  # strict: 2-D positions
    assert len(f3["properties"]["irujax:up_m"]) == 2
    back = read_geojson(p)
    assert_same_elements(vm, back, atol=1e-6)


def test_world_frame_metres_with_T_and_back(tmp_path, vmap):
    T = T_world_lidar()
    p = write_geojson(tmp_path / "w.geojson", vmap, T_world_lidar=T)
    w = read_geojson(p)
    assert w.frame == "world"
    want = vmap.transformed(geometry.rigidify(T), "world")
    assert_same_elements(want, w)
    s = read_map(p, T_world_lidar=T)
    assert s.frame == "virtual_lidar"
    assert_same_elements(vmap, s, atol=1e-9)


def test_clockwise_rings_are_reoriented(tmp_path):
    ring = np.array([[0.0, 0.0], [0.0, 4.0], [3.0, 4.0], [3.0, 0.0]])  # clockwise
    vm = VectorMap((MapElement(MapClass.PED_CROSSING, ring),))
    back = read_geojson(write_geojson(tmp_path / "c.geojson", vm))
    got = back.elements[0].xy
    assert shapely.Polygon(got).exterior.is_ccw
    assert shapely.Polygon(got).equals(shapely.Polygon(ring))


def test_foreign_rfc7946_file(tmp_path):
    obj = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"class": "stop_line"},
                "geometry": {
                    "type": "LineString",
                    "coordinates": [[116.49, 39.79], [116.4901, 39.79]],
                },
            },
            {
                "type": "Feature",
                "properties": {"class_id": 1},
                "geometry": {
                    "type": "MultiLineString",
                    "coordinates": [
                        [[116.49, 39.79], [116.491, 39.79]],
                        [[116.492, 39.79], [116.493, 39.79]],
                    ],
                },
            },
        ],
    }
    p = tmp_path / "f.geojson"
    p.write_text(json.dumps(obj))
    vm = read_geojson(p)
    assert vm.frame == "wgs84" and vm.counts() == {
        "lane_divider": 2,
        "stop_line": 1,
        "ped_crossing": 0,
    }
    assert vm.elements[0].confidence == 1.0 and vm.elements[0].source == "ground_truth"


@pytest.mark.parametrize(
    "mutate, field",
    [
        (
            lambda o: (
                o["features"][1]["properties"].pop("class"),
                o["features"][1]["properties"].pop("class_id"),
            ),
            "features[1].properties.class",
        ),
        (
            lambda o: o["features"][3]["geometry"]["coordinates"][0].pop(),
            "features[3].geometry.coordinates[0]",
        ),
        (lambda o: o["features"][0]["geometry"].update(type="Point"), "features[0].geometry.type"),
        (
            lambda o: o["features"][2]["geometry"]["coordinates"][0].append("x"),
            "features[2].geometry.coordinates[0]",
        ),
        (
            lambda o: o["features"][0]["properties"].update(source="radar"),
            "features[0].properties.source",
        ),
        (
            lambda o: o["features"][3]["geometry"].update(type="LineString"),
            "features[3].geometry.type",
        ),
        (lambda o: o.update(features={}), "features"),
    ],
)
def test_malformed_files_name_file_and_field(tmp_path, vmap, mutate, field):
    p = write_geojson(tmp_path / "m.geojson", vmap)
    obj = json.loads(p.read_text())
    mutate(obj)
    p.write_text(json.dumps(obj))
    with pytest.raises(DataFormatError) as ei:
        read_geojson(p)
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg and field in msg, msg


def test_bad_json_and_missing_file(tmp_path):
    p = tmp_path / "bad.geojson"
    p.write_text('{"type": "FeatureCollection", "features": [')
    with pytest.raises(DataFormatError, match="invalid JSON"):
        read_geojson(p)
    with pytest.raises(MissingDataError):
        read_geojson(tmp_path / "nope.geojson")


def test_writes_are_atomic(tmp_path, vmap):
    p = write_geojson(tmp_path / "m.geojson", vmap)
    before = p.read_bytes()
    bad = VectorMap(
        (MapElement(MapClass.STOP_LINE, [[0.0, 0.0], [1.0, 0.0]], attributes={"x": {1, 2}}),)
    )
    with pytest.raises(TypeError):
        write_geojson(p, bad)
    assert p.read_bytes() == before
    assert [q.name for q in tmp_path.iterdir()] == ["m.geojson"]  # no temporary left behind
    with pytest.raises(ValueError, match="origin_latlon"):
        write_geojson(tmp_path / "x.geojson", vmap, origin_latlon=(95.0, 0.0))
    assert not (tmp_path / "x.geojson").exists()
    assert math.isfinite(json.loads(before)["features"][0]["properties"]["confidence"])
