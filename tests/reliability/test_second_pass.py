"""Issue 20, the rest of the second pass: tracebacks that became one-line errors, silent passes
that became notes or errors, and bounded memory on hostile sizes (the data-loss cases are in
``test_outputs.py``, the reader cases in ``corpus.py``).

Each test failed on the code before the fix: a traceback (an exception out of
``irujax.cli.main``), a message that named the wrong thing, a note that was missing, or a
memory peak of the file's size.
"""

import json
import shutil
import textwrap
import tracemalloc
from pathlib import Path

import cv2
import numpy as np
import pytest

from irujax.metrics.rasterize import MAX_CANVAS_PIXELS, Patch, canvas_shape
from irujax import export
from irujax.io import reader
from irujax.errors import CalibrationError, DataFormatError, IrujaxError
from irujax.io import index_dataset, pcd, read_calibration, read_pcd
from irujax.io.calib import distortion_shift_px
from irujax.types import FRAME_LIDAR, MapClass, MapElement, VectorMap
from tests.io.builders import cloud, pcd_bytes
from tests.reliability.conftest import map_args, snapshot
from tests.reliability.corpus import INTRINSIC, TO_CAMERA, TO_WORLD, base_dataset
from tests.reliability.test_map_degraded import assert_one_line_error, cli

SIDE = "infrastructure-side"
ORIGIN = ("--origin-latlon", "39.79,116.49")


def _copy(dataset: Path, dst: Path) -> Path:
    shutil.copytree(dataset, dst)
    return dst


def _map(path: Path, *elements: MapElement) -> Path:
    vm = VectorMap(elements or (
        MapElement(MapClass.LANE_DIVIDER, np.array([[20.0, -3.0], [50.0, -3.0]]), element_id="d1"),
        MapElement(MapClass.STOP_LINE, np.array([[52.0, -6.0], [52.0, 0.0]]), element_id="s1"),
    ), frame=FRAME_LIDAR)
    if path.suffix == ".osm":
        export.write_lanelet2_osm(path, vm, origin_latlon=(39.79, 116.49))
    else:
        export.write_geojson(path, vm)
    return path


# -- tracebacks -> one-line errors --------------------------------------------------------------


@pytest.mark.parametrize("name,text,says", [
    ("raises.py", "raise RuntimeError('no such option')\n",
     "loading it raised RuntimeError at line 1: no such option"),
    ("get_config.py", "def get_config():\n    return 1 / 0\n",
     "get_config() raised ZeroDivisionError at line 2: division by zero"),
    ("syntax.py", "def get_config(:\n", "loading it raised SyntaxError at line 1"),
    ("exits.py", "import sys\nsys.exit(3)\n", "loading it raised SystemExit at line 2: 3"),
    ("imports.py", "import no_such_module_here\n", "raised ModuleNotFoundError at line 1"),
    ("config.txt", "def get_config():\n    raise KeyError('grid')\n",
     "get_config() raised KeyError at line 2: 'grid'"),
])
def test_config_file_that_raises_is_one_line(name, text, says, map_dataset, tmp_path, capsys):
    """A ``--config`` file that raised gave the user's traceback (and a ``.txt`` name an
    AttributeError from importlib)."""
    cfg = tmp_path / name
    cfg.write_text(text)
    before = snapshot(tmp_path)
    rc, stdout, err = cli(["map", str(map_dataset), "--out", str(tmp_path / "out"), "--config",
                           str(cfg), "-q"], capsys)
    assert_one_line_error(rc, stdout, err, f"{cfg}: --config: ", says)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("how", ["truncated", "not-xml", "wrong-root"])
@pytest.mark.parametrize("command", ["eval", "diff"])
def test_broken_lanelet2_osm_is_one_line(command, how, tmp_path, capsys):
    """A truncated Lanelet2 OSM raised lanelet2's RuntimeError (a traceback); a non-XML one
    was reported as "invalid JSON"."""
    good = _map(tmp_path / "good.osm")
    bad = tmp_path / "bad.osm"
    data = good.read_bytes()
    bad.write_bytes({"truncated": data[: len(data) // 2], "not-xml": b"garbage, not xml\n",
                     "wrong-root": b'<?xml version="1.0"?>\n<kml><osm/></kml>\n'}[how])
    argv = [command, str(bad), str(good), *ORIGIN]
    rc, stdout, err = cli(argv, capsys)
    assert_one_line_error(rc, stdout, err, f"{bad}: osm: not valid OSM XML")


def test_valid_lanelet2_osm_still_reads(tmp_path):
    m = export.read_map(_map(tmp_path / "m.osm"), origin_latlon=(39.79, 116.49))
    assert sorted(e.element_id for e in m.elements) == ["d1", "s1"]


def test_canvas_size_is_checked_before_anything_is_allocated():
    """A 3 km patch at 0.15 m (4e8 px) took 49 s and 7.3 GB; it was simply computed."""
    assert canvas_shape(Patch(40.0, 0.0, 60.0, 60.0), 0.15) == (400, 400)
    assert canvas_shape(Patch(0.0, 0.0, 750.0, 750.0), 0.15) == (5000, 5000)  # the limit itself
    assert 5000 * 5000 == MAX_CANVAS_PIXELS
    for patch, res in ((Patch(1500.0, 0.0, 3000.0, 3000.0), 0.15), (Patch(0.0, 0.0, 60.0, 60.0), 1e-300),
                       (Patch(0.0, 0.0, 1e300, 1e300), 1.0), (Patch(0.0, 0.0, 750.15, 750.0), 0.15)):
        with pytest.raises(ValueError, match="canvas, more than"):
            canvas_shape(patch, res)


@pytest.mark.parametrize("command", ["eval", "diff"])
@pytest.mark.parametrize("flags", [["--patch", "1500,0,3000,3000"],
                                   ["--resolution", "1e-300"]])
def test_huge_patch_is_refused_before_the_maps_are_read(command, flags, tmp_path, capsys):
    """The missing map shows that the canvas is checked first."""
    gt = _map(tmp_path / "gt.geojson")
    rc, stdout, err = cli([command, str(tmp_path / "missing.geojson"), str(gt), *flags], capsys)
    assert_one_line_error(rc, stdout, err, "--patch: ", "canvas, more than")


# -- silent passes -> notes or errors -----------------------------------------------------------


@pytest.mark.parametrize("setting,field", [
    ("grid.cell=1e-9", "grid.cell"), ("grid.cell=0.001", "grid.cell"),
    ("grid.x_min=5000", "grid.x_min/grid.y_min"), ("grid.nx=200000", "grid.nx/grid.ny"),
])
def test_settings_that_make_the_map_empty_are_refused(setting, field, map_dataset,
                                                      tiny_checkpoints, tmp_path, capsys):
    """``--set grid.cell=1e-9`` mapped a 0.6 µm grid (no point in it) and wrote an empty map
    in silence; the other two are empty by construction too, or cannot be held."""
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(map_dataset, tmp_path / "out", tiny_checkpoints, "-q",
                                   "--set", setting), capsys)
    assert_one_line_error(rc, stdout, err, f"irujax: error: {field}: ")
    assert snapshot(tmp_path) == before


def _sensor_cloud(points: np.ndarray) -> bytes:
    p = np.asarray(points, np.float32)
    return pcd_bytes({"x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                      "intensity": np.full(len(p), 0.5, np.float32)}, data="binary")


def test_frames_at_the_origin_or_without_ground_are_skipped_and_said(map_dataset,
                                                                    tiny_checkpoints, tmp_path,
                                                                    capsys):
    """Frame 1's cloud is all (0, 0, 0); frame 2's is a wall (no plane within 15° of level).
    Both were mapped as frames, silently adding nothing. Now the first is unreadable, the
    second has no ground plane: both are counted as skipped, with notes."""
    root = _copy(map_dataset, tmp_path / "data")
    velodyne = root / SIDE / "velodyne"
    (velodyne / "000001.pcd").write_bytes(_sensor_cloud(np.zeros((500, 3))))
    rng = np.random.default_rng(0)
    wall = np.c_[np.full(2000, 30.0), rng.uniform(-8, 8, 2000), rng.uniform(-1.7, 3.0, 2000)]
    (velodyne / "000002.pcd").write_bytes(_sensor_cloud(wall))
    out = tmp_path / "out"
    rc, _, err = cli(map_args(root, out, tiny_checkpoints, "-q", "--no-pictures"), capsys)
    assert rc == 0, err
    s = json.loads((out / "summary.json").read_text())
    f = s["frames"]
    # frame 1's image goes on by inverse perspective mapping (as with any unreadable cloud);
    # frame 2 is dropped; the counts still add up
    d = f["dropped"]
    assert (f["selected"], f["used"], d["unreadable"], d["no_ground_plane"]) == (4, 3, 0, 1)
    assert (f["pointclouds_used"], f["images_by_ipm"], f["images_on_lidar_ground"]) == (2, 1, 2)
    assert f["used"] == f["pointclouds_used"] + f["images_by_ipm"]
    assert f["images_used"] == f["images_on_lidar_ground"] + f["images_by_ipm"]
    assert any("000001.pcd" in x and "(0, 0, 0)" in x for x in f["skipped"]), f["skipped"]
    assert "frame 000002: no ground plane found" in f["skipped"]
    assert any(n.startswith("1 frame(s) gave no ground plane (000002; ") for n in s["notes"])


def test_every_frame_without_ground_is_an_error(map_dataset, tiny_checkpoints, tmp_path,
                                                capsys):
    root = _copy(map_dataset, tmp_path / "data")
    rng = np.random.default_rng(0)
    for k in range(4):
        wall = np.c_[np.full(500, 30.0), rng.uniform(-8, 8, 500), rng.uniform(-1.7, 3, 500)]
        (root / SIDE / "velodyne" / f"{k:06d}.pcd").write_bytes(_sensor_cloud(wall))
    before = snapshot(tmp_path)
    rc, stdout, err = cli(map_args(root, tmp_path / "out", tiny_checkpoints, "-q"), capsys)
    assert_one_line_error(rc, stdout, err, "frames: no point cloud of the sequence gave a "
                                           "ground plane")
    assert snapshot(tmp_path) == before


def test_equal_timestamps_pair_by_frame_with_a_warning(tmp_path):
    """All point-cloud timestamps equal: every image was "nearest" to every cloud."""
    root = base_dataset(tmp_path / "spd")
    info = root / SIDE / "data_info.json"
    entries = json.loads(info.read_text())
    for e in entries:
        e["pointcloud_timestamp"] = entries[0]["pointcloud_timestamp"]
    info.write_text(json.dumps(entries))
    (seq,) = index_dataset(root).sequences
    assert any("all 3 point cloud timestamps are equal" in w for w in seq.warnings)
    assert [(r.frame_id, r.image_path.stem) for r in seq.records] == \
        [("000000", "000000"), ("000001", "000001"), ("000002", "000002")]


def test_numeric_string_cam_K_is_the_same_calibration(tmp_path):
    """``cam_K`` as JSON strings read fine but made "2 different calibrations among its
    frames" (calibrations were told apart by their bytes)."""
    root = base_dataset(tmp_path / "spd")
    p = root / INTRINSIC
    d = json.loads(p.read_text())
    d["cam_K"] = [str(v) for v in d["cam_K"]]
    p.write_text(json.dumps(d))
    (seq,) = index_dataset(root).sequences
    assert not any("different calibrations" in w for w in seq.warnings), seq.warnings
    assert len({id(r.calibration) for r in seq.records}) == 1
    d["cam_K"][0] = str(float(d["cam_K"][0]) + 1.0)  # really another one: still said
    p.write_text(json.dumps(d))
    (seq,) = index_dataset(root).sequences
    assert any("2 different calibrations" in w for w in seq.warnings)


K_DAIR = np.array([[2183.4, 0.0, 940.6], [0.0, 2329.3, 567.6], [0.0, 0.0, 1.0]])
D_DAIR = np.array([-0.48, 0.50, -0.001, 0.0003, 0.0])  # a DAIR-V2X-style cam_D


@pytest.mark.parametrize("D", [D_DAIR, [0.05, 0, 0, 0, 0], [0, 0, 0.002, -0.001, 0], [1e-9] * 5])
def test_distortion_shift_matches_opencv_projectpoints(D):
    """The shift is where ``cv2.projectPoints`` with ``cam_D`` puts a ray, against where the
    pinhole ``K`` alone does, at worst over the image; checked on a 4x denser grid."""
    D = np.asarray(D, np.float64)
    w, h = 1920, 1080
    shift = distortion_shift_px(K_DAIR, D, (w, h))
    # reference: for each observed pixel q of a dense grid, the ideal pixel u with
    # projectPoints(K^-1 u, D) == q, solved by fixed-point iteration with projectPoints alone
    q = np.stack(np.meshgrid(np.linspace(0, w - 1, 65), np.linspace(0, h - 1, 65)),
                 -1).reshape(-1, 2)
    u = q.copy()
    for _ in range(200):
        rays = np.c_[(u - K_DAIR[:2, 2]) / np.diag(K_DAIR)[:2], np.ones(len(u))]
        proj, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K_DAIR, D)
        u = u - (proj.reshape(-1, 2) - q)
    rays = np.c_[(u - K_DAIR[:2, 2]) / np.diag(K_DAIR)[:2], np.ones(len(u))]
    proj, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K_DAIR, D)
    assert np.max(np.abs(proj.reshape(-1, 2) - q)) < 1e-6  # converged
    want = float(np.max(np.linalg.norm(u - q, axis=1)))
    assert shift == pytest.approx(want, rel=1e-6, abs=1e-9)  # the corners are on both grids
    assert distortion_shift_px(K_DAIR, np.zeros(5), (w, h)) == 0.0


def test_nonzero_distortion_refused_by_map_and_noted_elsewhere(tmp_path, capsys):
    """cam_D was read and ignored everywhere: projections off by up to 5 px here (128 px
    with the same coefficients on a 1920x1080 DAIR camera)."""
    root = base_dataset(tmp_path / "spd")  # the builders' intrinsics carry D_DAIR
    intr = root / SIDE / "calib" / "camera_intrinsic" / "000000.json"
    rc, stdout, err = cli(["map", str(root), "--out", str(tmp_path / "out"), "-q"], capsys)
    assert_one_line_error(rc, stdout, err, f"{intr}: cam_D: non-zero distortion",
                          "moves image points by up to 5.1 px", "--ignore-distortion")
    assert not (tmp_path / "out").exists()
    notes: list[str] = []
    cal = read_calibration(root / INTRINSIC, root / TO_CAMERA, root / TO_WORLD, notes=notes)
    assert np.array_equal(cal.distortion, D_DAIR)
    assert any("cam_D" in n and "ignored" in n for n in notes)
    with pytest.raises(CalibrationError, match="--ignore-distortion"):
        read_calibration(root / INTRINSIC, root / TO_CAMERA, root / TO_WORLD, distortion="error")
    # --ignore-distortion: the sequence opens, and its warnings say what was ignored
    from irujax.commands.map import open_sequences

    _, (seq,) = open_sequences(root, None, 50.0, ignore_distortion=True)
    assert any("cam_D" in w and "ignored" in w for w in seq.warnings)


def _geojson_with(tmp_path: Path, *extra: MapElement) -> Path:
    base = (MapElement(MapClass.LANE_DIVIDER, np.array([[20.0, -3.0], [50.0, -3.0]]),
                       element_id="d1"),)
    p = tmp_path / "odd.geojson"
    export.write_geojson(p, VectorMap(base + extra, frame=FRAME_LIDAR))
    return p


BOW_TIE = np.array([[30.0, 0.0], [34.0, 5.0], [34.0, 0.0], [30.0, 5.0]])


@pytest.mark.parametrize("fmt", ["geojson", "maptr", "osm"])
def test_odd_features_get_a_note_naming_them(fmt, tmp_path, capsys):
    """A self-intersecting crossing was read without a word in every format; a 1e9 m vertex
    too (a V2X-Seq JSON refused the whole map instead). ``irujax eval`` prints the notes."""
    elements = (
        MapElement(MapClass.LANE_DIVIDER, np.array([[20.0, -3.0], [50.0, -3.0]]),
                   element_id="d1"),
        MapElement(MapClass.PED_CROSSING, BOW_TIE, element_id="cw"),
    )
    far = MapElement(MapClass.STOP_LINE, np.array([[52.0, -6.0], [1e9, 0.0]]), element_id="far")
    path = tmp_path / {"geojson": "m.geojson", "maptr": "m.json", "osm": "m.osm"}[fmt]
    kw: dict = {}
    if fmt == "geojson":
        export.write_geojson(path, VectorMap(elements + (far,), frame=FRAME_LIDAR))
    elif fmt == "maptr":
        export.write_maptr_json(path, VectorMap(elements + (far,), frame=FRAME_LIDAR),
                                sample_token="t", patch_center=(0.0, 0.0), patch_size=(4e9, 4e9),
                                num_points=None, classes="irujax")
    else:  # Lanelet2 itself refuses a self-intersecting area: one line, not a traceback
        export.write_lanelet2_osm(path, VectorMap(elements, frame=FRAME_LIDAR),
                                  origin_latlon=(39.79, 116.49))
        with pytest.raises(DataFormatError, match="Lanelet2 reports") as e:
            export.read_map(path, origin_latlon=(39.79, 116.49))
        assert e.value.field == "osm" and "\n" not in str(e.value)
        return
    m = export.read_map(path, **kw)
    notes = m.meta.get("warnings", ())
    assert sorted(e.element_id for e in m.elements) == ["cw", "d1"], notes  # far skipped
    assert any("polygon is not simple (Self-intersection" in n and str(path) in n
               for n in notes), notes
    assert any("a coordinate of 1e+09 m" in n and "element skipped" in n for n in notes)
    gt = _map(tmp_path / "gt.geojson")
    argv = ["eval", str(path), str(gt)]
    rc, stdout, err = cli(argv, capsys)
    assert rc == 0, err
    assert "\nnote: " in stdout and "polygon is not simple" in stdout


# -- bounded memory and time on hostile sizes ---------------------------------------------------

_COLS = cloud(np.random.default_rng(5), 21)


def _sparse(path: Path, head: bytes, size: int) -> Path:
    """``head`` followed by zeros up to ``size`` bytes, as a sparse file (instant, no disk)."""
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(size)
    return path


@pytest.mark.parametrize("what", ["binary padded", "compressed padded", "zeros", "ascii padded"])
def test_hostile_pcd_sizes_are_refused_without_reading_them(what, tmp_path):
    """A valid PCD padded to 2 GiB took 57 s and 6.5 GB in ``irujax info``; 2 GiB of zeros
    32 s and 6.5 GB before its error. The header is now checked against the file size first:
    256 MiB here, refused with a peak far below the file's size."""
    head = {"binary padded": pcd_bytes(_COLS, data="binary"),
            "compressed padded": pcd_bytes(_COLS, data="binary_compressed"),
            "ascii padded": pcd_bytes(_COLS, data="ascii"), "zeros": b""}[what]
    p = _sparse(tmp_path / "big.pcd", head, 256 * 1024 * 1024)
    tracemalloc.start()
    try:
        with pytest.raises(DataFormatError) as e:
            read_pcd(p)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 4 * 1024 * 1024, (peak, str(e.value))
    assert e.value.path == p and e.value.field in ("POINTS", "DATA", "header")


def test_point_cap_per_frame_applies_in_reader_threads(tmp_path):
    p = tmp_path / "a.pcd"
    p.write_bytes(pcd_bytes(_COLS, data="binary"))
    assert len(read_pcd(p)) == 21
    with pytest.raises(DataFormatError, match="21 points in one frame, more than the limit of 20"):
        read_pcd(p, max_points=20)
    (seq,) = index_dataset(base_dataset(tmp_path / "spd")).sequences
    with pcd.point_limit(5):
        with pytest.raises(DataFormatError, match="limit of 5"):
            read_pcd(p)
        stats = reader.ReadStats()  # reading threads see the limit too
        chunks = list(reader.iter_chunks(seq.records, chunk_size=1, point_bucket=16,
                                         image_size=None, workers=2, stats=stats))
        assert len(chunks) == 3 and stats.without_points == 3  # the images alone
        assert len(stats.skipped) == 3 and all("more than the limit of 5 " in x
                                               for x in stats.skipped)
    assert pcd.MAX_POINTS == 4 * 1024 * 1024 and len(read_pcd(p)) == 21  # restored


def test_max_points_flag_of_info(tmp_path, capsys):
    root = base_dataset(tmp_path / "spd")
    rc, stdout, err = cli(["info", str(root), "--all", "--max-points", "10"], capsys)
    assert_one_line_error(rc, stdout, err, "velodyne/000000.pcd: POINTS: ", "limit of 10")
    rc, stdout, err = cli(["info", str(root), "--max-points", "0"], capsys)
    assert_one_line_error(rc, stdout, err, "--max-points")


def test_irujax_errors_only(tmp_path):
    """``read_map`` on a directory, a FIFO-like path or garbage: one-line errors, no other
    exception (what the fuzzers check at scale)."""
    (tmp_path / "d.geojson").mkdir()
    (tmp_path / "deep.json").write_text("[" * 100_000)
    (tmp_path / "big.json").write_text('{"type": "FeatureCollection", "features": [{"type": '
                                       '"Feature", "properties": {"class": "stop_line"}, '
                                       '"geometry": {"type": "LineString", "coordinates": '
                                       f'[[1{"0" * 400}, 0], [1, 1]]}}}}]}}')
    for name in ("d.geojson", "deep.json", "big.json"):
        with pytest.raises(IrujaxError) as e:
            export.read_map(tmp_path / name)
        assert "\n" not in str(e.value)


def test_config_file_docstring_example(tmp_path):
    """A config file that works still works (the loader changed)."""
    from argparse import Namespace

    from irujax.commands.map import build_config

    cfg_file = tmp_path / "c.py"
    cfg_file.write_text(textwrap.dedent("""
        from irujax.pipeline import PipelineConfig
        def get_config():
            return PipelineConfig(chunk_size=3)
    """))
    args = Namespace(config=cfg_file, modality="lidar", fusion="points", frames=None, set=[],
                     max_points=None)
    assert build_config(args).chunk_size == 3


def test_help_states_the_reader_limit():
    """``--max-points``'s help quotes the limit without importing the readers; keep them equal."""
    from irujax.commands.map import DEFAULT_MAX_POINTS

    assert DEFAULT_MAX_POINTS == pcd.MAX_POINTS
