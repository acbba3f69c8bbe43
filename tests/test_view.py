"""``irujax view``: the HTML page's content, without a browser (``test_view_browser`` opens it).

A map directory is written by hand (GeoJSON, summary, config, the two pictures) from a seeded
random map; the page must embed exactly the GeoJSON's elements with the properties and
geometry it carries (lengths and areas against shapely), load nothing from outside, and
carry the changes of ``irujax.changes.diff_maps`` against a reference map.
"""

import io
import json
import re

import numpy as np
import pytest
import shapely
from PIL import Image

from irujax import atomic, changes, view
from irujax.cli import main
from irujax.export import write_geojson
from irujax.types import CLASS_COLORS_RGB, CLASS_NAMES, MAP_CLASSES, GridSpec, MapElement, VectorMap
from tests.test_diff import edited, intersection

GRID = GridSpec(x_min=10.0, y_min=-30.0, cell=0.5, nx=120, ny=120)


def random_map(rng, n: int = 40) -> VectorMap:
    """Seeded random dividers, stop lines and crossings inside the grid."""
    els = []
    for k in range(n):
        cls = MAP_CLASSES[k % 3]
        c = rng.uniform([15.0, -25.0], [65.0, 25.0])
        if cls == MAP_CLASSES[2]:
            w, h = rng.uniform(2.0, 8.0, 2)
            pts = c + np.array([[0, 0], [w, 0], [w, h], [0, h]]) + rng.normal(0, 0.2, (4, 2))
        else:
            pts = c + np.cumsum(rng.normal(0.0, 2.0, (int(rng.integers(2, 7)), 2)), axis=0)
        els.append(MapElement(cls, pts, confidence=float(rng.uniform(0.3, 1.0)),
                              source=str(rng.choice(["camera", "lidar", "fusion"])),
                              frames_used=int(rng.integers(1, 50)), element_id=f"e{k}",
                              attributes={"style": "dashed"} if k % 5 == 0 else {}))  # fmt: skip
    return VectorMap(els)


def write_map_dir(path, vmap: VectorMap, *, origin=None, rng=None):
    """A map directory as ``irujax map`` writes it (what the view reads)."""
    path.mkdir(parents=True, exist_ok=True)
    write_geojson(path / "map.geojson", vmap, origin_latlon=origin)
    atomic.write_json(path / "config.json", {"grid": {"x_min": GRID.x_min, "y_min": GRID.y_min,
                                                      "cell": GRID.cell, "nx": GRID.nx,
                                                      "ny": GRID.ny}})  # fmt: skip
    atomic.write_json(path / "summary.json", {
        "intersection": "testville", "sequence_id": "0042", "modality": "fusion",
        "elements": vmap.counts(), "frames": {"records": 9, "used": 7},
        "evaluation": {"mIoU": 0.5, "mAP": 0.25, "IoU": {"lane_divider": 0.5}},
        "notes": ["a note"],
    })  # fmt: skip
    rng = rng if rng is not None else np.random.default_rng(1)
    intensity = rng.uniform(0.0, 1.0, GRID.shape)
    view.write_bev_intensity(path / view.BEV_INTENSITY_PNG, intensity)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 255, (18, 32, 3), dtype=np.uint8)).save(buf, format="PNG")
    (path / "camera.png").write_bytes(buf.getvalue())
    return intensity


def embedded(html_text: str) -> dict:
    """The JSON the page embeds (parsed as the browser's ``JSON.parse`` would)."""
    m = re.search(r'<script type="application/json" id="irujax-data">(.*?)</script>', html_text,
                  flags=re.S)  # fmt: skip
    assert m is not None
    return json.loads(m.group(1))


@pytest.fixture
def map_dir(tmp_path, rng):
    vmap = random_map(rng)
    write_map_dir(tmp_path / "map", vmap, rng=rng)
    return tmp_path / "map", vmap


def test_page_embeds_every_feature_with_its_properties(map_dir):
    path, vmap = map_dir
    gj = json.loads((path / "map.geojson").read_text())
    data = embedded(view.build_view(path))
    assert data["format"] == view.FORMAT
    assert data["map"]["features"] == len(gj["features"]) == len(data["elements"]) == len(vmap)
    for rec, feat in zip(data["elements"], gj["features"], strict=True):
        p = feat["properties"]
        assert rec["id"] == p["element_id"] and CLASS_NAMES[rec["cls"]] == p["class"]
        assert rec["conf"] == pytest.approx(p["confidence"], abs=1e-4)
        assert rec["frames"] == p["frames_used"] and rec["src"] == p["source"]
        assert rec["style"] == p["style"]
        g = shapely.geometry.shape(feat["geometry"])
        xy = np.asarray(rec["pts"]).reshape(-1, 2)
        if rec["poly"]:  # the ring without its closing vertex, any orientation
            ring = np.asarray(g.exterior.coords)[:-1]
            assert np.allclose(xy, ring, atol=5e-4)
            assert rec["area_m2"] == pytest.approx(g.area, abs=2e-3)
            assert rec["perimeter_m"] == pytest.approx(g.length, abs=2e-3)
        else:
            assert np.allclose(xy, np.asarray(g.coords), atol=5e-4)
            assert rec["length_m"] == pytest.approx(g.length, abs=2e-3)
    assert data["map"]["counts"] == vmap.counts()


def test_page_loads_nothing_from_outside(map_dir):
    path, _ = map_dir
    text = view.build_view(path)
    # the only URL is the SVG namespace the script creates elements in; it is never fetched
    urls = set(re.findall(r"[a-z][a-z0-9+.-]*://[^\s\"'<>)]*", text, flags=re.I))
    assert urls == {"http://www.w3.org/2000/svg"}
    assert not re.search(r"<(link|iframe|object|embed)\b", text, flags=re.I)
    assert not re.search(r"<script[^>]*\ssrc=", text, flags=re.I)
    assert not re.search(r"@import|url\(", text, flags=re.I)
    # the pictures are inline PNGs, byte for byte the directory's
    data = embedded(text)
    for key, name in (("bev", view.BEV_INTENSITY_PNG), ("camera", "camera.png")):
        assert data["images"][key] == view._data_url((path / name).read_bytes())
    # and the page forbids any other source (Content-Security-Policy)
    assert "default-src 'none'" in text


def test_classes_colours_rings_and_summary(map_dir):
    path, vmap = map_dir
    data = embedded(view.build_view(path))
    assert [c["name"] for c in data["classes"]] == [CLASS_NAMES[c] for c in MAP_CLASSES]
    for c in data["classes"]:
        r, g, b = CLASS_COLORS_RGB[c["id"]]
        assert c["color"] == f"#{r:02x}{g:02x}{b:02x}"
    assert {e["cls"] for e in data["elements"]} == {int(c) for c in MAP_CLASSES}
    assert data["rings_m"] == [15.0, 25.0, 35.0, 45.0, 55.0, 65.0]
    assert data["grid"] == {"x_min": 10.0, "y_min": -30.0, "cell": 0.5, "nx": 120, "ny": 120}
    s = data["summary"]
    assert (s["intersection"], s["sequence_id"], s["frames"]["used"]) == ("testville", "0042", 7)
    assert s["evaluation"]["mIoU"] == 0.5 and s["notes"] == ["a note"]
    assert data["notes"] == []


def test_bev_intensity_picture_is_laid_out_as_bev_png(rng):
    """Row 0 is the far edge (x_max), column 0 the left edge (y_max), 8-bit grey."""
    img = rng.uniform(0.0, 1.0, (7, 5))
    img[2, 3] = np.nan
    px = np.asarray(Image.open(io.BytesIO(view.bev_intensity_png(img))))
    assert px.shape == (7, 5) and px.dtype == np.uint8
    ref = np.where(np.isnan(img), 0.0, img)
    for i in range(7):
        for j in range(5):
            assert px[6 - i, 4 - j] == round(ref[i, j] * 255.0)


def test_lonlat_geojson_is_shown_in_the_sensor_frame(tmp_path, rng):
    vmap = random_map(rng, n=9)
    write_map_dir(tmp_path / "m", vmap, origin=(39.79, 116.49))
    assert json.loads((tmp_path / "m" / "map.geojson").read_text())["irujax:frame"] == "wgs84"
    data = embedded(view.build_view(tmp_path / "m"))
    assert data["map"]["frame"] == "virtual_lidar" and data["map"]["geojson_frame"] == "wgs84"
    for rec, e in zip(data["elements"], vmap.elements, strict=True):
        xy = np.asarray(rec["pts"]).reshape(-1, 2)
        # through lon/lat within a millimetre; rings are written counter-clockwise
        assert np.allclose(xy, e.xy, atol=1e-3) or (
            e.is_polygon and np.allclose(xy, e.xy[::-1], atol=1e-3))


def test_reference_layer_carries_the_diff(tmp_path):
    """The page's changes are ``diff_maps(reference, map)`` (the hand-edited intersection of
    test_diff: 2 moved, 1 removed, 1 added, 2 repainted)."""
    old, new = intersection(), edited()
    write_map_dir(tmp_path / "m", new)
    data = embedded(view.build_view(tmp_path / "m", [view.Reference("old", old, "old.geojson")]))
    (ref,) = data["references"]
    d = changes.diff_maps(old, new, params=view._diff_params(GRID))
    assert [(c["kind"], c["ref"], c["map"]) for c in ref["changes"]] == [
        (c.kind, c.old_index, c.new_index) for c in d.changes]
    # no coverage.npz in the directory: both maps count as having observed everywhere
    assert ref["counts"] == {"added": 1, "removed": 1, "moved": 2, "changed_class": 2,
                             "unobserved": 0}
    assert all(c["confident"] == (c.get("confidence", 0) >= 0.8) for c in ref["changes"])
    assert ref["unchanged"] == 8 and len(ref["elements"]) == len(old)
    moved = {new.elements[c["map"]].element_id: c["d_m"] for c in ref["changes"]
             if c["kind"] == "moved"}  # fmt: skip
    assert moved["d2"] == pytest.approx(1.0, abs=0.15)
    assert ref["labels"]["title"] == "older map" and ref["name"] == "old.geojson"


def test_element_ids_cannot_break_out_of_the_data_script(tmp_path):
    nasty = "</script><script>alert(1)</script><!--"
    vmap = VectorMap([MapElement("stop_line", [[20.0, 0.0], [20.0, 3.0]], element_id=nasty,
                                 source="lidar")])  # fmt: skip
    write_map_dir(tmp_path / "m", vmap)
    text = view.build_view(tmp_path / "m")
    assert nasty not in text and text.count("</script>") == 2
    assert embedded(text)["elements"][0]["id"] == nasty


def test_cli_writes_the_page_and_refuses_to_overwrite(map_dir, capsys):
    path, vmap = map_dir
    out = path.parent / "view.html"
    assert main(["view", str(path), "--html", str(out), "-q"]) == 0
    assert len(embedded(out.read_text())["elements"]) == len(vmap)
    before = out.read_bytes()
    for argv, field in (([str(path), "--html", str(out)], "--force"),  # exists
                        ([str(path), "--html", str(path / "map.geojson"), "--force"], "--html"),
                        ([str(path), "--html", str(path)], "--html")):  # fmt: skip
        assert main(["view", *argv]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and field in err, err
    assert out.read_bytes() == before
    assert json.loads((path / "map.geojson").read_text())["type"] == "FeatureCollection"


def test_cli_bad_inputs_give_one_line_errors(map_dir, tmp_path, capsys):
    path, _ = map_dir
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "map.geojson").write_text('{"type": "FeatureCollection", "features": [{"type": '
                                     '"Feature", "properties": {}, "geometry": null}]}')
    cases = [([str(tmp_path / "nowhere")], "OUT"),
             ([str(tmp_path)], "map.geojson"),  # a folder that is no map directory
             ([str(bad)], "features[0].properties.class"),
             ([str(path), "--gt", str(tmp_path / "no.geojson")], "no.geojson")]  # fmt: skip
    for k, (argv, needle) in enumerate(cases):
        out = tmp_path / f"v{k}.html"
        assert main(["view", *argv, "--html", str(out)]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and needle in err, err
        assert not out.exists()
