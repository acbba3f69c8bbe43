"""open_dataset / load_frame on hand-built SPD, DAIR-V2X-C and DAIR-V2X-I folders."""

import json
import shutil

import numpy as np
import pytest

from irujax.errors import DataFormatError, MissingDataError, PairingError
from irujax.io import (
    LAYOUT_DAIR_C,
    LAYOUT_DAIR_I,
    LAYOUT_SPD,
    index_dataset,
    load_frame,
    open_dataset,
)
from irujax.io.pairing import frame_time_us, unpaired_sensor
from tests.io.builders import T0, TO_CAMERA, jpeg, make_dair_c, make_dair_i, make_spd, write_json


def test_spd_sequences_pairing_calibration_map(tmp_path):
    root = make_spd(tmp_path / "V2X-Seq-SPD", map_doc={"STOPLINE": {}})
    side = root / "infrastructure-side"
    for path in (root, side, side / "data_info.json"):
        idx = index_dataset(path)
        assert idx.layout == LAYOUT_SPD and idx.root == root and idx.num_entries == 7
        assert [(s.sequence_id, s.intersection, len(s)) for s in idx.sequences] == [
            ("0000", "yizhuang06", 4), ("0001", "yizhuang08", 3)]
    s0, s1 = idx.sequences
    assert s0.pairing.num_pairs == 4 and s0.pairing.offsets_us == (40_000,) * 4
    assert s0.pairing.tolerance_us == 50_000 and not s0.pairing.dropped_image_ids
    r = s1.records[0]
    assert r.frame_id == "000004" and r.sequence_id == "0001" and r.intersection == "yizhuang08"
    assert r.pointcloud_timestamp_us == T0 + 400_000 and type(r.pointcloud_timestamp_us) is int
    assert r.image_path == root / "infrastructure-side" / "image" / "000004.jpg"
    cal = r.calibration
    assert cal.image_size == (64, 48) and cal.K[0, 0] == 60.0
    assert np.array_equal(cal.T_cam_lidar[:3, :3], TO_CAMERA["rotation"])
    assert np.array_equal(cal.T_world_lidar[:3, 3], [3390.14, 2087.31, 20.67])
    assert s0.map_path == root / "maps" / "yizhuang06.json"
    # the world rotation of the sample pose is not orthonormal to 1e-4: reported once per content
    assert any("virtuallidar_to_world/000000.json" in w and "not orthonormal" in w
               and "and 3 more frame(s)" in w for w in s0.warnings)
    # the second sequence's note names its own file, not the first sequence's
    assert any("virtuallidar_to_world/000004.json" in w and "and 2 more frame(s)" in w
               for w in s1.warnings)
    assert all(s.records[0].calibration is s0.records[0].calibration for s in idx.sequences)


def test_equal_timestamps_are_not_backwards(tmp_path):
    def edit(entries):
        entries[2]["image_timestamp"] = entries[1]["image_timestamp"]  # a repeated camera time
        return entries

    seq = open_dataset(make_spd(tmp_path / "spd", sequences=(("0000", "a1", 4),), edit=edit))[0]
    # images at 40, 140, 140, 340 ms, scans at 0, 100, 200, 300: the two 140 ms images compete
    # for the 100 ms scan (the 200 ms one is 60 ms away); one of them is dropped, not an error
    assert seq.pairing.num_pairs == 3 and seq.pairing.offsets_us == (40_000,) * 3
    assert seq.pairing.dropped_image_ids == ("000002",)
    assert seq.pairing.dropped_pointcloud_ids == ("000002",)
    # both stay, as one-sensor frames: the 200 ms scan, and the image at 140 ms after the
    # 100 ms pair (sorted by its own time)
    assert [(r.frame_id, unpaired_sensor(r)) for r in seq.records] == [
        ("000000", None), ("000001", None), ("000002", "image"), ("000002", "pointcloud"),
        ("000003", None)]


def test_spd_16_digit_timestamps_are_exact_ints(tmp_path):
    def edit(entries):
        entries[0]["pointcloud_timestamp"] = "1626155123944231"
        entries[0]["image_timestamp"] = "1626155123984233"
        return entries

    seq = open_dataset(make_spd(tmp_path / "spd", edit=edit))[0]
    assert seq.records[0].pointcloud_timestamp_us == 1626155123944231
    assert seq.pairing.offsets_us[0] == 40_002


def test_image_offsets_are_repaired_by_repairing(tmp_path):
    """DAIR-V2X-C: +102.3 ms image offsets; nearest-timestamp pairing picks the next scan."""
    root = make_dair_c(tmp_path / "cooperative-vehicle-infrastructure")
    idx = index_dataset(root)
    assert idx.layout == LAYOUT_DAIR_C
    (seq,) = idx.sequences
    assert seq.sequence_id == "122" and seq.intersection == "yizhuang09"
    assert len(seq) == 5 and seq.pairing.num_pairs == 3
    assert seq.pairing.offsets_us == (2300,) * 3
    assert seq.pairing.dropped_image_ids == ("019819",)
    assert seq.pairing.dropped_pointcloud_ids == ("019816",)
    # the first scan has no image within 50 ms, the last image no scan: one-sensor frames
    first, r, last = seq.records[0], seq.records[1], seq.records[-1]
    assert (first.frame_id, first.image_path, first.image_timestamp_us) == ("019816", None, None)
    assert first.pointcloud_path.name == "019816.pcd" and unpaired_sensor(first) == "pointcloud"
    assert r.frame_id == "019817" and r.image_path.name == "019816.jpg"
    assert (last.frame_id, last.pointcloud_path, last.pointcloud_timestamp_us) == \
        ("019819", None, None)
    assert last.image_path.name == "019819.jpg" and unpaired_sensor(last) == "image"
    assert any("another data_info entry" in w for w in seq.warnings)
    assert any("1 image(s) and 1 point cloud(s) with no partner within 50 ms kept" in w
               for w in seq.warnings)
    # pairs only, as before
    (pairs,) = open_dataset(root, unpaired="drop")
    assert len(pairs) == 3 and all(unpaired_sensor(r) is None for r in pairs.records)
    assert any("dropped 1 image(s) and 1 point cloud(s)" in w for w in pairs.warnings)
    # a larger tolerance still prefers the nearest scan over the entry's own (102.3 ms) one
    seq = open_dataset(root, tolerance_ms=110.0)[0]
    assert seq.pairing.num_pairs == 3 and seq.pairing.offsets_us == (2300,) * 3
    # and without the nearer scans, the entries' own pairs are within 110 ms
    seq = open_dataset(make_dair_c(tmp_path / "c2", frames=1, image_offsets_us=(102_300,)),
                       tolerance_ms=110.0)[0]
    assert len(seq) == 1 and seq.pairing.offsets_us == (102_300,)


def test_quirk_8_root_relative_paths_and_flat_batch_keys(tmp_path):
    """Quirk §8.8 / §1.4: DAIR-V2X-C root-relative paths; §8.13: flat batch keys."""
    root = make_dair_c(tmp_path / "c", root_relative=True, flat_batch_keys=True,
                       image_offsets_us=(30_000,) * 4)
    (seq,) = open_dataset(root)
    assert seq.sequence_id == "019816" and len(seq) == 4
    side = root / "infrastructure-side"
    assert seq.records[0].pointcloud_path == side / "velodyne" / "019816.pcd"
    assert seq.records[0].calibration.T_world_lidar is not None  # relative_error "" read as 0


def test_dair_i_no_timestamps_grouped_by_intersection(tmp_path):
    idx = index_dataset(make_dair_i(tmp_path / "dair-i"))
    assert idx.layout == LAYOUT_DAIR_I
    assert [(s.sequence_id, s.intersection, len(s)) for s in idx.sequences] == [
        ("", "YiZhuang07South", 1), ("", "YiZhuang11North", 2)]
    s = idx.sequences[1]
    assert s.pairing.num_pairs == 2 and s.pairing.offsets_us == ()
    assert any("paired by frame" in w for w in s.warnings)
    r = s.records[0]
    assert r.image_timestamp_us is None and r.calibration.T_world_lidar is None
    frame = load_frame(r)
    assert frame.points.shape == (10, 3) and frame.image.shape == (48, 64, 3)
    # no intersection_loc at all: one sequence for the file
    idx = index_dataset(make_dair_i(tmp_path / "i2", frames=(("000000", None), ("000001", None))))
    assert [(s.intersection, len(s)) for s in idx.sequences] == [("", 2)]


def test_quirk_13_documentation_key_names(tmp_path):
    """Quirk §8.13: calib_camera_intrisinc_path, calib_virtuallidar_to_cam_path, label_*_path."""
    idx = index_dataset(make_dair_i(tmp_path / "d", doc_keys=True))
    assert sum(len(s) for s in idx.sequences) == 3
    assert idx.sequences[0].records[0].calibration.K[1, 1] == 62.0


def test_quirk_9_and_10_label_files_not_needed(tmp_path):
    """Quirks §8.9/§8.10: label files (and their keys) may be missing; mapping needs none."""
    root = make_spd(tmp_path / "spd", sequences=(("0000", "a1", 2),))
    assert not (root / "infrastructure-side" / "label").exists()
    assert len(open_dataset(root)[0]) == 2


def test_quirk_11_dair_binary_compressed_pcd_via_load_frame(tmp_path):
    """Quirk §8.11: DAIR's binary_compressed PCDs (with PCL's zero padding) read fine."""
    from tests.io.builders import cloud, pcd_bytes

    root = make_spd(tmp_path / "spd", sequences=(("0000", "a1", 1),))
    cols = cloud(np.random.default_rng(9), 33)
    p = root / "infrastructure-side" / "velodyne" / "000000.pcd"
    p.write_bytes(pcd_bytes(cols, data="binary_compressed", tail=b"\0" * 4000))
    frame = load_frame(open_dataset(root)[0].records[0])
    assert np.array_equal(frame.points[:, 0], cols["x"])
    assert np.array_equal(frame.intensity, cols["intensity"])


def test_splits_num_frames_string_and_outside_frames(tmp_path):
    def edit(entries):
        for e in entries:
            e["num_frames"] = "5"  # a string, as a third-party writer emits
            e["valid_frames_splits"] = [{"start_frame_id": "000000", "end_frame_id": "000002"}]
        return entries

    seq = open_dataset(make_spd(tmp_path / "spd", sequences=(("0000", "a1", 4),), edit=edit))[0]
    assert len(seq) == 4
    assert any("num_frames says 5" in w for w in seq.warnings)
    assert any("1 frame(s) outside every valid split" in w and "000003" in w for w in seq.warnings)


def _expect(exc, root, field_suffix, match=None, **kw):
    with pytest.raises(exc) as e:
        open_dataset(root, **kw)
    msg = str(e.value)
    assert "\n" not in msg
    assert e.value.field is not None and e.value.field.endswith(field_suffix), msg
    if match:
        assert match in msg, msg
    return e.value


def test_errors_missing_key_duplicate_ids_backwards_time(tmp_path):
    def drop(key):
        def edit(entries):
            del entries[2][key]
            return entries
        return edit

    err = _expect(MissingDataError, make_spd(tmp_path / "a", edit=drop("pointcloud_path")),
                  "[2].pointcloud_path")
    assert err.path.name == "data_info.json"
    _expect(MissingDataError, make_spd(tmp_path / "b", edit=drop("calib_camera_intrinsic_path")),
            "[2].calib_camera_intrinsic_path")
    _expect(MissingDataError, make_spd(tmp_path / "b2", edit=drop("image_timestamp")),
            "[2].image_timestamp")

    def dup(entries):
        entries[3]["frame_id"] = entries[1]["frame_id"]
        return entries

    _expect(DataFormatError, make_spd(tmp_path / "c", edit=dup), "[3].frame_id", "duplicate")

    def backwards(entries):
        entries[2]["pointcloud_timestamp"] = str(T0 - 5)
        return entries

    _expect(DataFormatError, make_spd(tmp_path / "d", edit=backwards), "[2].pointcloud_timestamp",
            "backwards")

    def bad_ts(entries):
        entries[1]["image_timestamp"] = "1626155124.002"
        return entries

    _expect(DataFormatError, make_spd(tmp_path / "e", edit=bad_ts), "[1].image_timestamp")


def test_errors_files_paths_pairing(tmp_path):
    root = make_spd(tmp_path / "a")
    (root / "infrastructure-side" / "image" / "000002.jpg").unlink()
    err = _expect(MissingDataError, root, "image_path", "entry [2]")
    assert err.path.name == "000002.jpg"

    def escape(entries):
        entries[1]["pointcloud_path"] = "../../../etc/passwd"
        return entries

    _expect(DataFormatError, make_spd(tmp_path / "b", edit=escape), "[1].pointcloud_path",
            "outside the dataset root")

    root = make_spd(tmp_path / "c", offset_us=50_000)  # images halfway between 10 Hz scans
    with pytest.raises(PairingError, match=r"within 20 ms \(closest: 50 ms\)"):
        open_dataset(root, tolerance_ms=20.0, unpaired="drop")
    # kept, nothing pairs: a warning naming the closest offset, and every frame one-sensor
    seq = open_dataset(root, tolerance_ms=20.0)[0]
    assert seq.pairing.num_pairs == 0 and len(seq) == 8
    assert [unpaired_sensor(r) for r in seq.records] == ["pointcloud", "image"] * 4
    assert any("within 20 ms (closest: 50 ms)" in w for w in seq.warnings)
    assert len(open_dataset(root)[0]) == 4
    root = make_spd(tmp_path / "c2", sequences=(("0000", "a1", 1),), offset_us=70_000)
    _expect(PairingError, root, "pointcloud_timestamp", "within 50 ms", unpaired="drop")
    assert len(open_dataset(root, tolerance_ms=80)[0]) == 1

    side = make_spd(tmp_path / "d") / "infrastructure-side"
    (side / "data_info.json").write_text(json.dumps({"frames": []}))
    with pytest.raises(DataFormatError, match="JSON list"):
        open_dataset(side)
    with pytest.raises(MissingDataError):
        open_dataset(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(MissingDataError, match="no data_info.json"):
        open_dataset(empty)


def test_missing_width_height_taken_from_image(tmp_path):
    root = make_spd(tmp_path / "spd", sequences=(("0000", "a1", 2),))
    for p in (root / "infrastructure-side" / "calib" / "camera_intrinsic").iterdir():
        d = json.loads(p.read_text())
        del d["width"], d["height"]
        write_json(p, d)
    seq = open_dataset(root)[0]
    assert seq.records[0].calibration.image_size == (64, 48)
    assert any("taken from the image" in w for w in seq.warnings)


def test_load_frame_checks_image_size(tmp_path):
    root = make_spd(tmp_path / "spd", sequences=(("0000", "a1", 2),))
    jpeg(root / "infrastructure-side" / "image" / "000001.jpg", 80, 48)
    seq = open_dataset(root)[0]
    assert load_frame(seq.records[0]).image.shape == (48, 64, 3)
    with pytest.raises(DataFormatError) as e:
        load_frame(seq.records[1])
    assert e.value.field == "width/height" and e.value.path.name == "000001.jpg"


def test_symlinked_image_folder_inside_root_is_followed(tmp_path):
    """DAIR-V2X-C ships images in a separate archive folder that users relink as image/."""
    root = make_spd(tmp_path / "spd", sequences=(("0000", "a1", 2),))
    side = root / "infrastructure-side"
    shutil.move(side / "image", root / "infrastructure-side-image")
    (side / "image").symlink_to(root / "infrastructure-side-image")
    assert len(open_dataset(root)[0]) == 2
    (side / "image").unlink()
    with pytest.raises(MissingDataError, match="link it as image/"):
        open_dataset(root)


@pytest.mark.parametrize("seed", range(4))
def test_unpaired_frames_are_kept_once_each_in_time_order(tmp_path, seed):
    """Every image and every point cloud of the entries is in exactly one record (a pair or a
    one-sensor frame), records run in time order, and ``unpaired="drop"`` leaves the pairs."""
    rng = np.random.default_rng(seed)
    n = 9
    offsets = rng.integers(0, 95_000, n)  # some within 50 ms of a scan, some not

    def edit(entries):
        for e, off in zip(entries, offsets):
            e["image_timestamp"] = str(int(e["pointcloud_timestamp"]) + int(off))
        return entries

    root = make_spd(tmp_path / "spd", sequences=(("0000", "a1", n),), edit=edit)
    side = root / "infrastructure-side"
    (seq,) = open_dataset(root)
    recs = seq.records
    pairs = seq.pairing.num_pairs
    assert len(recs) == 2 * n - pairs
    images = [r.image_path for r in recs if r.image_path is not None]
    clouds = [r.pointcloud_path for r in recs if r.pointcloud_path is not None]
    assert sorted(images) == sorted(side / "image" / f"{k:06d}.jpg" for k in range(n))
    assert sorted(clouds) == sorted(side / "velodyne" / f"{k:06d}.pcd" for k in range(n))
    times = [frame_time_us(r) for r in recs]
    assert times == sorted(times)
    kinds = [unpaired_sensor(r) for r in recs]
    assert kinds.count(None) == pairs
    assert kinds.count("image") == len(seq.pairing.dropped_image_ids) == n - pairs
    for r, kind in zip(recs, kinds):
        if kind is None:
            dt = r.image_timestamp_us - r.pointcloud_timestamp_us
            assert abs(dt) <= 50_000
        elif kind == "image":  # its own entry's id, time and calibration
            assert r.pointcloud_path is None and r.image_path.stem == r.frame_id
            assert r.image_timestamp_us == T0 + 100_000 * int(r.frame_id) + offsets[int(r.frame_id)]
        else:
            assert r.image_path is None and r.pointcloud_path.stem == r.frame_id
            assert r.pointcloud_timestamp_us == T0 + 100_000 * int(r.frame_id)
    (only,) = open_dataset(root, unpaired="drop")
    assert [(r.frame_id, r.image_path) for r in only.records] == \
        [(r.frame_id, r.image_path) for r, k in zip(recs, kinds) if k is None]


def test_an_unpaired_frame_whose_file_is_missing_is_left_out(tmp_path):
    def edit(entries):  # the last image 90 ms after its scan: unpaired, and deleted below
        entries[-1]["image_timestamp"] = str(int(entries[-1]["pointcloud_timestamp"]) + 90_000)
        return entries

    root = make_spd(tmp_path / "spd", sequences=(("0000", "a1", 3),), edit=edit)
    (seq,) = open_dataset(root)
    assert [unpaired_sensor(r) for r in seq.records] == [None, None, "pointcloud", "image"]
    (root / "infrastructure-side" / "image" / "000002.jpg").unlink()
    (seq,) = open_dataset(root, missing_sensor_files="skip")
    assert [unpaired_sensor(r) for r in seq.records] == [None, None, "pointcloud"]
    assert any("1 image file(s)" in w and "missing" in w for w in seq.warnings)
