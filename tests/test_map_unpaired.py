"""Every frame a branch can use (``irujax.mapping.map_sequence``): unpaired point clouds feed
the LiDAR branch, unpaired images the camera branch by inverse perspective mapping, and the
summary counts each, on the hand-written SPD directory of ``tests/test_map_command.py``.

The mixed dataset: 5 frames at 10 Hz with images 12 ms after their scans, except frame 2's,
60 ms after: image 3 takes scan 3 (12 ms), so image 2 and scan 2 are left unpaired.
"""

import dataclasses
import json

import jax
import numpy as np
import pytest

from irujax import io, mapping, pipeline
from irujax.io.pairing import unpaired_sensor
from tests import pipeline_scene as scene
from tests.test_map_command import write_dataset

OFFSETS_MS = (12, 12, 60, 12, 12)
SIDE = "infrastructure-side"


def _retime(root, offsets_ms):
    info = root / SIDE / "data_info.json"
    doc = json.loads(info.read_text())
    for e, off in zip(doc, offsets_ms):
        e["image_timestamp"] = str(int(e["pointcloud_timestamp"]) + 1000 * off)
    info.write_text(json.dumps(doc))
    return root


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    return _retime(write_dataset(tmp_path_factory.mktemp("mixed") / "spd", frames=5), OFFSETS_MS)


@pytest.fixture(scope="module")
def nets():
    return mapping.Networks(*scene.networks(scene.calibration()))


def _cfg(**kw):
    return pipeline.PipelineConfig(grid=scene.GRID, chunk_size=2, point_bucket=4096, **kw)


def _state(smap) -> dict:
    return {k: np.asarray(v) for k, v in jax.device_get(smap.result.state)._asdict().items()}


def _check_counts_add_up(f: dict) -> None:
    d = f["dropped"]
    assert f["records"] == f["paired"] + f["unpaired_pointclouds"] + f["unpaired_images"]
    assert f["records"] == f["selected"] + d["not_usable_by_modality"] + d["beyond_max_frames"]
    assert f["selected"] == f["used"] + d["unreadable"] + d["no_ground_plane"]
    assert f["used"] == f["pointclouds_used"] + f["images_by_ipm"]
    assert f["images_used"] == f["images_on_lidar_ground"] + f["images_by_ipm"]
    assert f["unpaired_pointclouds_used"] <= f["pointclouds_used"]
    assert f["unpaired_images_used"] <= f["images_by_ipm"]


def test_the_mixed_dataset_has_one_unpaired_cloud_and_image(mixed):
    (seq,) = io.open_dataset(mixed)
    assert [(r.frame_id, unpaired_sensor(r)) for r in seq.records] == [
        ("000000", None), ("000001", None), ("000002", "pointcloud"), ("000002", "image"),
        ("000003", None), ("000004", None)]


@pytest.mark.parametrize("modality,want", [
    # used, clouds, images on LiDAR ground, images by IPM, unpaired clouds / images used,
    # not usable by the modality
    ("fusion", (6, 5, 4, 1, 1, 1, 0)),
    ("lidar", (5, 5, 0, 0, 1, 0, 1)),
    ("camera", (5, 4, 4, 1, 0, 1, 1)),
])
def test_each_modality_uses_every_frame_its_branches_can(mixed, nets, modality, want):
    (seq,) = io.open_dataset(mixed)
    smap = mapping.map_sequence(seq, _cfg(modality=modality), nets, workers=2)
    f = mapping.summary(smap)["frames"]
    _check_counts_add_up(f)
    got = (f["used"], f["pointclouds_used"], f["images_on_lidar_ground"], f["images_by_ipm"],
           f["unpaired_pointclouds_used"], f["unpaired_images_used"],
           f["dropped"]["not_usable_by_modality"])  # fmt: skip
    assert got == want
    assert f["branches"] == {"lidar": f["pointclouds_used"] if modality != "camera" else 0,
                             "camera": f["images_used"] if modality != "lidar" else 0}
    assert f["unpaired_image_ids"] == ["000002"] and f["unpaired_pointcloud_ids"] == ["000002"]
    assert smap.result.frames_used == want[0] and smap.modality_used == modality
    if modality != "lidar":
        assert any("1 image(s) without a point cloud mapped by inverse perspective" in n
                   for n in smap.notes)
        assert smap.vector_map.meta["ipm"]["frames"] == 1
    text = mapping.format_summary(mapping.summary(smap))
    assert f"map from {want[0]} of 6 frames" in text


def test_unpaired_frames_add_to_the_map_of_the_pairs(mixed, nets):
    """Against the same sequence opened with pairs only: the unpaired scan adds to the LiDAR
    statistics exactly what the LiDAR map of that scan alone holds; the unpaired image adds
    camera votes only."""
    (seq,) = io.open_dataset(mixed)
    (pairs,) = io.open_dataset(mixed, unpaired="drop")
    cloud_only = dataclasses.replace(seq, records=(seq.records[2],))
    lid = {k: _state(mapping.map_sequence(s, _cfg(modality="lidar"), nets))
           for k, s in (("all", seq), ("pairs", pairs), ("one", cloud_only))}
    assert lid["all"]["count"].sum() == lid["pairs"]["count"].sum() + lid["one"]["count"].sum()
    np.testing.assert_array_equal(lid["all"]["count"], lid["pairs"]["count"] + lid["one"]["count"])
    np.testing.assert_allclose(lid["all"]["sum_intensity"],
                               lid["pairs"]["sum_intensity"] + lid["one"]["sum_intensity"],
                               rtol=1e-5, atol=1e-4)  # fmt: skip
    # fusion without the unpaired image (the scan kept) vs with it: camera votes only
    no_image = dataclasses.replace(seq, records=tuple(r for r in seq.records
                                                      if unpaired_sensor(r) != "image"))
    a = _state(mapping.map_sequence(no_image, _cfg(), nets))
    b = _state(mapping.map_sequence(seq, _cfg(), nets))
    for k in ("sum_intensity", "count", "sum_dx", "sum_dy", "sum_z"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert (b["votes"] >= a["votes"]).all() and (b["votes"] > a["votes"]).any()


def test_lidar_only_uses_every_cloud_when_no_image_pairs(tmp_path, nets):
    """Images 50 ms after their scans and a 20 ms tolerance: nothing pairs (a warning), and
    the LiDAR map is that of the same clouds with every image paired."""
    paired = write_dataset(tmp_path / "paired", frames=3)
    (seq_p,) = io.open_dataset(paired)
    lonely = _retime(write_dataset(tmp_path / "lonely", frames=3), (50, 50, 50))
    (seq_u,) = io.open_dataset(lonely, tolerance_ms=20.0)
    assert seq_u.pairing.num_pairs == 0 and len(seq_u) == 6
    assert any("has a point cloud within 20 ms (closest: 50 ms)" in w for w in seq_u.warnings)
    a = mapping.map_sequence(seq_p, _cfg(modality="lidar"), nets)
    b = mapping.map_sequence(seq_u, _cfg(modality="lidar"), nets)
    assert b.result.frames_used == 3 and mapping.summary(b)["frames"]["unpaired_pointclouds_used"] == 3
    sa, sb = _state(a), _state(b)
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)
    assert [e.points.tolist() for e in a.vector_map.elements] == \
        [e.points.tolist() for e in b.vector_map.elements]
    # fusion on the same: the clouds feed the LiDAR branch, the images the camera by IPM
    f = mapping.summary(mapping.map_sequence(seq_u, _cfg(), nets))["frames"]
    assert (f["used"], f["pointclouds_used"], f["images_by_ipm"]) == (6, 3, 3)


def test_max_frames_takes_the_first_usable_frames_in_time_order(mixed):
    (seq,) = io.open_dataset(mixed)
    ids = lambda recs: [(r.frame_id, unpaired_sensor(r)) for r in recs]  # noqa: E731
    assert ids(mapping.select_records(seq, _cfg(max_frames=3))) == [
        ("000000", None), ("000001", None), ("000002", "pointcloud")]
    assert ids(mapping.select_records(seq, _cfg(modality="lidar", max_frames=4))) == [
        ("000000", None), ("000001", None), ("000002", "pointcloud"), ("000003", None)]
    assert ids(mapping.select_records(seq, _cfg(modality="camera", max_frames=4))) == [
        ("000000", None), ("000001", None), ("000002", "image"), ("000003", None)]
    assert len(mapping.select_records(seq, _cfg())) == 6


def test_an_unreadable_cloud_sends_its_image_to_ipm(mixed, nets, tmp_path):
    import shutil

    root = tmp_path / "broken"
    shutil.copytree(mixed, root)
    p = root / SIDE / "velodyne" / "000004.pcd"
    p.write_bytes(p.read_bytes()[:40])
    (seq,) = io.open_dataset(root)
    smap = mapping.map_sequence(seq, _cfg(max_frames=5), nets)
    f = mapping.summary(smap)["frames"]
    _check_counts_add_up(f)
    # frames 0, 1, scan 2, image 2, 3 (max 5): nothing of frame 4; then all 6 with it broken
    assert (f["selected"], f["used"], f["dropped"]["beyond_max_frames"]) == (5, 5, 1)
    smap = mapping.map_sequence(seq, _cfg(), nets)
    f = mapping.summary(smap)["frames"]
    _check_counts_add_up(f)
    assert (f["used"], f["pointclouds_used"], f["images_by_ipm"], f["without_points"]) == \
        (6, 4, 2, 2)
    assert len(f["skipped"]) == 1 and "000004.pcd" in f["skipped"][0]
    assert smap.vector_map.meta["ipm"]["frames"] == 2


def test_cli_summary_counts_each_and_unpaired_drop_keeps_pairs_only(mixed, tmp_path, capsys):
    from irujax.cli import main
    from tests.reliability.conftest import GRID_FLAGS
    from tests.test_map_command import _tiny_checkpoints

    ck = _tiny_checkpoints(tmp_path / "ck")
    base = ["map", str(mixed), "--camera-model", str(ck["camera"]), "--bev-model",
            str(ck["bev"]), "--no-pictures", "-q", *GRID_FLAGS]  # fmt: skip
    assert main([*base, "--out", str(tmp_path / "keep")]) == 0
    assert main([*base, "--out", str(tmp_path / "drop"), "--unpaired", "drop"]) == 0
    keep = json.loads((tmp_path / "keep" / "summary.json").read_text())["frames"]
    drop = json.loads((tmp_path / "drop" / "summary.json").read_text())["frames"]
    _check_counts_add_up(keep)
    _check_counts_add_up(drop)
    assert (keep["records"], keep["used"], keep["unpaired_pointclouds_used"],
            keep["unpaired_images_used"]) == (6, 6, 1, 1)  # fmt: skip
    assert (drop["records"], drop["used"], drop["dropped"]["unpaired_left_out"]) == (4, 4, 2)
    assert capsys.readouterr().err == ""


def test_profile_times_the_lidar_path_frames_and_counts_the_image_only_ones(mixed, nets, caplog):
    from irujax import profiling

    (seq,) = io.open_dataset(mixed)
    cfg = _cfg()  # fusion: the 5 frames with a cloud (frame 2's unpaired cloud among them)
    profiled = profiling.lidar_path_records(seq, cfg.modality)
    assert [(r.frame_id, unpaired_sensor(r)) for r in profiled] == [
        ("000000", None), ("000001", None), ("000002", "pointcloud"), ("000003", None),
        ("000004", None)]
    assert profiling.lidar_path_records(seq, "camera") == tuple(
        r for r in profiled if r.image_path is not None)
    with caplog.at_level("WARNING", logger="irujax.profiling"):
        rows = profiling.profile_sequence(seq, cfg, nets, [5, 6], repeats=1, reference=False,
                                          workers=2)  # fmt: skip
    assert "1 image-only frame(s) not profiled" in caplog.text
    assert "sequence has only 5 frames" in caplog.text  # 6 asked for, 5 on the LiDAR path
    # irujax map of those 5 frames alone is the map the profile evaluates
    from irujax.metrics import evaluation as metrics

    smap = mapping.map_sequence(dataclasses.replace(seq, records=profiled), cfg, nets, workers=2)
    assert mapping.summary(smap)["frames"]["pointclouds_used"] == 5
    ev = metrics.evaluate([smap.result.vector_map], [mapping.ground_truth(smap)])
    assert rows[0].miou == pytest.approx(ev["mean"]["mIoU"], abs=1e-6)
    assert rows[1].frames == 5


@pytest.mark.parametrize("unpaired,frames", [("keep", 6), ("drop", 4)])
def test_map_many_and_profile_take_the_unpaired_policy_as_map_does(mixed, unpaired, frames):
    import argparse

    from irujax import scale
    from irujax.commands import map as map_cmd
    from irujax.commands import map_many, profile

    (task,), failures = scale.plan([scale.DatasetEntry(mixed)], unpaired=unpaired)
    assert not failures and len(task.sequence.records) == frames
    for add in (map_cmd.add_arguments, map_many.add_arguments, profile.add_arguments):
        p = argparse.ArgumentParser()
        add(p)
        args = p.parse_args([str(mixed), "--out", "o", "--unpaired", unpaired])
        assert args.unpaired == unpaired
