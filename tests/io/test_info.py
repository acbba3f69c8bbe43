"""``irujax info``: reported facts on hand-built datasets; bad input -> one line, exit 2."""

import json

import numpy as np
import pytest

from irujax.cli import main
from tests.io.builders import (
    TO_CAMERA,
    TO_WORLD,
    jpeg,
    make_dair_c,
    make_dair_i,
    make_spd,
    pcd_bytes,
    write_json,
)
from tests.io.test_v2x_map import MAP


def info_json(capsys, *args):
    assert main(["info", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_spd_report(tmp_path, capsys):
    root = make_spd(tmp_path / "V2X-Seq-SPD", map_doc=MAP)
    # a frame with known intensities and one non-finite row
    cols = {"x": np.array([1, 2, np.nan, 4], np.float32), "y": np.zeros(4, np.float32),
            "z": np.zeros(4, np.float32), "intensity": np.array([51, 102, 0, 204], np.float32)}
    (root / "infrastructure-side" / "velodyne" / "000005.pcd").write_bytes(pcd_bytes(cols))
    d = info_json(capsys, root, "--all")
    assert d["layout"] == "V2X-Seq-SPD" and d["num_entries"] == 7
    assert (d["num_sequences"], d["num_frames"]) == (2, 7)
    s0, s1 = d["sequences"]
    assert (s0["sequence_id"], s0["intersection"], s0["num_frames"]) == ("0000", "yizhuang06", 4)
    p = s0["pairing"]
    assert p["paired_by"] == "timestamp" and p["num_pairs"] == 4 and p["tolerance_ms"] == 50.0
    assert p["offset_ms"] == {"min": 40.0, "median": 40.0, "max": 40.0}
    assert s0["lidar_period_ms"]["median"] == 100.0 and s0["duration_s"] == pytest.approx(0.3)
    c = s0["calibration"]
    assert c["num_distinct"] == 1 and c["P_K_max_abs_diff"] == 0.0
    assert c["cam_lidar_det"]["min"] == pytest.approx(np.linalg.det(TO_CAMERA["rotation"]))
    assert c["world_lidar_det"]["max"] == pytest.approx(np.linalg.det(TO_WORLD["rotation"]))
    R = np.array(TO_CAMERA["rotation"])
    ortho = np.abs(R @ R.T - np.eye(3)).max()
    assert c["cam_lidar_orthonormality_error_max"] == pytest.approx(ortho)
    # frame k has 20 + k points
    assert s0["pointclouds"]["points"] == {"min": 20.0, "median": 21.5, "max": 23.0}
    assert s0["frames_read"] == ["000000", "000001", "000002", "000003"]
    pc1 = s1["pointclouds"]
    assert pc1["non_finite_rows_dropped"] == 1
    assert pc1["intensity_scales"] == [1 / 255, 1.0]  # 0-255 floats in 000005, [0, 1] elsewhere
    assert s1["images"]["sizes"] == ["64x48"]
    m = s0["map"]
    assert m["layers"] == {"LANE": 3, "STOPLINE": 1, "CROSSWALK": 2, "JUNCTION": 1}
    assert m["elements"] == {"lane_divider": 4, "stop_line": 1, "ped_crossing": 2}
    # default sample: first, middle, last
    d = info_json(capsys, root / "infrastructure-side")
    assert d["sequences"][0]["frames_read"] == ["000000", "000002", "000003"]
    assert main(["info", str(root)]) == 0
    text = capsys.readouterr().out
    assert "V2X-Seq-SPD" in text and "2 sequence(s), 7 frame(s) (7 paired)" in text
    assert "sequence 0000: intersection yizhuang06, 4 frames" in text
    assert "image - lidar min 40.0 / median 40.0 / max 40.0 ms" in text
    assert "lane_divider 4, stop_line 1, ped_crossing 2" in text


def test_dair_c_and_dair_i_reports(tmp_path, capsys):
    d = info_json(capsys, make_dair_c(tmp_path / "c"))
    (s,) = d["sequences"]
    assert d["layout"] == "DAIR-V2X-C" and s["sequence_id"] == "122"
    assert s["pairing"]["offset_ms"]["max"] == pytest.approx(2.3)
    assert s["pairing"]["dropped_image_ids"] == ["019819"]
    assert s["pairing"]["dropped_pointcloud_ids"] == ["019816"]
    assert s["map"] is None
    d = info_json(capsys, make_dair_i(tmp_path / "i"))
    assert d["layout"] == "DAIR-V2X-I" and d["num_frames"] == 3
    assert all(s["pairing"]["paired_by"] == "entry" for s in d["sequences"])
    assert d["sequences"][0]["calibration"]["world_lidar_det"] is None
    assert main(["info", str(tmp_path / "i")]) == 0
    assert "by data_info entry (no timestamps)" in capsys.readouterr().out


def _drop_key(entries):
    del entries[1]["calib_virtuallidar_to_camera_path"]
    return entries


def _escape(entries):
    entries[0]["image_path"] = "../../outside.jpg"
    return entries


def _backwards(entries):
    entries[3]["image_timestamp"] = entries[0]["image_timestamp"]
    return entries


def _dup(entries):
    entries[2]["frame_id"] = "000000"
    return entries


def _setup_bad(kind, tmp_path):
    """A dataset with one defect; returns (root, extra CLI args, text the line must contain)."""
    side_files = lambda root: root / "infrastructure-side"  # noqa: E731
    if kind == "missing key":
        return make_spd(tmp_path / "d", edit=_drop_key), [], "[1].calib_virtuallidar_to_camera_path"
    if kind == "path escaping the root":
        return make_spd(tmp_path / "d", edit=_escape), [], "outside the dataset root"
    if kind == "timestamps going backwards":
        return make_spd(tmp_path / "d", edit=_backwards), [], "[3].image_timestamp"
    if kind == "duplicate frame ids":
        return make_spd(tmp_path / "d", edit=_dup), [], "[2].frame_id"
    if kind == "timestamps that never pair":
        return make_spd(tmp_path / "d", offset_us=50_000), ["--tolerance-ms", "20"], \
            "image_timestamp/pointcloud_timestamp"
    root = make_spd(tmp_path / "d")
    side = side_files(root)
    if kind == "referenced file missing":
        (side / "velodyne" / "000003.pcd").unlink()
        return root, [], "000003.pcd: pointcloud_path"
    if kind == "truncated PCD":
        p = side / "velodyne" / "000002.pcd"
        p.write_bytes(p.read_bytes()[:-10])
        return root, ["--all"], "000002.pcd: DATA"
    if kind == "wrong PCD header":
        p = side / "velodyne" / "000001.pcd"
        p.write_bytes(p.read_bytes().replace(b"SIZE 4 4 4 4", b"SIZE 4 4 4"))
        return root, ["--all"], "000001.pcd: SIZE"
    if kind == "corrupt JPEG":
        p = side / "image" / "000002.jpg"
        p.write_bytes(p.read_bytes()[:300])
        return root, ["--all"], "000002.jpg: JPEG data"
    if kind == "image size vs calibration":
        jpeg(side / "image" / "000000.jpg", 32, 48)
        return root, [], "000000.jpg: width/height"
    if kind == "reflected rotation":
        write_json(side / "calib" / "virtuallidar_to_camera" / "000004.json",
                   {"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "translation": [0, 0, 0]})
        return root, [], "000004.json: rotation"
    if kind == "malformed map point":
        bad = json.loads(json.dumps(MAP))
        bad["CROSSWALK"]["cw_1"]["polygon"][1] = "(4.0 0.0)"
        write_json(root / "maps" / "yizhuang06.json", bad)
        return root, [], "CROSSWALK.cw_1.polygon[1]"
    if kind == "bad --sample":
        return root, ["--sample", "-1"], "--sample"
    if kind == "bad --tolerance-ms":
        return root, ["--tolerance-ms", "-5"], "--tolerance-ms"
    raise AssertionError(kind)


BAD = ["missing key", "path escaping the root", "timestamps going backwards",
       "duplicate frame ids", "timestamps that never pair", "referenced file missing",
       "truncated PCD", "wrong PCD header", "corrupt JPEG", "image size vs calibration",
       "reflected rotation", "malformed map point", "bad --sample", "bad --tolerance-ms"]


@pytest.mark.parametrize("kind", BAD)
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, kind):
    root, extra, expect = _setup_bad(kind, tmp_path)
    rc = main(["info", str(root), *extra])
    out, err = capsys.readouterr()
    assert rc == 2, (kind, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("irujax: error: "), err
    assert expect in lines[0], lines[0]
    assert "Traceback" not in err and out == ""


def test_unpaired_frames_are_counted_and_read(tmp_path, capsys):
    """DAIR-V2X-C's +102.3 ms offsets leave the first scan and the last image unpaired: both
    are frames of their own, counted, and ``--all`` reads the one file each has."""
    root = make_dair_c(tmp_path / "c")
    d = info_json(capsys, root, "--all")
    (s,) = d["sequences"]
    assert (s["num_frames"], s["num_paired"], s["num_pointcloud_only"], s["num_image_only"]) == \
        (5, 3, 1, 1)
    assert (d["num_frames"], d["num_paired_frames"]) == (5, 3)
    assert s["frames_read"] == ["019816", "019817", "019818", "019819", "019819"]
    assert s["pointclouds"]["num_read"] == 4  # the image-only frame has no cloud
    assert s["lidar_period_ms"] == {"min": 100.0, "median": 100.0, "max": 100.0}
    assert main(["info", str(root)]) == 0
    text = capsys.readouterr().out
    assert "frames: 3 paired, 1 point cloud only (LiDAR branch), 1 image only" in text
    assert "unpaired images: 019819" in text and "unpaired point clouds: 019816" in text
