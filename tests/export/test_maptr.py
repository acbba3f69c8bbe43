"""MapTR vector JSON: MapTR's results / GTs layout, class maps, resampling, clipping, scoring.

``_maptr_scores`` re-implements the scoring of MapTR's evaluation (``format_res_gt_by_classes``,
``custom_tpfp_gen``, ``eval_map``; nuScenes configs with ``eval_use_same_gt_sample_num_flag``)
from its behaviour as documented there, independently of ``irujax.metrics.maptr``, and reads the files
the way MapTR does (lists paired by position, ``type`` as the class index).
"""

import json

import numpy as np
import pytest
import shapely

from irujax.cli import main
from irujax.errors import DataFormatError
from irujax.export import (
    MAPTR_CLASSES,
    read_map,
    read_maptr_json,
    write_maptr_gts,
    write_maptr_json,
)
from irujax.types import GridSpec, MapClass, MapElement, VectorMap
from tests.export.conftest import assert_same_elements, sample_map

CENTER = np.array(GridSpec().center)


def _arc_positions(line: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance along ``line`` of each point (which must lie on it)."""
    ls = shapely.LineString(line)
    assert max(ls.distance(shapely.Point(p)) for p in pts) < 1e-9
    return np.array([ls.project(shapely.Point(p)) for p in pts])


def test_results_layout_exactly_maptr(tmp_path, vmap):
    p = write_maptr_json(tmp_path / "sub.json", vmap, sample_token="scene-1")
    obj = json.loads(p.read_text())
    assert set(obj) == {"meta", "results"}
    meta = obj["meta"]
    assert meta["use_camera"] and meta["use_lidar"] and meta["use_radar"] is False
    assert meta["irujax:map_classes"] == list(MAPTR_CLASSES) == ["divider", "ped_crossing",
                                                                  "boundary"]
    assert meta["irujax:dropped"] == {"stop_line": 1}
    assert meta["irujax:pc_range_xy"] == [-30.0, -30.0, 30.0, 30.0]
    assert isinstance(obj["results"], list) and len(obj["results"]) == 1
    sample = obj["results"][0]
    assert set(sample) == {"sample_token", "vectors"} and sample["sample_token"] == "scene-1"
    kept = [e for e in vmap if e.cls != MapClass.STOP_LINE]
    assert len(sample["vectors"]) == len(kept)
    for e, vec in zip(kept, sample["vectors"], strict=True):
        assert {"pts", "pts_num", "cls_name", "type", "confidence_level"} <= set(vec)
        assert vec["cls_name"] == MAPTR_CLASSES[vec["type"]]
        assert vec["cls_name"] == ("ped_crossing" if e.is_polygon else "divider")
        assert vec["confidence_level"] == e.confidence
        pts = np.asarray(vec["pts"]) + CENTER
        assert pts.shape == (20, 2) and vec["pts_num"] == 20
        line = np.vstack([e.xy, e.xy[:1]]) if e.is_polygon else e.xy
        s = _arc_positions(line, pts)  # on the element, evenly spaced, ends included
        length = shapely.LineString(line).length
        if e.is_polygon:  # a closed ring: its last point is its first
            assert vec["pts"][0] == vec["pts"][-1]
            s[-1] = length
        np.testing.assert_allclose(s, np.linspace(0, length, 20), atol=1e-9)
    # MapTR stacks the predictions of a class into one array: this must not fail
    np.stack([np.asarray(v["pts"]) for v in sample["vectors"]])


def test_irujax_classes_keep_stop_lines_as_fourth(tmp_path, vmap):
    obj = json.loads(write_maptr_json(tmp_path / "s.json", vmap, classes="irujax",
                                      num_points=7).read_text())  # fmt: skip
    assert obj["meta"]["irujax:map_classes"][3] == "stop_line"
    vecs = obj["results"][0]["vectors"]
    assert [(v["cls_name"], v["type"]) for v in vecs] == [
        ("divider", 0), ("divider", 0), ("stop_line", 3), ("ped_crossing", 1)
    ]
    assert all(v["pts_num"] == len(v["pts"]) == 7 for v in vecs)
    back = read_maptr_json(tmp_path / "s.json")["0"]
    assert back.counts() == vmap.counts()


def test_clipped_to_the_patch_like_maptr_gt(tmp_path):
    rng = np.random.default_rng(3)
    els = []
    for k in range(12):
        a, b = rng.uniform([-10, -45], [90, 45], size=(2, 2))
        els.append(MapElement(MapClass.LANE_DIVIDER, [a, (a + b) / 2 + rng.normal(0, 3, 2), b],
                              element_id=f"d{k}"))  # fmt: skip
    c = rng.uniform([0, -40], [80, 40])
    els.append(MapElement(MapClass.PED_CROSSING, c + [[-6, -3], [6, -3], [6, 3], [-6, 3]]))
    els.append(MapElement(MapClass.PED_CROSSING, [[60, 20], [80, 20], [80, 25], [60, 25]]))
    vm = VectorMap(tuple(els))
    obj = json.loads(write_maptr_gts(tmp_path / "g.json", vm).read_text())
    assert set(obj) == {"GTs", "meta"}
    vecs = obj["GTs"][0]["vectors"]
    assert all("confidence_level" not in v for v in vecs)
    box = shapely.box(-30, -30, 30, 30)
    for kind, geom in (("divider", lambda e: shapely.LineString(e.xy - CENTER)),
                       ("ped_crossing", lambda e: shapely.Polygon(e.xy - CENTER))):  # fmt: skip
        want = sum(shapely.intersection(geom(e), box).length for e in vm
                   if (e.cls == MapClass.PED_CROSSING) == (kind == "ped_crossing"))  # fmt: skip
        got = [shapely.LineString(v["pts"]) for v in vecs if v["cls_name"] == kind]
        assert sum(g.length for g in got) == pytest.approx(want, rel=1e-9)
        assert all(box.buffer(1e-9).contains(g) for g in got)
        if kind == "ped_crossing":  # polygon ∩ patch: closed rings (MapTR's GT convention)
            assert all(v["pts"][0] == v["pts"][-1] for v in vecs if v["cls_name"] == kind)


def test_round_trip_single_and_multi_sample(tmp_path, vmap):
    p = write_maptr_json(tmp_path / "a.json", vmap, classes="irujax", num_points=None)
    assert_same_elements(vmap, read_map(p), atol=1e-12)
    g = read_map(write_maptr_gts(tmp_path / "g.json", vmap, classes="irujax"))
    assert all(e.confidence == 1.0 for e in g)  # MapTR GTs carry no confidence
    for a, b in zip(vmap, g, strict=True):
        np.testing.assert_allclose(a.xy, b.xy, atol=1e-12)
    other = VectorMap(vmap.elements[:2])
    q = write_maptr_json(tmp_path / "b.json", {"s1": other, "s0": vmap}, num_points=None,
                         classes="irujax", patch_center=(0.0, 0.0), patch_size=(200, 200))
    maps = read_maptr_json(q)
    assert list(maps) == ["s1", "s0"]  # file order: MapTR pairs results and GTs by position
    assert_same_elements(vmap, maps["s0"])
    assert_same_elements(other, read_map(q, sample_token="s1"))
    with pytest.raises(DataFormatError, match="sample_token"):
        read_map(q)


def test_maptr_own_files_and_hdmapnet_layout(tmp_path):
    """Files as MapTR and HDMapNet write them: no irujax members, their class numbering."""
    maptr = {"meta": {"use_camera": True}, "results": [{"sample_token": "a", "vectors": [
        {"pts": [[0.0, 0.0], [1.0, 0.0]], "pts_num": 2, "cls_name": "divider", "type": 0,
         "confidence_level": 0.5},
        {"pts": [[0, 0], [2, 0], [2, 2], [0, 0]], "pts_num": 4, "type": 1,
         "confidence_level": 0.4},
        {"pts": [[0.0, 5.0], [9.0, 5.0]], "pts_num": 2, "cls_name": "boundary", "type": 2,
         "confidence_level": 0.9}]}]}  # fmt: skip
    (tmp_path / "m.json").write_text(json.dumps(maptr))
    vm = read_maptr_json(tmp_path / "m.json")["a"]
    assert vm.frame == "bev_patch"
    assert [e.cls for e in vm] == [MapClass.LANE_DIVIDER, MapClass.PED_CROSSING]
    assert vm.elements[1].xy.shape == (3, 2)
    assert any("1 boundary instance(s) skipped" in n for n in vm.meta["warnings"])
    gts = {"GTs": [{"sample_token": "a", "vectors": [
        {"pts": [[0.0, 0.0], [1.0, 0.0], [3.0, 1.0]], "pts_num": 3, "cls_name": "divider",
         "type": 0}]}]}  # fmt: skip
    (tmp_path / "g.json").write_text(json.dumps(gts))
    g = read_map(tmp_path / "g.json")
    assert g.elements[0].source == "ground_truth" and g.elements[0].confidence == 1.0
    hdmapnet = {"meta": {"vector": True}, "results": {"t": [
        {"pts": [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], "pts_num": 2, "type": 0},
        {"pts": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]], "pts_num": 4, "type": 1}]}}
    (tmp_path / "h.json").write_text(json.dumps(hdmapnet))
    h = read_maptr_json(tmp_path / "h.json")["t"]
    assert h.elements[0].xy.shape == (2, 2) and h.elements[1].cls == MapClass.PED_CROSSING


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda o: o["results"][0]["vectors"][0].update(type=5, cls_name=None),
         "results[0].vectors[0].type"),
        (lambda o: o["results"][0]["vectors"][0].update(cls_name="kerb"),
         "results[0].vectors[0].cls_name"),
        (lambda o: o["results"][0]["vectors"][1].update(pts_num=99),
         "results[0].vectors[1].pts_num"),
        (lambda o: o["results"][0]["vectors"][2]["pts"][1].__setitem__(0, "a"),
         "results[0].vectors[2].pts[1][0]"),
        (lambda o: o["results"][0]["vectors"][0].update(confidence_level=1.5),
         "results[0].vectors[0].confidence_level"),
        (lambda o: o["results"][0].pop("sample_token"), "results[0].sample_token"),
        (lambda o: o["results"].append(dict(o["results"][0])), "results"),
        (lambda o: o.pop("results"), "results"),
        (lambda o: o["meta"].update({"irujax:patch_center": [1.0]}), "meta.irujax:patch_center"),
        (lambda o: o["meta"].update({"irujax:map_classes": ["x"]}), "meta.irujax:map_classes"),
    ],
)
def test_malformed_files_name_file_and_field(tmp_path, vmap, mutate, field):
    p = write_maptr_json(tmp_path / "m.json", vmap, classes="irujax")
    obj = json.loads(p.read_text())
    mutate(obj)
    p.write_text(json.dumps(obj))
    with pytest.raises(DataFormatError) as ei:
        read_maptr_json(p)
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg and field in msg, msg


# ------------------------------------------------------------------ MapTR's scoring, re-done


def _even(pts, num=100):
    line = shapely.LineString(pts)
    return np.array([line.interpolate(d).coords[0] for d in np.linspace(0, line.length, num)])


def _maptr_scores(results_path, gts_path, class_names, thresholds=(0.5, 1.0, 1.5)):
    """AP per (threshold, class) as MapTR's evaluation computes it on these two files."""
    preds = json.loads(results_path.read_text())["results"]
    gts = json.loads(gts_path.read_text())["GTs"]
    assert len(preds) == len(gts)  # MapTR pairs the two lists by position
    out = {}
    for c, name in enumerate(class_names):
        per_sample = []
        for pr, gt in zip(preds, gts, strict=True):
            pv = [v for v in pr["vectors"] if v["type"] == c and len(v["pts"]) >= 2]
            P = np.stack([_even(v["pts"]) for v in pv]) if pv else np.zeros((0, 100, 2))
            G = [_even(v["pts"]) for v in gt["vectors"] if v["type"] == c]
            score = np.full((len(P), len(G)), -100.0)
            for i, p in enumerate(P):
                for j, g in enumerate(G):
                    flat = dict(cap_style="flat", join_style="mitre")
                    if shapely.LineString(p).buffer(2.0, **flat).intersects(
                            shapely.LineString(g).buffer(2.0, **flat)):
                        d = np.linalg.norm(p[:, None] - g[None], axis=-1)
                        score[i, j] = -(d.min(0).mean() + d.min(1).mean()) / 2
            conf = np.array([v["confidence_level"] for v in pv])
            per_sample.append((conf, score, len(G)))
        num_gts = sum(n for _, _, n in per_sample)
        for thr in thresholds:
            flags, confs = [], []
            for conf, score, n in per_sample:
                taken = np.zeros(n, bool)
                tp = np.zeros(len(conf), bool)
                for i in np.argsort(-conf):
                    if n and score[i].max() >= -thr and not taken[score[i].argmax()]:
                        taken[score[i].argmax()] = tp[i] = True
                flags.append(tp)
                confs.append(conf)
            order = np.argsort(-np.concatenate(confs))
            hit = np.concatenate(flags)[order]
            rec = np.cumsum(hit) / max(num_gts, 1)
            prec = np.cumsum(hit) / np.arange(1, len(hit) + 1)
            # area under the precision envelope, recall from 0 to the last recall reached
            env = np.maximum.accumulate(np.r_[prec, 0.0][::-1])[::-1]
            steps = np.diff(np.r_[0.0, rec])
            out[(thr, name)] = float(np.sum(steps * env[:-1])) if num_gts else 0.0
    return out


def _perturbed(gt: VectorMap, rng) -> VectorMap:
    els = []
    for e in gt:
        if rng.random() < 0.15:
            continue  # missed
        shift = rng.normal(0, rng.choice([0.2, 0.7, 1.4]), 2)
        els.append(MapElement(e.cls, e.xy + shift + rng.normal(0, 0.1, e.xy.shape),
                              float(rng.uniform(0.05, 1.0)), "fusion"))  # fmt: skip
    for _ in range(3):  # false positives
        a = rng.uniform([15, -25], [65, 25])
        els.append(MapElement(MapClass.LANE_DIVIDER, [a, a + rng.normal(0, 8, 2)],
                              float(rng.uniform(0.05, 1.0)), "fusion"))  # fmt: skip
    return VectorMap(tuple(els))


def _gt(rng) -> VectorMap:
    els = []
    for k in range(6):
        y = -20 + 7 * k + rng.normal(0, 0.3)
        x0 = rng.uniform(5, 20)
        els.append(MapElement(MapClass.LANE_DIVIDER, [[x0, y], [45, y + rng.normal(0, 1)],
                                                      [75, y + rng.normal(0, 2)]]))  # fmt: skip
    els.append(MapElement(MapClass.STOP_LINE, [[22, -18], [22, 4]]))
    els.append(MapElement(MapClass.STOP_LINE, [[58, -4], [58.3, 16]]))
    els.append(MapElement(MapClass.PED_CROSSING, [[15, -20], [20, -20], [20, 8], [15, 8]]))
    els.append(MapElement(MapClass.PED_CROSSING, [[61, -8], [66, -8], [66.5, 22], [61, 21]]))
    return VectorMap(tuple(els))


@pytest.mark.parametrize("classes", ["maptr", "irujax"])
def test_maptr_scoring_on_our_files_matches_irujax_eval(tmp_path, capsys, classes):
    rng = np.random.default_rng(11)
    gts = {f"tok{k}": _gt(rng) for k in range(3)}
    preds = {t: _perturbed(g, rng) for t, g in gts.items()}
    res = write_maptr_json(tmp_path / "results.json", preds, classes=classes)
    ann = write_maptr_gts(tmp_path / "gts.json", gts, classes=classes)
    names = json.loads(res.read_text())["meta"]["irujax:map_classes"]
    want = _maptr_scores(res, ann, names)
    assert main(["eval", str(res), str(ann), "--out", str(tmp_path / "r.json")]) == 0
    capsys.readouterr()
    got = json.loads((tmp_path / "r.json").read_text())["maptr"]
    ours = {"divider": "lane_divider", "ped_crossing": "ped_crossing", "stop_line": "stop_line"}
    checked = 0
    for (thr, name), ap in want.items():
        if name == "boundary":
            continue
        block = got[str(thr)][ours[name]]
        assert block["ap"] == pytest.approx(ap, abs=1e-6), (thr, name)
        checked += 0.0 < ap < 1.0
    assert checked >= 3  # the maps give APs strictly between 0 and 1
    if classes == "maptr":
        assert got["1.0"]["stop_line"]["num_gts"] == 0  # dropped from the files
