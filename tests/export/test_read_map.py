"""read_map: content sniffing over GeoJSON, MapTR JSON, V2X-Seq JSON and Lanelet2 OSM."""

import json

import numpy as np
import pytest

from irujax import geometry
from irujax.errors import DataFormatError, MissingDataError
from irujax.export import (
    read_map,
    sniff_format,
    write_geojson,
    write_lanelet2_osm,
    write_maptr_json,
)
from tests.export.conftest import ORIGIN, T_world_lidar, assert_same_elements


def test_sniffs_by_content_not_name(tmp_path, vmap):
    a = write_geojson(tmp_path / "a.json", vmap)
    b = write_maptr_json(tmp_path / "b.geojson", vmap, classes="irujax", num_points=None)
    c = write_lanelet2_osm(tmp_path / "c.txt", vmap, origin_latlon=ORIGIN)
    assert [sniff_format(p) for p in (a, b, c)] == ["geojson", "maptr", "lanelet2_osm"]
    assert_same_elements(vmap, read_map(a))
    assert_same_elements(vmap, read_map(b), atol=1e-12)


def test_v2x_maps_go_through_the_io_reader(tmp_path, vmap):
    from irujax.io import read_v2x_map, write_v2x_map

    T = T_world_lidar()
    world = vmap.transformed(geometry.rigidify(T), "world")
    p = write_v2x_map(tmp_path / "yizhuang06.json", world)
    assert sniff_format(p) == "v2x"
    w = read_map(p)
    assert w.frame == "world"
    ref_w = read_v2x_map(p)
    for a, b in zip(w, ref_w, strict=True):
        assert np.array_equal(a.points, b.points) and a.cls == b.cls
    s = read_map(p, T_world_lidar=T)
    assert s.frame == "virtual_lidar"
    for a, b in zip(s, read_v2x_map(p, T_world_lidar=T), strict=True):
        assert np.array_equal(a.points, b.points)
    # The world-frame V2X map and our world-frame GeoJSON agree on where things are.
    g = read_map(write_geojson(tmp_path / "w.geojson", vmap, T_world_lidar=T), T_world_lidar=T)
    for a, b in zip(
        sorted(s, key=lambda e: e.element_id), sorted(g, key=lambda e: e.element_id), strict=True
    ):
        np.testing.assert_allclose(a.xy, b.xy, atol=2e-6)


@pytest.mark.parametrize(
    "content, needle",
    [
        ('{"hello": 1}', "not a map"),
        ("[1, 2, 3]", "JSON list"),
        ("{not json", "invalid JSON"),
        ("<html></html>", "XML but not OSM"),
    ],
)
def test_unknown_or_malformed_files(tmp_path, content, needle):
    p = tmp_path / "x.json"
    p.write_text(content)
    with pytest.raises(DataFormatError) as ei:
        read_map(p)
    assert needle in str(ei.value) and str(p) in str(ei.value) and "\n" not in str(ei.value)


def test_missing_file_and_osm_without_origin(tmp_path, vmap):
    with pytest.raises(MissingDataError):
        read_map(tmp_path / "none.json")
    c = write_lanelet2_osm(tmp_path / "c.osm", vmap, origin_latlon=ORIGIN)
    assert read_map(c).counts() == vmap.counts()  # the file records its origin
    untagged = tmp_path / "u.osm"  # as other tools write it: no irujax frame tags
    untagged.write_text("\n".join(ln for ln in c.read_text().splitlines()
                                  if "irujax:origin_latlon" not in ln))  # fmt: skip
    with pytest.raises(DataFormatError, match="origin_latlon"):
        read_map(untagged)
    bad = tmp_path / "g.geojson"
    bad.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature"}]}))
    with pytest.raises(DataFormatError, match=r"features\[0\]"):
        read_map(bad)
