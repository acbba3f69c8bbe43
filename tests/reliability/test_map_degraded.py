"""``irujax map`` (through ``irujax.cli.main``) on degraded sensors and awkward ``--out``s.

Degraded sensors: copies of the 4-frame hand-written dataset with images or point clouds
truncated or garbled. Frames or sensors that cannot be read are skipped and counted in
``summary.json``; the map is the map of what remains (checked against mapping a sequence in
which exactly those files are absent); a sequence without a usable camera maps with the
LiDAR branch alone and without usable point clouds with the camera alone (inverse
perspective mapping), and says so; what cannot map at all is a one-line error with nothing
written.

``--out``: never replaces anything without ``--force``, never a file, never the dataset or
any input of the run (even with ``--force``), and follows a symbolic link.
"""

import dataclasses
import json
import os
import shutil
import stat
from pathlib import Path

import jax
import numpy as np
import pytest

from irujax import atomic, io, mapping, pipeline
from irujax.cli import main
from irujax.config import apply_overrides
from tests.reliability.conftest import GRID_FLAGS, map_args, snapshot

SIDE = "infrastructure-side"


def _copy(dataset: Path, dst: Path) -> Path:
    shutil.copytree(dataset, dst)
    return dst


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:40])


def garble(path: Path) -> None:
    """The first 200 bytes (PCD header / JPEG markers) replaced by seeded noise."""
    data = bytearray(path.read_bytes())
    data[:200] = np.random.default_rng(7).integers(0, 256, 200, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


def image(root: Path, k: int) -> Path:
    return root / SIDE / "image" / f"{k:06d}.jpg"


def cloud(root: Path, k: int) -> Path:
    return root / SIDE / "velodyne" / f"{k:06d}.pcd"


def cli(args: list[str], capsys) -> tuple[int, str, str]:
    rc = main(args)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(rc: int, out: str, err: str, *needles: str) -> None:
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("irujax: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


# -- the same sequence mapped in process, with the broken files absent -----------------------


@pytest.fixture(scope="module")
def nets_and_cfg(tiny_checkpoints):
    cfg = apply_overrides(pipeline.PipelineConfig(), GRID_FLAGS[1::2])
    return mapping.load_networks(cfg, tiny_checkpoints["camera"], tiny_checkpoints["bev"]), cfg


def _state(smap) -> dict:
    s = jax.device_get(smap.result.state)
    return {k: np.asarray(v) for k, v in s._asdict().items()}


def test_broken_frames_are_skipped_counted_and_the_rest_mapped(map_dataset, tiny_checkpoints,
                                                               nets_and_cfg, tmp_path, capsys):
    root = _copy(map_dataset, tmp_path / "data")
    truncate(image(root, 1))   # frame 1: no image
    garble(cloud(root, 2))     # frame 2: no point cloud
    truncate(image(root, 3))   # frame 3: nothing usable
    truncate(cloud(root, 3))
    out = tmp_path / "out"
    out.mkdir()  # an existing *empty* --out is used without --force
    old_umask = os.umask(0o022)
    try:
        rc, stdout, err = cli(map_args(root, out, tiny_checkpoints, "-q"), capsys)
    finally:
        os.umask(old_umask)
    assert (rc, stdout, err) == (0, "", "")
    s = summary(out)
    f = s["frames"]
    assert s["modality"] == "fusion"
    assert (f["paired"], f["used"], f["without_image"], f["without_points"]) == (4, 3, 1, 1)
    named = [image(root, 1), cloud(root, 2), image(root, 3), cloud(root, 3)]
    assert len(f["skipped"]) == 4
    for p in named:  # every unreadable file named, once
        assert sum(str(p) in line for line in f["skipped"]) == 1, (p, f["skipped"])
    assert any("4 frame(s) or sensor files skipped" in n for n in s["notes"])
    assert {"camera.png", "bev.png", "map.geojson"} <= set(s["files"])
    # outputs get the permissions of files made with open()/mkdir under the umask
    for p in [out, *out.iterdir()]:
        mode = stat.S_IMODE(p.stat().st_mode)
        assert mode == (0o755 if p.is_dir() else 0o644), (p, oct(mode))

    # the map is exactly that of the sequence with those files absent
    nets, cfg = nets_and_cfg
    (damaged,) = io.open_dataset(root)
    recs = damaged.records
    absent = dataclasses.replace(damaged, records=(
        recs[0],
        dataclasses.replace(recs[1], image_path=None),
        dataclasses.replace(recs[2], pointcloud_path=None),
    ))
    a = mapping.map_sequence(damaged, cfg, nets)
    b = mapping.map_sequence(absent, cfg, nets)
    assert b.read.skipped == [] and b.result.frames_used == 3
    sa, sb = _state(a), _state(b)
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)
    assert [e.points.tolist() for e in a.vector_map.elements] == \
        [e.points.tolist() for e in b.vector_map.elements]


def test_no_readable_image_maps_with_lidar_alone_and_says_so(map_dataset, tiny_checkpoints,
                                                             tmp_path, capsys):
    root = _copy(map_dataset, tmp_path / "data")
    for k in range(4):
        (truncate if k % 2 else garble)(image(root, k))
    # --out is a symbolic link to an earlier output: --force replaces what it leads to
    earlier = tmp_path / "earlier"
    with atomic.output_directory(earlier, marker=True) as tmp:  # an earlier irujax output
        (tmp / "old.txt").write_text("old")
    link = tmp_path / "out"
    link.symlink_to(earlier, target_is_directory=True)
    rc, stdout, err = cli(map_args(root, link, tiny_checkpoints, "-q", "--force"), capsys)
    assert (rc, stdout, err) == (0, "", "")
    assert link.is_symlink() and Path(os.readlink(link)) == earlier
    assert not (earlier / "old.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "earlier", "out"]
    s = summary(earlier)
    assert s["modality"] == "lidar" and s["frames"]["without_image"] == 4
    assert s["frames"]["used"] == 4 and len(s["frames"]["skipped"]) == 4
    assert any("LiDAR branch alone" in n for n in s["notes"])
    assert "camera.png" not in s["files"]
    assert json.loads((earlier / "config.json").read_text())["modality"] == "lidar"
    # the same map as the LiDAR modality on the intact data
    ref = tmp_path / "lidar"
    rc, _, _ = cli(map_args(map_dataset, ref, tiny_checkpoints, "-q", "--modality", "lidar"),
                   capsys)
    assert rc == 0
    # every export and picture, byte for byte; the maps' own metadata says "lidar" too
    for name in ("map.geojson", "map_maptr.json", "map_v2x.json", "map.osm", "config.json",
                 "bev.png"):
        assert (earlier / name).read_bytes() == (ref / name).read_bytes(), name


def test_no_readable_point_cloud_maps_with_the_camera_by_ipm(map_dataset, tiny_checkpoints,
                                                             tmp_path, capsys):
    root = _copy(map_dataset, tmp_path / "data")
    for k in range(4):
        (garble if k % 2 else truncate)(cloud(root, k))
    out = tmp_path / "out"
    rc, stdout, err = cli(map_args(root, out, tiny_checkpoints, "-q"), capsys)
    assert (rc, stdout, err) == (0, "", "")
    s = summary(out)
    assert s["modality"] == "camera (inverse perspective mapping)"
    assert s["frames"]["without_points"] == 4 and s["frames"]["used"] == 4
    assert any("inverse perspective" in n for n in s["notes"])
    gj = json.loads((out / "map.geojson").read_text())
    assert gj["features"] and {f["properties"]["source"] for f in gj["features"]} == {"ipm"}


@pytest.mark.parametrize("modality,broken,needle", [
    ("fusion", "both", "no frame of the sequence could be read"),
    ("lidar", "clouds", "no frame of the sequence could be read"),
    ("camera", "images", "no camera image could be read"),
])
def test_nothing_usable_is_one_line_and_writes_nothing(modality, broken, needle, map_dataset,
                                                       tiny_checkpoints, tmp_path, capsys):
    root = _copy(map_dataset, tmp_path / "data")
    for k in range(4):
        if broken in ("both", "images"):
            truncate(image(root, k))
        if broken in ("both", "clouds"):
            truncate(cloud(root, k))
    before = snapshot(tmp_path)
    out = tmp_path / "new" / "out"
    rc, stdout, err = cli(map_args(root, out, tiny_checkpoints, "-q", "--modality", modality),
                          capsys)
    assert_one_line_error(rc, stdout, err, str(root / SIDE), needle)
    assert snapshot(tmp_path) == before  # no out, no .partial, no new/ folder


def test_deleted_file_is_a_one_line_error_for_info(map_dataset, tmp_path, capsys):
    """``irujax info`` checks a dataset strictly: a deleted frame file is named in one line
    (mapping, below, goes on without it)."""
    root = _copy(map_dataset, tmp_path / "data")
    image(root, 2).unlink()
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["info", str(root)], capsys)
    assert_one_line_error(rc, stdout, err, str(image(root, 2)), "image_path", "missing")
    assert snapshot(tmp_path) == before


def test_deleted_files_are_skipped_and_counted(map_dataset, tiny_checkpoints, tmp_path, capsys):
    root = _copy(map_dataset, tmp_path / "data")
    image(root, 1).unlink()
    cloud(root, 2).unlink()
    out = tmp_path / "out"
    rc, _, err = cli(map_args(root, out, tiny_checkpoints, "-q"), capsys)
    assert rc == 0, err
    f = summary(out)["frames"]
    assert (f["used"], f["without_image"], f["without_points"]) == (4, 1, 1)


def test_data_info_path_outside_the_root_is_refused(map_dataset, tiny_checkpoints, tmp_path,
                                                    capsys):
    root = _copy(map_dataset, tmp_path / "data")
    info = root / SIDE / "data_info.json"
    doc = json.loads(info.read_text())
    shutil.copy(image(root, 1), tmp_path / "elsewhere.jpg")
    doc[1]["image_path"] = "../../elsewhere.jpg"
    info.write_text(json.dumps(doc))
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(root, tmp_path / "out", tiny_checkpoints, "-q"), capsys)
    assert_one_line_error(rc, stdout, err, "data_info.json", "[1].image_path")
    assert snapshot(tmp_path) == before


# -- --out ------------------------------------------------------------------------------------


def test_existing_output_is_not_replaced_without_force(map_dataset, tiny_checkpoints, tmp_path,
                                                       capsys):
    out = tmp_path / "out"
    with atomic.output_directory(out, marker=True) as tmp:  # an earlier irujax output
        (tmp / "map.geojson").write_text("the user's earlier map\n")
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(map_dataset, out, tiny_checkpoints, "-q"), capsys)
    assert_one_line_error(rc, stdout, err, str(out), "--out", "pass --force")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("force", [False, True], ids=["plain", "force"])
def test_output_that_is_a_file_is_never_replaced(force, map_dataset, tiny_checkpoints, tmp_path,
                                                 capsys):
    out = tmp_path / "notes.txt"
    out.write_text("not an output directory\n")
    before = snapshot(tmp_path)
    extra = ["--force"] if force else []
    rc, stdout, err = cli(map_args(map_dataset, out, tiny_checkpoints, "-q", *extra), capsys)
    assert_one_line_error(rc, stdout, err, str(out), "--out", "not a directory")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("where", ["root", "side", "maps", "images", "parent", "checkpoint",
                                   "link-to-root"])
def test_output_overlapping_the_inputs_is_refused_even_with_force(where, map_dataset,
                                                                  tiny_checkpoints, tmp_path,
                                                                  capsys):
    """``--out DATA --force`` used to replace the whole dataset with the map, ``--out
    DATA/maps --force`` the ground-truth maps (after reading them)."""
    root = _copy(map_dataset, tmp_path / "data" / "spd")
    ck = {k: shutil.copytree(v, tmp_path / "ck" / k) for k, v in tiny_checkpoints.items()}
    (tmp_path / "link").symlink_to(root, target_is_directory=True)
    out = {"root": root, "side": root / SIDE, "maps": root / "maps",
           "images": root / SIDE / "image", "parent": tmp_path / "data",
           "checkpoint": tmp_path / "ck", "link-to-root": tmp_path / "link"}[where]
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(root, out, ck, "-q", "--force"), capsys)
    assert_one_line_error(rc, stdout, err, "--out")
    assert snapshot(tmp_path) == before


def test_output_next_to_the_dataset_is_fine(map_dataset, tiny_checkpoints, tmp_path, capsys):
    """A sibling whose name starts like the dataset's is not inside it."""
    root = _copy(map_dataset, tmp_path / "spd")
    out = tmp_path / "spd-maps"
    rc, _, err = cli(map_args(root, out, tiny_checkpoints, "-q", "--no-pictures"), capsys)
    assert rc == 0, err
    assert summary(out)["frames"]["used"] == 4


@pytest.mark.skipif(os.geteuid() == 0, reason="running as root: permission bits do not stop "
                    "root, so a read-only parent cannot be tested here")
def test_read_only_parent_is_one_line(map_dataset, tiny_checkpoints, tmp_path, capsys):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o555)
    try:
        rc, stdout, err = cli(map_args(map_dataset, parent / "out", tiny_checkpoints, "-q"),
                              capsys)
        assert_one_line_error(rc, stdout, err, "--out")
        assert list(parent.iterdir()) == []
    finally:
        parent.chmod(0o755)


def test_unwritable_parent_is_one_line_even_as_root(map_dataset, tiny_checkpoints, tmp_path,
                                                    capsys, monkeypatch):
    """The same path as above, with the OSError a non-root user would get simulated."""
    from irujax import atomic

    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(atomic.tempfile, "mkdtemp", refuse)
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(map_dataset, tmp_path / "a" / "out", tiny_checkpoints, "-q"),
                          capsys)
    assert_one_line_error(rc, stdout, err, "--out", "Permission denied")
    assert snapshot(tmp_path) == before  # a/ created for it, and removed again
