"""MapTR / HDMapNet vector JSON: the evaluate_json.py submission layout, round trips, errors."""

import json

import numpy as np
import pytest
import shapely

from irujax.errors import DataFormatError
from irujax.export import TYPE_NAMES, read_map, read_maptr_json, write_maptr_json
from irujax.types import GridSpec, MapClass, VectorMap
from tests.export.conftest import assert_same_elements, sample_map


def _hdmapnet_style_read(obj, token):
    """What HDMapNet's evaluator takes from a vector submission.

    A LineString of the first pts_num points per vector, grouped by type, confidence 1 if absent.
    """
    out = {}
    for vec in obj["results"][token]:
        if vec["pts_num"] < 2:
            continue
        line = shapely.LineString(vec["pts"][: vec["pts_num"]])
        out.setdefault(vec["type"], []).append((line, vec.get("confidence_level", 1)))
    return out


def test_layout_types_and_patch_frame(tmp_path, vmap):
    p = write_maptr_json(tmp_path / "sub.json", vmap, sample_token="scene-1")
    obj = json.loads(p.read_text())
    meta = obj["meta"]
    assert meta["vector"] is True and meta["use_camera"] and meta["use_lidar"]
    assert meta["use_radar"] is False and meta["use_external"] is False
    assert meta["irujax:frame"] == "virtual_lidar"
    assert meta["irujax:patch_center"] == list(GridSpec().center)
    assert TYPE_NAMES == {"0": "lane_divider", "1": "stop_line", "2": "ped_crossing"}
    read = _hdmapnet_style_read(obj, "scene-1")
    assert sorted(read) == [0, 1, 2] and len(read[0]) == 2
    cx, cy = GridSpec().center
    for e, vec in zip(vmap, obj["results"]["scene-1"], strict=True):
        assert vec["type"] == int(e.cls) - 1
        assert vec["confidence_level"] == e.confidence
        pts = np.asarray(vec["pts"])
        assert vec["pts_num"] == len(pts)
        if e.is_polygon:
            assert np.array_equal(pts[0], pts[-1])  # the closed outline
            np.testing.assert_allclose(pts[:-1] + [cx, cy], e.xy, atol=1e-12)
        else:
            np.testing.assert_allclose(pts + [cx, cy], e.xy, atol=1e-12)
    # The evaluation patch (60 x 60 m around the centre) holds the whole sample map.
    patch = shapely.box(-30, -30, 30, 30)
    assert all(patch.contains(line) for lines in read.values() for line, _ in lines)


def test_round_trip_single_and_multi_sample(tmp_path, vmap):
    p = write_maptr_json(tmp_path / "a.json", vmap)
    assert_same_elements(vmap, read_map(p), atol=1e-12)
    other = VectorMap(vmap.elements[:2])
    q = write_maptr_json(tmp_path / "b.json", {"s0": vmap, "s1": other}, patch_center=(0.0, 0.0))
    maps = read_maptr_json(q)
    assert sorted(maps) == ["s0", "s1"]
    assert_same_elements(vmap, maps["s0"])
    assert_same_elements(other, maps["s1"])
    assert_same_elements(other, read_map(q, sample_token="s1"))
    with pytest.raises(DataFormatError, match="sample_token"):
        read_map(q)


def test_use_flags_follow_sources(tmp_path):
    cam = VectorMap(tuple(e for e in sample_map() if e.source == "camera"))
    obj = json.loads(write_maptr_json(tmp_path / "c.json", cam).read_text())
    assert obj["meta"]["use_camera"] and not obj["meta"]["use_lidar"]


def test_foreign_submission_defaults(tmp_path):
    obj = {
        "meta": {"vector": True},
        "results": {
            "t": [
                {"pts": [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], "pts_num": 2, "type": 0},
                {
                    "pts": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]],
                    "pts_num": 4,
                    "type": 2,
                    "confidence_level": 0.4,
                },
            ]
        },
    }
    p = tmp_path / "f.json"
    p.write_text(json.dumps(obj))
    vm = read_maptr_json(p)["t"]
    assert vm.frame == "bev_patch"
    assert vm.elements[0].xy.shape == (2, 2) and vm.elements[0].confidence == 1.0
    assert vm.elements[1].cls == MapClass.PED_CROSSING and vm.elements[1].xy.shape == (3, 2)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda o: o["results"]["0"][0].update(type=5), "results.0[0].type"),
        (lambda o: o["results"]["0"][1].update(pts_num=9), "results.0[1].pts_num"),
        (lambda o: o["results"]["0"][2]["pts"][1].__setitem__(0, "a"), "results.0[2].pts[1][0]"),
        (
            lambda o: o["results"]["0"][0].update(confidence_level=1.5),
            "results.0[0].confidence_level",
        ),
        (lambda o: o.pop("results"), "results"),
        (lambda o: o["meta"].update({"irujax:patch_center": [1.0]}), "meta.irujax:patch_center"),
    ],
)
def test_malformed_files_name_file_and_field(tmp_path, vmap, mutate, field):
    p = write_maptr_json(tmp_path / "m.json", vmap)
    obj = json.loads(p.read_text())
    mutate(obj)
    p.write_text(json.dumps(obj))
    with pytest.raises(DataFormatError) as ei:
        read_maptr_json(p)
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg and field in msg, msg
