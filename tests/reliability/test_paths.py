"""Paths from ``data_info.json`` resolve inside the dataset root only (RELIABILITY.md, "Paths").

Rule (``irujax/io/dataset.py``): the *text* of a path never leaves the root: after
normalisation (``..``, ``.``, repeated ``/``, absolute paths) every referenced path must lie
under the dataset root, else the entry is a one-line error naming ``data_info.json`` and the
``[i].key`` field. Symbolic links in the file system are followed (relinked image folders are
the documented DAIR-V2X-C workflow); files that links lead outside the root are read but
reported in the sequence's warnings. Only regular files are read.
"""

import json
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from irujax.errors import DataFormatError, IrujaxError, MissingDataError
from irujax.io import index_dataset, load_frame
from tests.reliability.corpus import SIDE, base_dataset

PATH_EXAMPLES = 150
PATH_KEYS = ["image_path", "pointcloud_path", "calib_camera_intrinsic_path",
             "calib_virtuallidar_to_camera_path", "calib_virtuallidar_to_world_path"]


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    return base_dataset(tmp_path_factory.mktemp("paths") / "V2X-Seq-SPD")


@pytest.fixture
def root(template, tmp_path) -> Path:
    dest = tmp_path / "data" / "V2X-Seq-SPD"
    shutil.copytree(template, dest, symlinks=True)
    return dest


def _edit(root: Path, fn) -> None:
    info = root / SIDE / "data_info.json"
    entries = json.loads(info.read_text())
    fn(entries)
    info.write_text(json.dumps(entries))


def _inside(p: Path, root: Path) -> bool:
    return Path(os.path.normpath(p)).is_relative_to(root)


def _all_paths(idx) -> list[Path]:
    out = []
    for s in idx.sequences:
        for r in s.records:
            out += [r.image_path, r.pointcloud_path]
        if s.map_path is not None:
            out.append(s.map_path)
    return out


_SEGMENTS = st.sampled_from(["..", ".", "", "image", "velodyne", "calib", "camera_intrinsic",
                             "000001.jpg", "000001.pcd", "000001.json", SIDE, "maps",
                             "V2X-Seq-SPD", "data", "~", "%2e%2e", "..\\..", "...", " ..",
                             "etc", "hostname"])


@settings(max_examples=PATH_EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(segments=st.lists(_SEGMENTS, max_size=8), absolute=st.sampled_from(["no", "root", "/"]),
       entry=st.integers(0, 2), key=st.sampled_from(PATH_KEYS))
def test_random_paths_never_leave_the_root(root, template, segments, absolute, entry, key):
    rel = "/".join(segments)
    value = {"no": rel, "root": f"{root}/{rel}", "/": f"/{rel}"}[absolute]
    entries = json.loads((template / SIDE / "data_info.json").read_text())
    entries[entry][key] = value
    (root / SIDE / "data_info.json").write_text(json.dumps(entries))
    try:
        idx = index_dataset(root)
    except IrujaxError as err:
        assert "\n" not in str(err)
        if "outside the dataset root" in str(err):
            assert err.field == f"[{entry}].{key}" and err.path.name == "data_info.json"
        return
    for p in _all_paths(idx):
        assert _inside(p, root), (value, p)
        assert Path(os.path.realpath(p)).is_relative_to(Path(os.path.realpath(root)))
    assert not any("outside the dataset root" in w for s in idx.sequences for w in s.warnings)


@pytest.mark.parametrize("value", ["../../outside.jpg", "image/../../../outside.jpg",
                                   f"{SIDE}/../../outside.jpg", "/etc/hostname", "//etc/hostname",
                                   # a sibling whose name starts with the root's name
                                   "image/./../../../V2X-Seq-SPD-evil/000001.jpg"])
def test_escapes_are_errors_naming_the_entry(root, value):
    (root.parent / "outside.jpg").write_bytes((root / SIDE / "image" / "000001.jpg").read_bytes())
    (root.parent / "V2X-Seq-SPD-evil").mkdir()
    shutil.copy(root.parent / "outside.jpg", root.parent / "V2X-Seq-SPD-evil" / "000001.jpg")
    _edit(root, lambda e: e[1].__setitem__("image_path", value))
    with pytest.raises(DataFormatError) as e:
        index_dataset(root)
    assert e.value.field == "[1].image_path" and e.value.path == root / SIDE / "data_info.json"
    assert "outside the dataset root" in str(e.value)


def test_absolute_and_root_relative_paths_inside_are_accepted(root):
    image = root / SIDE / "image" / "000001.jpg"
    _edit(root, lambda e: (e[1].__setitem__("image_path", str(image)),
                           e[2].__setitem__("pointcloud_path",
                                            f"{SIDE}/velodyne/000002.pcd")))
    (seq,) = index_dataset(root).sequences
    assert seq.records[1].image_path == image
    assert seq.records[2].pointcloud_path == root / SIDE / "velodyne" / "000002.pcd"


def test_links_inside_the_root_are_followed_silently(root):
    side = root / SIDE
    os.replace(side / "image", root / "image-archive")
    os.symlink(root / "image-archive", side / "image")
    (seq,) = index_dataset(root).sequences
    assert not any("symbolic links" in w for w in seq.warnings)
    assert load_frame(seq.records[0]).image.shape == (48, 64, 3)


def test_link_to_a_folder_outside_is_followed_and_reported(root):
    side = root / SIDE
    outside = root.parent / "cooperative-vehicle-infrastructure-infrastructure-side-image"
    os.replace(side / "image", outside)
    os.symlink(outside, side / "image")
    (seq,) = index_dataset(root).sequences
    notes = [w for w in seq.warnings if "symbolic links" in w]
    assert len(notes) == 1 and "3 referenced file(s)" in notes[0] and str(outside) in notes[0]
    assert load_frame(seq.records[1]).image.shape == (48, 64, 3)


def test_root_reached_through_a_link_is_not_outside(root):
    link = root.parent / "alias"
    os.symlink(root, link)
    (seq,) = index_dataset(link).sequences
    assert not any("symbolic links" in w for w in seq.warnings)
    assert all(_inside(r.image_path, link) for r in seq.records)


@pytest.mark.parametrize("kind", ["loop", "dangling", "device", "directory"])
def test_unusable_link_targets_are_one_line_errors(root, kind):
    p = root / SIDE / "velodyne" / "000001.pcd"
    p.unlink()
    if kind == "loop":
        os.symlink(p, p)
    elif kind == "dangling":
        os.symlink(root / "nowhere.pcd", p)
    elif kind == "device":
        os.symlink("/dev/zero", p)
    else:
        os.symlink(root / SIDE / "image", p)
    with pytest.raises((MissingDataError, DataFormatError)) as e:
        index_dataset(root)
    assert e.value.path == p and e.value.field == "pointcloud_path"
    assert type(e.value) is (MissingDataError if kind in ("loop", "dangling") else DataFormatError)


@pytest.mark.parametrize("loc", ["../evil", "../../evil", "/tmp/evil", "maps/../../evil",
                                 "..", "evil/..", "yizhuang06/../../evil"])
def test_intersection_loc_cannot_name_a_map_outside(root, loc):
    (root.parent / "evil.json").write_text(json.dumps({"LANE": {}}))
    (root / "maps" / "evil.json").write_text(json.dumps({"LANE": {}}))
    _edit(root, lambda e: [x.__setitem__("intersection_loc", loc) for x in e])
    (seq,) = index_dataset(root).sequences
    assert seq.map_path is None
