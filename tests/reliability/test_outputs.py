"""Issue 20, data loss and escape: no write outside ``--out``, no input replaced, ``--force``
only over what irujax wrote, an unwritable ``--out`` found before the work.

Every test here failed on the code before the fix (each says how) and compares SHA-256
snapshots of the whole test directory, so that anything created, changed or removed where
it should not be shows up.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from irujax import atomic, export
from irujax.cli import main
from irujax.io.names import sequence_dirname
from irujax.errors import DataFormatError, OutputExistsError
from irujax.io import index_dataset
from irujax.io.names import MAX_NAME_CHARS, component_problem, safe_component
from irujax.types import FRAME_LIDAR, MapClass, MapElement, VectorMap
from tests.reliability.conftest import map_args, snapshot
from tests.reliability.test_map_degraded import assert_one_line_error, cli

SIDE = "infrastructure-side"


def _copy(dataset: Path, dst: Path) -> Path:
    shutil.copytree(dataset, dst)
    return dst


def _edit_info(root: Path, fn) -> None:
    p = root / SIDE / "data_info.json"
    entries = json.loads(p.read_text())
    fn(entries)
    p.write_text(json.dumps(entries))


def _write_map(path: Path, dx: float = 0.0) -> Path:
    """A two-element sensor-frame GeoJSON map (``dx`` moves the stop line)."""
    elements = (
        MapElement(MapClass.LANE_DIVIDER, np.array([[20.0, -3.0], [50.0, -3.0]]),
                   element_id="d1"),
        MapElement(MapClass.STOP_LINE, np.array([[52.0 + dx, -6.0], [52.0 + dx, 0.0]]),
                   element_id="s1"),
    )
    export.write_geojson(path, VectorMap(elements, frame=FRAME_LIDAR))
    return path


# -- names from the data that become path components -----------------------------------------

HOSTILE = ["/var/data/victim", "../../x", "..", ".", "a/../../b", "a\\b", "x\x00y",
           "tab\there", "v" * 300, ""]


@pytest.mark.parametrize("name", HOSTILE + ["ok name", "-rf", ".hidden", "é"])
def test_output_folder_names_stay_one_component(name, tmp_path):
    """``sequence_dirname`` joined ``intersection_sequence`` unchecked: ``tmp / "/var/x"`` is
    ``/var/x``, and ``tmp / "../../x"`` two levels up."""
    seq = type("Seq", (), {"intersection": "", "sequence_id": name})()
    got = sequence_dirname(seq)
    assert component_problem(got) is None and got[0] not in ".-"
    assert (tmp_path / got).parent == tmp_path and len(got) <= MAX_NAME_CHARS
    assert safe_component("yizhuang06_0007") == "yizhuang06_0007"  # plain names unchanged
    others = {sequence_dirname(type("Seq", (), {"intersection": "", "sequence_id": n})())
              for n in HOSTILE + ["ok name", "ok_name"] if n != name}
    assert got not in others  # distinct names never share a folder


@pytest.mark.parametrize("key,value", [
    ("sequence_id", "/var/data/victim"), ("sequence_id", "../../x"), ("sequence_id", ".."),
    ("sequence_id", "s\x00"), ("sequence_id", "s" * 200),
    ("frame_id", "../000001"), ("frame_id", "/etc/passwd"), ("frame_id", "a\\b"),
])
def test_path_like_ids_are_refused_by_the_reader(map_dataset, tmp_path, key, value):
    root = _copy(map_dataset, tmp_path / "spd")
    _edit_info(root, lambda e: [x.__setitem__(key, value) for x in e])
    before = snapshot(tmp_path)
    with pytest.raises(DataFormatError) as e:
        index_dataset(root)
    assert f"data_info.json: [0].{key}: " in str(e.value) and "plain name" in str(e.value)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("sequence_id", ["/VICTIM", "../../x"])
def test_map_never_writes_outside_out(map_dataset, tiny_checkpoints, tmp_path, capsys,
                                      sequence_id):
    """Issue 20: an absolute or ``../../x`` sequence_id made ``irujax map`` overwrite a
    ``map.geojson`` outside ``--out`` (without ``--force``), create a folder two levels up
    and leave ``--out`` empty. Two sequences, so that each goes to ``OUT/<name>/``."""
    root = _copy(map_dataset, tmp_path / "data" / "spd")
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "map.geojson").write_text("the user's map\n")
    target = str(victim) if sequence_id == "/VICTIM" else sequence_id

    def two_sequences(entries):
        for k, e in enumerate(entries):
            e["sequence_id"] = target if k < 2 else "0043"
    _edit_info(root, two_sequences)
    out = tmp_path / "a" / "b" / "out"
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(root, out, tiny_checkpoints, "-q"), capsys)
    assert_one_line_error(rc, stdout, err, "data_info.json", "[0].sequence_id", "plain name")
    assert snapshot(tmp_path) == before


def test_map_maps_odd_intersection_names_into_safe_folders(map_dataset, tiny_checkpoints,
                                                           tmp_path, capsys):
    """An intersection name with ``../`` (read as a name: it only finds no map) still names a
    folder inside ``--out``; the summary keeps the original names and says where it went."""
    root = _copy(map_dataset, tmp_path / "data" / "spd")

    def odd(entries):
        for k, e in enumerate(entries):
            e["intersection_loc"] = "../../escaped"
            e["sequence_id"] = "0042" if k < 2 else "0043"
    _edit_info(root, odd)
    out = tmp_path / "a" / "out"
    before = snapshot(tmp_path / "data")
    rc, _, err = cli(map_args(root, out, tiny_checkpoints, "-q", "--no-pictures", "--frames",
                              "1"), capsys)
    assert rc == 0, err
    assert snapshot(tmp_path / "data") == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "data"]
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["out"]
    folders = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert len(folders) == 2 and all(component_problem(f) is None for f in folders)
    for f in folders:
        summ = json.loads((out / f / "summary.json").read_text())
        assert summ["intersection"] == "../../escaped"
        assert any(f"written to the folder {f!r}" in n for n in summ["notes"]), summ["notes"]


# -- --force replaces only what irujax wrote --------------------------------------------------


def test_output_directory_marker_rules(tmp_path):
    out = tmp_path / "out"
    with atomic.output_directory(out, marker=True) as tmp:
        (tmp / "a.txt").write_text("a")
    assert atomic.is_irujax_output(out)
    assert sorted(p.name for p in out.iterdir()) == [atomic.MARKER, "a.txt"]
    with atomic.output_directory(out, force=True, marker=True) as tmp:  # irujax's: replaced
        (tmp / "b.txt").write_text("b")
    assert sorted(p.name for p in out.iterdir()) == [atomic.MARKER, "b.txt"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    before = snapshot(tmp_path)
    for force in (False, True):
        with pytest.raises(OutputExistsError, match="did not write"):
            with atomic.output_directory(mine, force=force, marker=True):
                pass
    assert snapshot(tmp_path) == before
    (tmp_path / "empty").mkdir()  # an empty directory holds nothing to lose
    with atomic.output_directory(tmp_path / "empty", marker=True) as tmp:
        (tmp / "c.txt").write_text("c")
    assert atomic.is_irujax_output(tmp_path / "empty")


def test_map_force_does_not_replace_a_folder_irujax_did_not_write(map_dataset, tiny_checkpoints,
                                                                  tmp_path, capsys):
    """``--force`` used to replace any directory, e.g. ``--out ~/Documents``."""
    out = tmp_path / "Documents"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(map_dataset, out, tiny_checkpoints, "-q", "--force"), capsys)
    assert_one_line_error(rc, stdout, err, str(out), "--out", "did not write", atomic.MARKER)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("command", ["simulate", "demo", "profile", "diff"])
def test_other_commands_force_only_over_their_own_output(command, map_dataset, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    old, new = _write_map(tmp_path / "old.geojson"), _write_map(tmp_path / "new.geojson", 2.0)
    argv = {
        "simulate": ["simulate", "--out", str(out), "--seed", "1", "--frames", "1",
                     "--image-size", "64x48"],
        "demo": ["demo", "--out", str(out), "--frames", "1"],
        "profile": ["profile", str(map_dataset), "--out", str(out), "--frames", "1"],
        "diff": ["diff", str(old), str(new), "--out", str(out)],
    }[command]
    before = snapshot(tmp_path)
    rc, stdout, err = cli(argv + ["--force", "-q"], capsys)
    assert rc == 2 and "did not write" in err and err.count("\n") == 1, err
    assert snapshot(tmp_path) == before


# -- no command replaces one of its inputs -----------------------------------------------------


@pytest.mark.parametrize("which", ["old", "new", "both"])
def test_diff_out_holding_an_input_is_refused_even_with_force(tmp_path, capsys, which):
    """Issue 20: ``irujax diff OLD NEW --out DIR --force``, DIR holding NEW, replaced the
    whole directory, inputs included."""
    d = tmp_path / "maps"
    d.mkdir()
    old = _write_map((d if which in ("old", "both") else tmp_path) / "old.geojson")
    new = _write_map((d if which in ("new", "both") else tmp_path) / "new.geojson", 2.0)
    with atomic.output_directory(d / "x", marker=True):  # an irujax output there as well
        pass
    # even marked as irujax's own, a folder holding an input is not replaced
    atomic.write_text(d / atomic.MARKER, "")
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["diff", str(old), str(new), "--out", str(d), "--force"], capsys)
    assert_one_line_error(rc, stdout, err, "--out", "contains an input")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("which", ["pred", "gt", "pose"])
def test_eval_out_over_an_input_is_refused_even_with_force(tmp_path, capsys, which):
    """Issue 20: ``irujax eval PRED GT --out PRED --force`` overwrote the predicted map."""
    pred, gt = _write_map(tmp_path / "pred.geojson"), _write_map(tmp_path / "gt.geojson", 1.0)
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps({"rotation": np.eye(3).tolist(), "translation": [0, 0, 0]}))
    out = {"pred": pred, "gt": gt, "pose": pose}[which]
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["eval", str(pred), str(gt), "--out", str(out), "--force",
                           "--T-world-lidar", str(pose)], capsys)
    assert_one_line_error(rc, stdout, err, "--out", "is an input")
    assert snapshot(tmp_path) == before
    link = tmp_path / "link.geojson"  # through a link, too
    link.symlink_to(pred)
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["eval", str(pred), str(gt), "--out", str(link), "--force"], capsys)
    assert_one_line_error(rc, stdout, err, "--out", "is an input")
    assert snapshot(tmp_path) == before


def test_eval_out_inside_the_sequence_dataset_is_refused(map_dataset, tmp_path, capsys):
    pred, gt = _write_map(tmp_path / "pred.geojson"), _write_map(tmp_path / "gt.geojson", 1.0)
    root = _copy(map_dataset, tmp_path / "spd")
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["eval", str(pred), str(gt), "--sequence", str(root), "--out",
                           str(root / "maps" / "handmade01.json"), "--force"], capsys)
    assert_one_line_error(rc, stdout, err, "--out", "is inside the input")
    assert snapshot(tmp_path) == before


def test_map_many_out_inside_previous_is_refused(tmp_path, capsys):
    """``--out`` inside ``--previous`` would write into (and with --force replace folders of)
    the earlier output it compares against; only ``--out == --previous`` was refused."""
    prev = tmp_path / "maps-2026-06"
    prev.mkdir()
    (prev / "manifest.json").write_text("{}")
    data = tmp_path / "data"
    (data / "a").mkdir(parents=True)
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["map-many", str(data), "--out", str(prev / "new"), "--previous",
                           str(prev), "-q"], capsys)
    assert rc == 2 and "--out" in err and err.count("\n") == 1, err
    assert snapshot(tmp_path) == before


# -- an unwritable --out is found before the work ----------------------------------------------


def _blocked(tmp_path: Path) -> Path:
    """An --out that cannot be created whoever runs the test (root included): its parent is
    a regular file."""
    (tmp_path / "file").write_text("x")
    return tmp_path / "file" / "out"


def test_diff_finds_an_unwritable_out_before_reading_the_maps(tmp_path, capsys):
    """The maps were read and compared first; a missing OLD shows which comes first."""
    new = _write_map(tmp_path / "new.geojson")
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["diff", str(tmp_path / "missing.geojson"), str(new), "--out",
                           str(_blocked(tmp_path))], capsys)
    assert_one_line_error(rc, stdout, err, "--out")
    assert "missing.geojson" not in err


def test_eval_finds_an_unwritable_out_before_the_work(tmp_path, capsys):
    """The evaluation ran, then ``open`` raised NotADirectoryError with a traceback."""
    pred, gt = _write_map(tmp_path / "pred.geojson"), _write_map(tmp_path / "gt.geojson", 1.0)
    blocked = _blocked(tmp_path) / "r.json"
    rc, stdout, err = cli(["eval", str(pred), str(gt), "--out", str(blocked)], capsys)
    assert_one_line_error(rc, stdout, err, "--out", "not a directory")
    (tmp_path / "dir").mkdir()  # IsADirectoryError traceback after the work
    rc, stdout, err = cli(["eval", str(pred), str(gt), "--out", str(tmp_path / "dir")], capsys)
    assert_one_line_error(rc, stdout, err, "--out", "not a regular file")


@pytest.mark.parametrize("command", ["map", "map-many", "profile"])
def test_mapping_commands_find_an_unwritable_out_before_reading(command, tmp_path, capsys):
    """A missing dataset shows that --out is checked first (it was checked after reading
    every data_info.json, calibration and image header)."""
    argv = [command, str(tmp_path / "no-such-data"), "--out", str(_blocked(tmp_path)), "-q"]
    rc, stdout, err = cli(argv, capsys)
    assert_one_line_error(rc, stdout, err, "--out", "not a directory")


def test_check_writable_leaves_nothing_behind(tmp_path):
    atomic.check_writable(tmp_path / "x" / "y")
    assert list(tmp_path.iterdir()) == []
