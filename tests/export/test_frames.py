"""Frames said once: GeoJSON files that name their frame otherwise, OSM frame tags, and
``irujax eval`` telling when two maps cannot meet."""

import json

import numpy as np
import pytest

from irujax.cli import main
from irujax.errors import DataFormatError
from irujax.export import read_map, write_geojson, write_lanelet2_osm
from irujax.export import _frames
from tests.export.conftest import ORIGIN, T_world_lidar, assert_same_elements, sample_map


def _local_metres(vm, **top):
    feats = [{"type": "Feature", "properties": {"class": e.cls.name.lower()},
              "geometry": ({"type": "Polygon", "coordinates": [np.vstack([e.xy, e.xy[:1]]).tolist()]}
                           if e.is_polygon else {"type": "LineString",
                                                 "coordinates": e.xy.tolist()})}
             for e in vm]  # fmt: skip
    return {"type": "FeatureCollection", "features": feats, **top}


@pytest.mark.parametrize("top", [{}, {"crs": {"type": "name",
                                              "properties": {"name": "EPSG:32650"}}}])
def test_local_metre_geojson_is_not_taken_as_wgs84(tmp_path, vmap, top, capsys):
    if not top:  # no name at all, and positions no lon/lat can be
        shift = np.eye(4)
        shift[:2, 3] = [2600.0, 1700.0]
        vmap = vmap.transformed(shift, "virtual_lidar")
    p = tmp_path / "m.geojson"
    p.write_text(json.dumps(_local_metres(vmap, **top)))
    with pytest.raises(DataFormatError, match="--pred-frame") as e:
        read_map(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    vm = read_map(p, frame="virtual_lidar")
    assert vm.frame == "virtual_lidar"
    for a, b in zip(vmap, vm, strict=True):
        np.testing.assert_array_equal(a.xy, b.xy)
    with pytest.raises(DataFormatError, match="not 'world'"):
        read_map(write_geojson(tmp_path / "own.geojson", vmap), frame="world")
    # through the command line: refused without the option, scored with it
    assert main(["eval", str(p), str(p)]) == 2
    assert "--pred-frame" in capsys.readouterr().err
    assert main(["eval", str(p), str(p), "--pred-frame", "virtual_lidar",
                 "--gt-frame", "virtual_lidar", "--maptr", "none"]) == 0
    # metres small enough to pass for lon/lat: taken as RFC 7946, and eval says what to do
    small = tmp_path / "s.geojson"
    small.write_text(json.dumps(_local_metres(sample_map())))
    assert main(["eval", str(small), str(small)]) == 2
    err = capsys.readouterr().err
    assert "--pred-frame" in err and "--origin-latlon" in err


def test_foreign_wgs84_geojson_placed_with_the_origin(tmp_path, vmap):
    T = T_world_lidar()
    R = _frames.rotation_en(T)
    doc = _local_metres(vmap)
    for f, e in zip(doc["features"], vmap, strict=True):  # lon/lat as another tool writes it
        ring = np.vstack([e.xy, e.xy[:1]]) if e.is_polygon else e.xy
        en, _ = _frames.to_enu(ring, R)
        ll = _frames.en_to_lonlat(en, *ORIGIN).tolist()
        f["geometry"]["coordinates"] = [ll] if e.is_polygon else ll
    p = tmp_path / "w.geojson"
    p.write_text(json.dumps(doc))
    assert read_map(p).frame == "wgs84"
    back = read_map(p, origin_latlon=ORIGIN, T_world_lidar=T)
    assert back.frame == "virtual_lidar"
    for a, b in zip(vmap, back, strict=True):
        np.testing.assert_allclose(a.xy, b.xy, atol=1e-6)


def test_osm_records_its_frame(tmp_path):
    lanelet2 = pytest.importorskip("lanelet2")  # noqa: F841
    T = T_world_lidar()
    vm = sample_map()
    p = write_lanelet2_osm(tmp_path / "m.osm", vm, origin_latlon=ORIGIN, T_world_lidar=T)
    text = p.read_text()
    assert 'k="irujax:node_frame" v="wgs84"' in text and 'k="irujax:frame"' not in text
    back = read_map(p)  # neither origin nor pose needed
    assert back.frame == "virtual_lidar"
    for a, b in zip(vm, back, strict=True):
        np.testing.assert_allclose(a.xy, b.points[:, :2], atol=1e-3)
    assert read_map(p, origin_latlon=ORIGIN, T_world_lidar=T).counts() == vm.counts()
    with pytest.raises(DataFormatError, match="written with origin"):
        read_map(p, origin_latlon=(ORIGIN[0] + 0.01, ORIGIN[1]))
    with pytest.raises(DataFormatError, match="rotation differs"):
        read_map(p, T_world_lidar=np.eye(4))


def test_eval_osm_with_origin_scores_like_the_sensor_map(tmp_path, capsys):
    """``irujax eval map.osm GT --origin-latlon`` scored 0.008: the pose's yaw was lost."""
    pytest.importorskip("lanelet2")
    vm = sample_map()
    osm = write_lanelet2_osm(tmp_path / "m.osm", vm, origin_latlon=ORIGIN,
                             T_world_lidar=T_world_lidar())  # fmt: skip
    gt = write_geojson(tmp_path / "gt.geojson", vm)
    out = tmp_path / "r.json"
    lat_lon = f"{ORIGIN[0]},{ORIGIN[1]}"
    assert main(["eval", str(osm), str(gt), "--origin-latlon", lat_lon, "--maptr", "none",
                 "--out", str(out)]) == 0  # fmt: skip
    assert json.loads(out.read_text())["mean"]["mIoU"] > 0.9  # 0.15 m pixels; was 0.008
    capsys.readouterr()


def test_eval_warns_when_maps_cannot_meet(tmp_path, capsys):
    vm = sample_map()
    far = vm.transformed(np.array([[1, 0, 0, 900.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
                         "virtual_lidar")  # fmt: skip
    a = write_geojson(tmp_path / "a.geojson", far)
    b = write_geojson(tmp_path / "b.geojson", vm)
    assert main(["eval", str(a), str(b), "--maptr", "none"]) == 0
    out = capsys.readouterr().out
    assert "PRED lies wholly outside the patch" in out
    assert "do not overlap at all" in out and "different frames" in out
    assert main(["eval", str(b), str(b), "--maptr", "none"]) == 0
    assert "overlap" not in capsys.readouterr().out
