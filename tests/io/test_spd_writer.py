"""SpdWriter: exact SPD layout, byte determinism, and writer -> reader round trips."""

import json

import numpy as np
import pytest

from irujax import geometry
from irujax.errors import OutputExistsError
from irujax.io import SpdWriter, read_calibration, read_image, read_pcd, read_v2x_map
from irujax.types import FRAME_WORLD, Calibration, MapClass, MapElement, VectorMap

T0 = 1626155124000000


def make_calibration(rng, width=64, height=48):
    K = np.array([[55.25 + rng.random(), 0.0, 31.7], [0.0, 58.1, 23.9], [0.0, 0.0, 1.0]])
    R = geometry.rotation_z(rng.uniform(-0.1, 0.1)) @ np.array(
        [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]
    )
    T_cam = geometry.make_transform(R, rng.normal(size=3))
    T_world = geometry.make_transform(geometry.rotation_z(rng.uniform(0, 6.28)),
                                      [2636.123456789, 1745.987654321, 20.67])
    return Calibration(K=K, image_size=(width, height), T_cam_lidar=T_cam, T_world_lidar=T_world)


def write_dataset(root, rng_seed=0, frames=4, pcd_data="binary_compressed"):
    rng = np.random.default_rng(rng_seed)
    cal = make_calibration(rng)
    clouds = []
    with SpdWriter(root, pcd_data=pcd_data) as w:
        for k in range(frames):
            pts = rng.normal(scale=30.0, size=(100 + k, 3)).astype(np.float32)
            inten = (rng.integers(0, 256, size=100 + k) / 255.0).astype(np.float32)
            img = rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8)
            w.add_frame(frame_id=f"{k:06d}", sequence_id="0000", intersection="yizhuang06",
                        image=img, points=pts, intensity=inten, calibration=cal,
                        image_timestamp_us=T0 + 100_000 * k + 40_000,
                        pointcloud_timestamp_us=T0 + 100_000 * k)
            clouds.append((pts, inten))
        w.add_extra("label/camera_mask/000000.png", b"\x89PNG fake")
        vmap = VectorMap(
            (MapElement("lane_divider", [[2650.5, 1740.25], [2652.125, 1741.0]], element_id="d1"),
             MapElement("stop_line", [[2660.0, 1735.0], [2661.0, 1745.0]], element_id="s1"),
             MapElement("ped_crossing", [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])),
            frame=FRAME_WORLD,
        )
        w.write_map("yizhuang06", vmap)
    return cal, clouds, vmap


def all_files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def test_layout_and_data_info_keys(tmp_path):
    write_dataset(tmp_path / "spd")
    side = tmp_path / "spd" / "infrastructure-side"
    files = all_files(tmp_path / "spd")
    for sub in ("image/000003.jpg", "velodyne/000003.pcd", "calib/camera_intrinsic/000003.json",
                "calib/virtuallidar_to_camera/000003.json",
                "calib/virtuallidar_to_world/000003.json",
                "label/camera/000003.json", "label/virtuallidar/000003.json", "data_info.json",
                "label/camera_mask/000000.png"):
        assert f"infrastructure-side/{sub}" in files, sub
    assert "maps/yizhuang06.json" in files
    info = json.loads((side / "data_info.json").read_text())
    assert isinstance(info, list) and len(info) == 4
    assert list(info[0]) == [
        "image_path", "pointcloud_path", "calib_camera_intrinsic_path",
        "calib_virtuallidar_to_camera_path", "calib_virtuallidar_to_world_path",
        "label_camera_std_path", "label_lidar_std_path", "intersection_loc", "camera_ip",
        "camera_id", "lidar_id", "image_timestamp", "pointcloud_timestamp", "frame_id",
        "valid_frames_splits", "num_frames", "sequence_id"]
    e = info[2]
    assert e["image_path"] == "image/000002.jpg" and e["frame_id"] == "000002"
    assert e["pointcloud_timestamp"] == str(T0 + 200_000) and len(e["pointcloud_timestamp"]) == 16
    assert e["valid_frames_splits"] == [{"start_frame_id": "000000", "end_frame_id": "000003"}]
    assert e["num_frames"] == 4 and isinstance(e["num_frames"], int)
    intr = json.loads((side / "calib/camera_intrinsic/000002.json").read_text())
    assert set(intr) == {"cam_K", "cam_D", "width", "height", "P"}
    assert intr["cam_D"] == [0.0] * 5 and len(intr["P"]) == 12 and intr["P"][3] == 0.0
    ext = json.loads((side / "calib/virtuallidar_to_camera/000002.json").read_text())
    assert np.shape(ext["translation"]) == (3, 1) and np.shape(ext["rotation"]) == (3, 3)
    pcd_head = (side / "velodyne/000000.pcd").read_bytes()[:200]
    assert pcd_head.startswith(b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
                               b"FIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n")
    assert b"\nDATA binary_compressed\n" in pcd_head
    assert (side / "image/000000.jpg").read_bytes()[:3] == b"\xff\xd8\xff"
    assert (side / "label/virtuallidar/000001.json").read_text() == "[]\n"


def test_output_is_byte_identical(tmp_path):
    write_dataset(tmp_path / "a")
    write_dataset(tmp_path / "b")
    a, b = all_files(tmp_path / "a"), all_files(tmp_path / "b")
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a)
    write_dataset(tmp_path / "c", rng_seed=1)
    c = all_files(tmp_path / "c")
    assert any(a[k] != c[k] for k in a)


@pytest.mark.parametrize("mode", ["binary_compressed", "binary", "ascii"])
def test_round_trip_points_and_calibration_exact(tmp_path, mode):
    cal, clouds, _ = write_dataset(tmp_path / "spd", pcd_data=mode)
    side = tmp_path / "spd" / "infrastructure-side"
    for k, (pts, inten) in enumerate(clouds):
        pc = read_pcd(side / f"velodyne/{k:06d}.pcd")
        assert pc.data_mode == mode
        assert pc.points.dtype == np.float32 and pc.points.tobytes() == pts.tobytes()
        assert pc.intensity.tobytes() == inten.tobytes() and pc.intensity_scale == 1.0
    back = read_calibration(side / "calib/camera_intrinsic/000001.json",
                            side / "calib/virtuallidar_to_camera/000001.json",
                            side / "calib/virtuallidar_to_world/000001.json")
    assert np.array_equal(back.K, cal.K)
    assert np.array_equal(back.T_cam_lidar, cal.T_cam_lidar)
    assert np.array_equal(back.T_world_lidar, cal.T_world_lidar)
    assert back.image_size == cal.image_size and np.array_equal(back.distortion, cal.distortion)
    assert np.array_equal(back.P, np.c_[cal.K, np.zeros(3)])


def test_round_trip_image_and_map(tmp_path):
    _, _, vmap = write_dataset(tmp_path / "spd")
    side = tmp_path / "spd" / "infrastructure-side"
    img = read_image(side / "image/000000.jpg", expected_size=(64, 48))
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    back = read_v2x_map(tmp_path / "spd" / "maps" / "yizhuang06.json")
    assert back.frame == FRAME_WORLD
    assert [(e.cls, e.element_id) for e in back] == [
        (MapClass.LANE_DIVIDER, "d1"), (MapClass.STOP_LINE, "s1"),
        (MapClass.PED_CROSSING, "ped_crossing_0000")]
    for a, b in zip(vmap, back):
        assert np.array_equal(a.xy, b.xy)


def test_refuses_existing_side_and_bad_input(tmp_path):
    write_dataset(tmp_path / "spd")
    with pytest.raises(OutputExistsError):
        SpdWriter(tmp_path / "spd")
    rng = np.random.default_rng(0)
    cal = make_calibration(rng)
    w = SpdWriter(tmp_path / "new")
    good = dict(frame_id="000000", sequence_id="0000", intersection="x1",
                image=np.zeros((48, 64, 3), np.uint8), points=np.zeros((2, 3)),
                intensity=np.zeros(2), calibration=cal, image_timestamp_us=T0,
                pointcloud_timestamp_us=T0)
    for bad in (dict(frame_id="12"), dict(sequence_id="0"), dict(intersection="../x"),
                dict(image=np.zeros((40, 64, 3), np.uint8)), dict(image=b"not a jpeg"),
                dict(intensity=np.full(2, 2.0)), dict(points=np.full((2, 3), np.nan)),
                dict(pointcloud_timestamp_us=123)):
        with pytest.raises(ValueError):
            w.add_frame(**{**good, **bad})
    w.add_frame(**good)
    with pytest.raises(ValueError, match="added already"):
        w.add_frame(**good)
    for rel in ("../escape.png", "/abs.png", "image/000000.jpg", "data_info.json", ""):
        with pytest.raises(ValueError):
            w.add_extra(rel, b"x")
    w.add_frame(**{**good, "frame_id": "000001", "pointcloud_timestamp_us": T0 - 1,
                   "image_timestamp_us": T0 + 1})
    with pytest.raises(ValueError, match="not after"):
        w.close()
    assert not (tmp_path / "new" / "infrastructure-side" / "data_info.json").exists()


def test_round_trip_through_open_dataset_and_load_frame(tmp_path):
    from irujax.io import index_dataset, load_frame

    cal, clouds, _ = write_dataset(tmp_path / "spd")
    idx = index_dataset(tmp_path / "spd")
    assert idx.layout == "V2X-Seq-SPD"
    (seq,) = idx.sequences
    assert (seq.sequence_id, seq.intersection, len(seq)) == ("0000", "yizhuang06", 4)
    assert seq.map_path == tmp_path / "spd" / "maps" / "yizhuang06.json"
    assert seq.pairing.offsets_us == (40_000,) * 4 and seq.warnings == ()
    for k, rec in enumerate(seq):
        assert rec.pointcloud_timestamp_us == T0 + 100_000 * k
        frame = load_frame(rec)
        assert frame.points.tobytes() == clouds[k][0].tobytes()
        assert frame.intensity.tobytes() == clouds[k][1].tobytes()
        assert frame.image.shape == (48, 64, 3)
        assert np.array_equal(rec.calibration.T_cam_lidar, cal.T_cam_lidar)
        assert np.array_equal(rec.calibration.T_world_lidar, cal.T_world_lidar)
