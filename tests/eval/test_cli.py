"""``irujax eval``: formats, frames, the pose options, outputs and one-line errors."""

import json

import numpy as np
import pytest

from irujax.metrics import evaluation as metrics
from irujax import geometry
from irujax.cli import main
from irujax.types import FRAME_WORLD
from tests.eval.reference import CLASSES, fixture_map, load_fixtures

export = pytest.importorskip("irujax.export")
io = pytest.importorskip("irujax.io")

FIX = load_fixtures()
SENSOR = (40.0, 0.0)  # the default patch centre: fixtures shifted into the sensor frame


def _fixture(name):
    return next(f for f in FIX["fixtures"] if f["name"] == name)


def _maps(name="extra_false"):
    return fixture_map(_fixture(name)["pred"], SENSOR), fixture_map(FIX["gt"], SENSOR)


def _run(capsys, *argv):
    rc = main(["eval", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def _assert_matches_oracle(result, name):
    ref = _fixture(name)["own_reference_spec"]["adopted_default"]
    for c in CLASSES:
        for k in ("iou", "CD_pred", "CD_label", "AP"):
            want, got = ref[c][k], result["per_class"][c][k]
            assert (got is None) if want is None else got == pytest.approx(want, abs=1e-6)


def test_geojson_pair_writes_json_and_table(tmp_path, capsys):
    pred, gt = _maps()
    export.write_geojson(tmp_path / "pred.geojson", pred)
    export.write_geojson(tmp_path / "gt.geojson", gt)
    out = tmp_path / "res" / "results.json"
    rc, text, err = _run(capsys, tmp_path / "pred.geojson", tmp_path / "gt.geojson", "--out", out)
    assert rc == 0, err
    assert "lane_divider" in text and "MapTR" in text and "15-25" in text
    result = json.loads(out.read_text())
    _assert_matches_oracle(result, "extra_false")
    assert result["inputs"]["pred"].endswith("pred.geojson")
    assert result["params"]["patch"] == {
        "center_x": 40.0,
        "center_y": 0.0,
        "width": 60.0,
        "height": 60.0,
    }
    direct = metrics.evaluate([pred], [gt])
    assert result["per_class"] == json.loads(json.dumps(direct["per_class"]))


def test_world_frame_v2x_gt_with_calib_file(tmp_path, capsys):
    pred, gt = _maps("shift_0.8")
    T = geometry.make_transform(geometry.rotation_z(0.7), [3390.14, 2087.31, 20.67])
    io.write_v2x_map(tmp_path / "gt_v2x.json", gt.transformed(T, FRAME_WORLD))
    calib = {"rotation": T[:3, :3].tolist(), "translation": [[v] for v in T[:3, 3]]}
    (tmp_path / "v2w.json").write_text(json.dumps(calib))
    export.write_geojson(tmp_path / "pred.geojson", pred)
    out = tmp_path / "r.json"
    rc, _, err = _run(
        capsys,
        tmp_path / "pred.geojson",
        tmp_path / "gt_v2x.json",
        "--T-world-lidar",
        tmp_path / "v2w.json",
        "--out",
        out,
    )
    assert rc == 0, err
    result = json.loads(out.read_text())
    _assert_matches_oracle(result, "shift_0.8")
    assert result["inputs"]["T_world_lidar"].endswith("v2w.json")
    # without a pose: one line, exit 2, nothing written
    out2 = tmp_path / "r2.json"
    rc, _, err = _run(capsys, tmp_path / "pred.geojson", tmp_path / "gt_v2x.json", "--out", out2)
    assert rc == 2 and err.count("\n") == 1 and "--T-world-lidar" in err and "Traceback" not in err
    assert not out2.exists()


def test_world_frame_gt_with_sequence_dir(tmp_path, capsys):
    from tests.io.builders import TO_WORLD, make_spd

    root = make_spd(tmp_path / "spd", sequences=(("0000", "yizhuang06", 2),))
    T = geometry.rigidify(
        geometry.make_transform(TO_WORLD["rotation"], np.ravel(TO_WORLD["translation"]))
    )
    pred, gt = _maps("missing_L2")
    io.write_v2x_map(tmp_path / "gt_v2x.json", gt.transformed(T, FRAME_WORLD))
    export.write_geojson(tmp_path / "pred.geojson", pred)
    out = tmp_path / "r.json"
    rc, _, err = _run(
        capsys,
        tmp_path / "pred.geojson",
        tmp_path / "gt_v2x.json",
        "--sequence",
        root,
        "--out",
        out,
    )
    assert rc == 0, err
    _assert_matches_oracle(json.loads(out.read_text()), "missing_L2")


def test_foreign_patch_centred_maptr_submission(tmp_path, capsys):
    """An HDMapNet-style vector submission (patch-centred, no irujax members) vs our GT."""
    f = _fixture("no_stop_lines")
    types = {"lane_divider": 0, "ped_crossing": 1}  # HDMapNet's numbering (2: boundary)
    sub = {
        "meta": {"vector": True},
        "results": {
            "tok": [
                {
                    "pts": e["pts"],
                    "pts_num": len(e["pts"]),
                    "type": types[e["cls"]],
                    "confidence_level": e["confidence"],
                }
                for e in f["pred"]
            ]
        },
    }
    (tmp_path / "sub.json").write_text(json.dumps(sub))
    _, gt = _maps()
    export.write_geojson(tmp_path / "gt.geojson", gt)
    out = tmp_path / "r.json"
    rc, _, err = _run(capsys, tmp_path / "sub.json", tmp_path / "gt.geojson", "--out", out)
    assert rc == 0, err
    _assert_matches_oracle(json.loads(out.read_text()), "no_stop_lines")


def test_multi_sample_maptr_files_pair_by_token(tmp_path, capsys):
    names = ("identity", "extra_false")
    preds = {n: _maps(n)[0] for n in names}
    gts = {n: _maps(n)[1] for n in names}
    lossless = {"classes": "irujax", "num_points": None}
    export.write_maptr_json(tmp_path / "p.json", preds, **lossless)
    export.write_maptr_gts(tmp_path / "g.json", dict(reversed(list(gts.items()))), **lossless)
    out = tmp_path / "r.json"
    rc, _, err = _run(
        capsys, tmp_path / "p.json", tmp_path / "g.json", "--mode", "hdmapnet_compat", "--out", out
    )
    assert rc == 0, err
    result = json.loads(out.read_text())
    assert result["num_samples"] == 2 and result["inputs"]["samples"] == sorted(names)
    direct = metrics.evaluate(
        [preds[n] for n in sorted(names)],
        [gts[n] for n in sorted(names)],
        params=metrics.MetricParams(mode="hdmapnet_compat"),
    )
    for c in CLASSES:
        assert result["per_class"][c]["AP"] == pytest.approx(
            direct["per_class"][c]["AP"], abs=1e-12
        )
    export.write_maptr_json(tmp_path / "g1.json", {"other": gts["identity"], "x": gts["identity"]})
    rc, _, err = _run(capsys, tmp_path / "p.json", tmp_path / "g1.json")
    assert rc == 2 and "different samples" in err


def test_options_reach_the_metrics(tmp_path, capsys):
    pred, gt = _maps("shift_0.8")
    export.write_geojson(tmp_path / "p.geojson", pred)
    export.write_geojson(tmp_path / "g.geojson", gt)
    out = tmp_path / "r.json"
    rc, _, err = _run(
        capsys,
        tmp_path / "p.geojson",
        tmp_path / "g.geojson",
        "--patch",
        "40,0,60,60",
        "--resolution",
        "0.15",
        "--thickness",
        "1",
        "--sweep",
        "0.5,1.5",
        "--iou-threshold",
        "none",
        "--one-way-cd",
        "--maptr",
        "none",
        "--out",
        out,
    )
    assert rc == 0, err
    r = json.loads(out.read_text())
    assert r["params"]["thickness"] == 1 and r["params"]["iou_threshold"] is None
    assert r["params"]["instance_cd"] == "one_way" and "maptr" not in r
    assert set(r["per_class"]["stop_line"]["AP_by_threshold"]) == {"1.0", "0.5", "1.5"}
    want = metrics.evaluate(
        [pred],
        [gt],
        params=metrics.MetricParams(
            thickness=1,
            sweep_thresholds=(0.5, 1.5),
            iou_threshold=None,
            instance_cd="one_way",
            maptr_thresholds=(),
        ),
    )
    assert r["per_class"] == json.loads(json.dumps(want["per_class"]))


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--patch", "40,0,60"], "--patch"),
        (["--patch", "40,0,-60,60"], "--patch"),
        (["--resolution", "0.13"], "whole number"),
        (["--sweep", "0.5,abc"], "--sweep"),
        (["--iou-threshold", "2"], "iou_threshold"),
        (["--mode", "hdmapnet_compat", "--one-way-cd"], "no IoU gate"),
        (["--mode", "hdmapnet_compat", "--iou-threshold", "0.2"], "no IoU gate"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, capsys, extra, needle):
    pred, gt = _maps()
    export.write_geojson(tmp_path / "p.geojson", pred)
    export.write_geojson(tmp_path / "g.geojson", gt)
    rc, _, err = _run(capsys, tmp_path / "p.geojson", tmp_path / "g.geojson", *extra)
    assert rc == 2 and needle in err and err.count("\n") == 1


def test_out_is_not_overwritten_without_force(tmp_path, capsys):
    pred, gt = _maps()
    export.write_geojson(tmp_path / "p.geojson", pred)
    export.write_geojson(tmp_path / "g.geojson", gt)
    out = tmp_path / "r.json"
    out.write_text("keep me")
    rc, _, err = _run(capsys, tmp_path / "p.geojson", tmp_path / "g.geojson", "--out", out)
    assert rc == 2 and "--force" in err and out.read_text() == "keep me"
    rc, _, err = _run(
        capsys, tmp_path / "p.geojson", tmp_path / "g.geojson", "--out", out, "--force"
    )
    assert rc == 0 and json.loads(out.read_text())["num_samples"] == 1


def test_unreadable_input_is_one_line_error(tmp_path, capsys):
    (tmp_path / "bad.json").write_text("{not json")
    _, gt = _maps()
    export.write_geojson(tmp_path / "g.geojson", gt)
    rc, _, err = _run(capsys, tmp_path / "bad.json", tmp_path / "g.geojson")
    assert rc == 2 and "bad.json" in err and err.count("\n") == 1
    rc, _, err = _run(capsys, tmp_path / "missing.json", tmp_path / "g.geojson")
    assert rc == 2 and "missing.json" in err
