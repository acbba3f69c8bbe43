"""``irujax map`` on an SPD-layout directory written by hand (not by irujax's writers).

The directory holds the analytic scene of ``tests/pipeline_scene.py``: literal JSON for
data_info, calibration and the V2X-Seq map (world frame), PCDs from the tests' independent
writer, JPEGs from Pillow.
"""

import json
import subprocess
import sys

import jax
import numpy as np
import pytest
from flax import nnx
from PIL import Image

from irujax import geometry, mapping, pipeline
from irujax.types import CLASS_NAMES
from irujax.io.names import sequence_dirname
from tests import pipeline_scene as scene
from tests.io.builders import pcd_bytes, write_json
from tests.test_view import embedded

T0 = 1626155123944230
YAW = 0.6
T_WORLD = geometry.make_transform(geometry.rotation_z(YAW), [2650.0, 1740.0, 20.5])


def _world(x, y):
    p = geometry.apply(T_WORLD, np.c_[x, y, np.full(len(x), scene.GROUND_Z)])
    return [f"({a:.6f}, {b:.6f})" for a, b in p[:, :2]]


def _map_doc():
    xs = np.array(scene.X_RANGE)
    lo, hi = scene.DIVIDERS_Y
    return {
        "LANE": {
            "lane_1": {
                "lane_type": "CITY_DRIVING", "turn_direction": "NONE", "is_intersection": False,
                "l_neighbor_id": "None", "r_neighbor_id": "None",
                "predecessors": [], "successors": [],
                "centerline": _world(xs, [0.0, 0.0]),
                "left_boundary": _world(xs, [hi, hi]),
                "right_boundary": _world(xs, [lo, lo]),
            }
        },
        "STOPLINE": {"sl_1": {"centerline": _world(
            [scene.STOP_LINE_X] * 2, [-scene.STOP_LINE_HALF_LENGTH, scene.STOP_LINE_HALF_LENGTH])}},
        "CROSSWALK": {},
        "JUNCTION": {},
    }  # fmt: skip


def write_dataset(root, frames=3, seed=0):
    rng = np.random.default_rng(seed)
    side = root / "infrastructure-side"
    cal = scene.calibration()
    img = Image.fromarray(scene.render_image(cal))
    R, t = cal.T_cam_lidar[:3, :3], cal.T_cam_lidar[:3, 3]
    entries = []
    for k in range(frames):
        i = f"{k:06d}"
        pts, inten = scene.lidar_points(rng)
        (side / "velodyne").mkdir(parents=True, exist_ok=True)
        cols = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "intensity": inten}
        (side / "velodyne" / f"{i}.pcd").write_bytes(pcd_bytes(cols, data="binary_compressed"))
        (side / "image").mkdir(parents=True, exist_ok=True)
        img.save(side / "image" / f"{i}.jpg", quality=95)
        write_json(side / "calib" / "camera_intrinsic" / f"{i}.json", {
            "cam_K": cal.K.ravel().tolist(), "cam_D": [0.0] * 5,
            "width": cal.image_size[0], "height": cal.image_size[1]})  # fmt: skip
        write_json(side / "calib" / "virtuallidar_to_camera" / f"{i}.json", {
            "rotation": R.tolist(), "translation": [[v] for v in t]})  # fmt: skip
        write_json(side / "calib" / "virtuallidar_to_world" / f"{i}.json", {
            "rotation": T_WORLD[:3, :3].tolist(), "translation": [[v] for v in T_WORLD[:3, 3]],
            "relative_error": {"delta_x": "", "delta_y": ""}})  # fmt: skip
        entries.append({
            "image_path": f"image/{i}.jpg", "pointcloud_path": f"velodyne/{i}.pcd",
            "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{i}.json",
            "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{i}.json",
            "calib_virtuallidar_to_world_path": f"calib/virtuallidar_to_world/{i}.json",
            "intersection_loc": "handmade01", "frame_id": i, "sequence_id": "0042",
            "image_timestamp": str(T0 + 100_000 * k + 12_000),
            "pointcloud_timestamp": str(T0 + 100_000 * k),
            "valid_frames_splits": [{"start_frame_id": "000000", "end_frame_id": f"{frames - 1:06d}"}],
            "num_frames": frames,
        })  # fmt: skip
    write_json(side / "data_info.json", entries)
    write_json(root / "maps" / "handmade01.json", _map_doc())
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("spd"))


def test_map_sequence_on_handmade_directory_matches_its_ground_truth(dataset):
    from irujax import io

    (seq,) = io.open_dataset(dataset)
    assert sequence_dirname(seq) == "handmade01_0042"
    cal = seq.records[0].calibration
    cfg = pipeline.PipelineConfig(grid=scene.GRID, chunk_size=2, point_bucket=4096)
    nets = mapping.Networks(*scene.networks(cal))
    smap = mapping.map_sequence(seq, cfg, nets, workers=2)
    assert smap.result.frames_used == 3 and smap.read.skipped == []
    gt = mapping.ground_truth(smap)
    assert gt.counts() == {"lane_divider": 2, "stop_line": 1, "ped_crossing": 0}
    from irujax.metrics import evaluation as metrics

    ev = metrics.evaluate([smap.vector_map], [gt])
    assert ev["per_class"]["lane_divider"]["iou"] > 0.8
    assert ev["per_class"]["stop_line"]["iou"] > 0.7


def _tiny_checkpoints(tmp_path):
    from flax import nnx

    from irujax import models

    paths = {}
    for branch, ch in (("camera", 3), ("bev", 2)):
        m = models.build("unet", in_channels=ch, rngs=nnx.Rngs(0), base=4, depth=2)
        meta = {"architecture": "unet", "modality": branch, "in_channels": ch, "num_classes": 4,
                "sizes": {"base": 4, "depth": 2}, "class_names": list(CLASS_NAMES),
                "input_size": [320, 180] if branch == "camera" else [160, 400]}  # fmt: skip
        paths[branch] = models.save(tmp_path / branch, m, meta)
    return paths


def test_cli_writes_every_output_and_refuses_to_overwrite(dataset, tmp_path):
    from irujax.cli import main

    ck = _tiny_checkpoints(tmp_path)
    out = tmp_path / "out"
    args = ["map", str(dataset), "--out", str(out), "--camera-model", str(ck["camera"]),
            "--bev-model", str(ck["bev"]), "--origin", "39.79,116.49", "-q",
            "--set", "grid.nx=400", "--set", "grid.ny=160", "--set", "grid.y_min=-8.0"]  # fmt: skip
    assert main(args) == 0
    files = sorted(p.name for p in out.iterdir())
    for f in ("map.geojson", "map_maptr.json", "map_v2x.json", "map.osm", "bev.png",
              "camera.png", "config.json", "summary.json", "evaluation.json"):  # fmt: skip
        assert f in files
    summ = json.loads((out / "summary.json").read_text())
    assert summ["frames"]["used"] == 3 and summ["modality"] == "fusion"
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["grid"]["nx"] == 400
    gj = json.loads((out / "map.geojson").read_text())
    assert gj["type"] == "FeatureCollection"
    # the page to inspect it (irujax view), with the sequence's ground truth as a layer
    assert {"view.html", "bev_intensity.png"} <= set(files) and "view.html" in summ["files"]
    page = embedded((out / "view.html").read_text())
    assert len(page["elements"]) == len(gj["features"]) and page["images"]["bev"]
    assert page["grid"]["nx"] == 400 and [r["kind"] for r in page["references"]] == ["gt"]
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(args) == 2  # exists, no --force
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_cli_bad_input_is_one_line(tmp_path):
    bad = tmp_path / "empty"
    bad.mkdir()
    r = subprocess.run([sys.executable, "-m", "irujax", "map", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def _break(dataset, tmp_path, pattern):
    import shutil

    root = tmp_path / "broken"
    shutil.copytree(dataset, root)
    for f in (root / "infrastructure-side").glob(pattern):
        f.write_bytes(f.read_bytes()[:40])  # truncated: unreadable
    return root


def _map(root):
    from irujax import io

    (seq,) = io.open_dataset(root)
    cfg = pipeline.PipelineConfig(grid=scene.GRID, chunk_size=2, point_bucket=4096)
    return mapping.map_sequence(seq, cfg, mapping.Networks(*scene.networks(seq.records[0].calibration)),
                                workers=2)  # fmt: skip


def test_unreadable_point_clouds_fall_back_to_inverse_perspective_mapping(dataset, tmp_path):
    smap = _map(_break(dataset, tmp_path, "velodyne/*.pcd"))
    assert smap.modality_used.startswith("camera (inverse perspective")
    assert any("inverse perspective" in n for n in smap.notes)
    assert len(smap.read.skipped) == 3
    divs = smap.vector_map.of_class(1)
    assert len(divs) >= 2 and all(e.source == "ipm" for e in smap.vector_map.elements)
    # the plane is the true road here (z = -1.7), so the dividers land where they are
    for e in divs:
        assert np.all(np.min(np.abs(e.xy[:, 1:2] - np.array(scene.DIVIDERS_Y)[None]), axis=1) < 0.3)


def test_unreadable_images_map_with_lidar_alone(dataset, tmp_path):
    smap = _map(_break(dataset, tmp_path, "image/*.jpg"))
    assert smap.modality_used == "lidar"
    assert any("LiDAR branch alone" in n for n in smap.notes)
    assert len(smap.vector_map.of_class(2)) == 1


@pytest.mark.parametrize("extra,field", [(["--modality", "lidar"], "--adapt"),
                                         (["--adapt-steps", "0"], "--adapt-steps"),
                                         (["--adapt-time-budget", "-1"], "--adapt-time-budget")])
def test_cli_adapt_flags_bad_input_is_one_line(dataset, tmp_path, capsys, extra, field):
    from irujax.cli import main

    out = tmp_path / "o"
    assert main(["map", str(dataset), "--out", str(out), "--adapt", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0] and not out.exists()


@pytest.mark.slow
def test_cli_map_adapt_writes_and_maps_with_the_adapted_network(dataset, tmp_path):
    """``map --adapt``: the camera network is fine-tuned on the site's frames first, written
    as OUT/adapted-camera/ (a checkpoint ``--camera-model`` takes, with its adaptation
    record), and the map is the map of that network: the same as mapping with
    ``--camera-model OUT/adapted-camera``."""
    from irujax import models
    from irujax.cli import main

    ck = _tiny_checkpoints(tmp_path)
    common = ["--bev-model", str(ck["bev"]), "-q", "--no-view", "--no-pictures",
              "--set", "grid.nx=400", "--set", "grid.ny=160", "--set", "grid.y_min=-8.0"]
    out = tmp_path / "adapted"
    assert main(["map", str(dataset), "--out", str(out), "--camera-model", str(ck["camera"]),
                 "--adapt", "--adapt-steps", "3", "--adapt-frames", "3", *common]) == 0
    model, meta = models.load(out / "adapted-camera")
    a = meta["adaptation"]
    assert a["steps"] == 3 and len(a["frames"]) == 3 and a["init_from"] == str(ck["camera"])
    assert a["command"].startswith(f"irujax map {dataset} --out {out}") and "--adapt" in a["command"]
    base, _ = models.load(ck["camera"])
    changed = [not np.array_equal(np.asarray(x), np.asarray(y)) for x, y in
               zip(jax.tree.leaves(nnx.state(model)), jax.tree.leaves(nnx.state(base)))]
    assert any(changed)  # it was trained
    summ = json.loads((out / "summary.json").read_text())
    assert any(n.startswith("camera network: adapted at") for n in summ["notes"])
    assert not [p for p in out.iterdir() if p.name.startswith(".adapt-")]  # no train state left
    again = tmp_path / "again"
    assert main(["map", str(dataset), "--out", str(again), "--camera-model",
                 str(out / "adapted-camera"), *common]) == 0
    assert (again / "map.geojson").read_bytes() == (out / "map.geojson").read_bytes()
