"""The bad-input corpus: one small, valid SPD dataset and a table of ways to break it.

Nothing here is a committed blob: ``base_dataset`` builds a V2X-Seq-SPD infrastructure side
(one sequence ``0000`` at ``yizhuang06``, three frames ``000000``-``000002``, a map) with the
hand-written builders of ``tests/io/builders.py``, and each ``Case.build`` damages one file of
a copy of it. The frame every case damages is ``000001``, the middle one.

A case says what the damaged input must get:

- ``error``: ``irujax info`` exits non-zero with one line on stderr naming ``target`` (the
  file, relative to the dataset root) and ``field``, and the reader of that kind of file
  (``reader``) raises an ``IrujaxError`` with that path and field;
- ``repaired``: ``irujax info`` exits 0 and its report holds ``field`` (the repair's note), and
  the reader returns with that note among its warnings;
- ``ok``: valid but unusual input that used to crash a reader; it must simply read.

``regression`` names the crash or silent pass that the case caught in ``irujax/io`` before it
was fixed (empty for cases that already behaved).
"""

import dataclasses
import io
import json
import os
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PIL import Image

from tests.io.builders import cloud, make_spd, pcd_bytes

SIDE = "infrastructure-side"
FRAME = "000001"
PCD = f"{SIDE}/velodyne/{FRAME}.pcd"
IMAGE = f"{SIDE}/image/{FRAME}.jpg"
INTRINSIC = f"{SIDE}/calib/camera_intrinsic/{FRAME}.json"
TO_CAMERA = f"{SIDE}/calib/virtuallidar_to_camera/{FRAME}.json"
TO_WORLD = f"{SIDE}/calib/virtuallidar_to_world/{FRAME}.json"
INFO = f"{SIDE}/data_info.json"
MAP = "maps/yizhuang06.json"

MAP_DOC = {  # world frame, around the sensor of tests.io.builders.TO_WORLD
    "LANE": {
        "l1": {"lane_type": "CITY_DRIVING", "l_neighbor_id": "None", "r_neighbor_id": "l2",
               "left_boundary": ["(3410.0, 2080.0)", "(3440.0, 2080.0)"],
               "right_boundary": ["(3410.0, 2083.5)", "(3440.0, 2083.5)"]},
        "l2": {"lane_type": "CITY_DRIVING", "l_neighbor_id": "l1", "r_neighbor_id": "None",
               "left_boundary": ["(3410.0, 2083.5)", "(3440.0, 2083.5)"],
               "right_boundary": ["(3410.0, 2087.0)", "(3440.0, 2087.0)"]}},
    "STOPLINE": {"sl_1": {"centerline": ["(3442.0, 2080.0)", "(3442.0, 2087.0)"]}},
    "CROSSWALK": {
        "cw_1": {"polygon": ["(3445.0, 2078.0)", "(3449.0, 2078.0)", "(3449.0, 2089.0)",
                             "(3445.0, 2089.0)"]},
        "cw_2": {"polygon": ["(3400.0, 2070.0)", "(3404.0, 2070.0)", "(3404.0, 2075.0)"]}},
    "JUNCTION": {"j_1": {"polygon": ["(3440.0, 2070.0)", "(3460.0, 2070.0)",
                                     "(3460.0, 2095.0)"]}},
}


def base_dataset(root: Path) -> Path:
    """The valid dataset every case starts from; returns its root."""
    make_spd(root, sequences=(("0000", "yizhuang06", 3),), map_doc=MAP_DOC)
    return root


@dataclasses.dataclass(frozen=True)
class Case:
    """One damaged input (module docstring).

    Attributes:
      id: the test id.
      kind: ``"error"``, ``"repaired"`` or ``"ok"``.
      reader: which reader reads ``target``: ``pcd``, ``calibration``, ``image``, ``dataset``
        or ``map``.
      target: the damaged file, relative to the dataset root.
      field: the field the error names (``error``) or a text of the repair note
        (``repaired``).
      build: damages a copy of ``base_dataset`` in place, given its root.
      regression: the failure this case caught in ``irujax/io`` before the fix, if any.
      says: for an ``error``, a text its message must hold (beyond the file and field).
      issue: the issue whose bad-input tour found the case (20: the second pass).
    """

    id: str
    kind: str
    reader: str
    target: str
    field: str
    build: Callable[[Path], None]
    regression: str = ""
    says: str = ""
    issue: int = 0


# -- helpers ---------------------------------------------------------------------------------


def _cols(n: int = 21, seed: int = 7, **kw) -> dict[str, np.ndarray]:
    return cloud(np.random.default_rng(seed), n, **kw)


def _put(root: Path, rel: str, data: bytes | str) -> None:
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        data = data.encode("utf-8")
    if p.is_symlink() or p.exists():
        p.unlink()
    p.write_bytes(data)


def _pcd(data: bytes) -> Callable[[Path], None]:
    return lambda root: _put(root, PCD, data)


def _header_end(data: bytes) -> int:
    i = data.index(b"\nDATA ")
    return data.index(b"\n", i + 1) + 1


def _replace(data: bytes, old: bytes, new: bytes) -> bytes:
    assert data.count(old) == 1, (old, data[:400])
    return data.replace(old, new)


def _ascii() -> bytes:
    return pcd_bytes(_cols(), data="ascii")


def _binary() -> bytes:
    return pcd_bytes(_cols(), data="binary")


def _compressed() -> bytes:
    return pcd_bytes(_cols(), data="binary_compressed")


def _ascii_cut_last_line() -> bytes:
    """The last data line keeps only two of its four values (cut in the middle of a row)."""
    data = _ascii()
    last = data.rstrip(b"\n").rsplit(b"\n", 1)[0]
    tokens = data.rstrip(b"\n").rsplit(b"\n", 1)[1].split(b" ")
    return last + b"\n" + b" ".join(tokens[:2])


def _ascii_cut_lines() -> bytes:
    data = _ascii()
    return b"\n".join(data.rstrip(b"\n").split(b"\n")[:-5]) + b"\n"


def _ascii_garbled() -> bytes:
    data = _ascii()
    head, body = data[:_header_end(data)], data[_header_end(data):]
    lines = body.split(b"\n")
    lines[3] = b"1.2.3 " + b" ".join(lines[3].split(b" ")[1:])
    return head + b"\n".join(lines)


def _binary_rows_ff(rows: slice) -> bytes:
    data = _binary()
    h = _header_end(data)
    body = bytearray(data[h:])
    row = 16
    start, stop = rows.start * row, (len(body) if rows.stop is None else rows.stop * row)
    body[start:stop] = b"\xff" * (stop - start)
    return data[:h] + bytes(body)


def _signalling_nan_rows(rows: range) -> bytes:
    """x of ``rows`` set to a float32 signalling NaN (0x7f810000), as random bytes hold."""
    data = _binary()
    h = _header_end(data)
    body = bytearray(data[h:])
    for r in rows:
        body[16 * r:16 * r + 4] = struct.pack("<I", 0x7F810000)
    return data[:h] + bytes(body)


def _compressed_garbled() -> bytes:
    """LZF back references pointing before the start of the output."""
    data = _compressed()
    h = _header_end(data)
    body = bytearray(data[h:])
    body[8:24] = b"\xe0\xff" * 8
    return data[:h] + bytes(body)


def _compressed_claims(points: int) -> bytes:
    """A header and size word announcing ``points`` points over the real, small LZF block."""
    data = _compressed()
    h = _header_end(data)
    comp = struct.unpack("<I", data[h:h + 4])[0]
    head = data[:h].replace(b"WIDTH 21", f"WIDTH {points}".encode()).replace(
        b"POINTS 21", f"POINTS {points}".encode())
    return head + struct.pack("<II", comp, points * 16) + data[h + 8:]


def _with(**cols_over) -> Callable[[], dict[str, np.ndarray]]:
    def make():
        c = _cols()
        for k, v in cols_over.items():
            c[k] = v(c[k]) if callable(v) else v
        return c
    return make


def _rows_set(field_names: str, rows: slice, value: float, *, dtype=np.float32,
              data: str = "binary") -> bytes:
    c = {k: v.astype(dtype) if k in "xyz" else v for k, v in _cols().items()}
    for a in field_names:
        c[a][rows] = value
    return pcd_bytes(c, data=data)


def _padded() -> bytes:
    """PCL's padding fields ``_`` (they may repeat), as older PCL binary writers emit them."""
    c = _cols()
    z = np.zeros(len(c["x"]), np.float32)
    cols = {"x": c["x"], "y": c["y"], "z": c["z"], "_": z, "intensity": c["intensity"]}
    data = pcd_bytes(cols)
    # a second padding field, appended to the header and to every row
    data = _replace(data, b"FIELDS x y z _ intensity", b"FIELDS x y z _ intensity _")
    data = _replace(data, b"SIZE 4 4 4 4 4", b"SIZE 4 4 4 4 4 4")
    data = _replace(data, b"TYPE F F F F F", b"TYPE F F F F F F")
    data = _replace(data, b"COUNT 1 1 1 1 1", b"COUNT 1 1 1 1 1 1")
    h = _header_end(data)
    body = data[h:]
    rows = [body[i:i + 20] + b"\0\0\0\0" for i in range(0, len(body), 20)]
    return data[:h] + b"".join(rows)


def _extra_field_count(count: int) -> bytes:
    c = _cols()
    c["ring"] = np.zeros(len(c["x"]), np.uint8)
    return _replace(pcd_bytes(c), b"COUNT 1 1 1 1 1", f"COUNT 1 1 1 1 {count}".encode())


def _json(rel: str, obj) -> Callable[[Path], None]:
    return lambda root: _put(root, rel, json.dumps(obj))


def _json_edit(rel: str, fn: Callable[[dict], None]) -> Callable[[Path], None]:
    def build(root: Path) -> None:
        doc = json.loads((root / rel).read_text())
        fn(doc)
        _put(root, rel, json.dumps(doc))
    return build


def _set(key: str, value) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        d[key] = value
    return fn


def _drop(key: str) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        del d[key]
    return fn


def _info(fn: Callable[[list], None]) -> Callable[[Path], None]:
    return _json_edit(INFO, fn)


def _entry(i: int, key: str, value) -> Callable[[list], None]:
    def fn(entries: list) -> None:
        entries[i][key] = value
    return fn


def _image_bytes(width: int = 64, height: int = 48, *, fmt: str = "JPEG",
                 mode: str = "RGB", exif_orientation: int | None = None) -> bytes:
    a = np.random.default_rng(3).integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    im = Image.fromarray(a)
    if mode != "RGB":
        im = im.convert(mode)
    buf = io.BytesIO()
    if exif_orientation is None:
        im.save(buf, format=fmt)
    else:
        exif = Image.Exif()
        exif[0x0112] = exif_orientation
        im.save(buf, format=fmt, exif=exif)
    return buf.getvalue()


def _jpeg_claiming(width: int, height: int) -> bytes:
    """A small valid JPEG whose SOF0 header says ``width`` x ``height``."""
    jpg = bytearray(_image_bytes())
    sof = jpg.index(b"\xff\xc0")
    jpg[sof + 5:sof + 9] = struct.pack(">HH", height, width)
    return bytes(jpg)


def _symlink(rel: str, target: str | Path) -> Callable[[Path], None]:
    def build(root: Path) -> None:
        p = root / rel
        p.unlink()
        os.symlink(target, p)
    return build


def _outside_link(root: Path) -> None:
    """frame 000001's image moved next to the dataset (outside the root) and linked back."""
    p = root / IMAGE
    outside = root.parent / "elsewhere" / f"{FRAME}.jpg"
    outside.parent.mkdir(exist_ok=True)
    os.replace(p, outside)
    os.symlink(outside, p)


def _image_dir(root: Path) -> None:
    (root / IMAGE).unlink()
    (root / IMAGE).mkdir()


def _map(fn: Callable[[dict], None]) -> Callable[[Path], None]:
    return _json_edit(MAP, fn)


def _map_set(path: tuple, value) -> Callable[[dict], None]:
    def fn(doc: dict) -> None:
        d = doc
        for k in path[:-1]:
            d = d[k]
        if value is _DELETE:
            del d[path[-1]]
        else:
            d[path[-1]] = value
    return fn


_DELETE = object()
_EMPTIED = "a cloud with no usable point read as an empty frame, exit 0"
_LOGGED = "the repair note went to stderr as a log line, not into the report"
_NO_FIELD = "the error named no field"
_BIG_INT = "1" + "0" * 400  # beyond float's range as a JSON integer
_HUGE_DIGITS = "1" * 5000  # more digits than Python's int() converts from text


def _raw(rel: str, text: str) -> Callable[[Path], None]:
    return lambda root: _put(root, rel, text)


# -- the table ---------------------------------------------------------------------------------

E, R, OK = "error", "repaired", "ok"
MiB = 1024 * 1024

CASES: tuple[Case, ...] = (
    # PCD: each DATA mode truncated and garbled
    Case("pcd-ascii-truncated-mid-row", E, "pcd", PCD, "DATA", _pcd(_ascii_cut_last_line())),
    Case("pcd-ascii-truncated-lines", E, "pcd", PCD, "POINTS", _pcd(_ascii_cut_lines())),
    Case("pcd-ascii-garbled-number", E, "pcd", PCD, "DATA", _pcd(_ascii_garbled())),
    Case("pcd-binary-truncated", E, "pcd", PCD, "DATA", _pcd(_binary()[:-7])),
    Case("pcd-binary-garbled-all-rows", E, "pcd", PCD, "x/y/z",
         _pcd(_binary_rows_ff(slice(0, None))), _EMPTIED),
    Case("pcd-binary-garbled-some-rows", R, "pcd", PCD, "3 of 21 points have non-finite",
         _pcd(_binary_rows_ff(slice(5, 8)))),
    Case("pcd-compressed-truncated", E, "pcd", PCD, "DATA", _pcd(_compressed()[:-9])),
    Case("pcd-compressed-garbled", E, "pcd", PCD, "DATA", _pcd(_compressed_garbled())),
    Case("pcd-header-only", E, "pcd", PCD, "DATA",
         _pcd(_binary()[:_header_end(_binary())])),
    Case("pcd-empty-file", E, "pcd", PCD, "header", _pcd(b"")),
    # PCD: the header lies
    Case("pcd-points-not-width-x-height", E, "pcd", PCD, "POINTS",
         _pcd(pcd_bytes(_cols(), points=30))),
    Case("pcd-too-many-points-binary", E, "pcd", PCD, "DATA",
         _pcd(pcd_bytes(_cols(), width=25, points=25))),
    Case("pcd-too-few-points-binary", E, "pcd", PCD, "POINTS",
         _pcd(pcd_bytes(_cols(), width=15, points=15))),
    Case("pcd-too-few-points-ascii", E, "pcd", PCD, "POINTS",
         _pcd(pcd_bytes(_cols(), data="ascii", width=15, points=15))),
    Case("pcd-too-many-points-compressed", E, "pcd", PCD, "POINTS",
         _pcd(pcd_bytes(_cols(), data="binary_compressed", width=40, points=40))),
    Case("pcd-claims-1e12-points", E, "pcd", PCD, "DATA",
         _pcd(pcd_bytes(_cols(), width=10**12, points=10**12))),
    Case("pcd-compressed-claims-1e8-points", E, "pcd", PCD, "DATA",
         _pcd(_compressed_claims(10**8)),
         "LZF was asked for a 1.6 GB buffer before the mismatch was seen (no visible fault)"),
    # PCD: fields, SIZE / TYPE / COUNT, DATA mode, header bytes
    Case("pcd-no-intensity", E, "pcd", PCD, "intensity",
         _pcd(pcd_bytes({k: v for k, v in _cols().items() if k != "intensity"}))),
    Case("pcd-negative-intensity", E, "pcd", PCD, "intensity",
         _pcd(pcd_bytes(_with(intensity=lambda a: a - 2.0)()))),
    Case("pcd-size-wrong-for-type", E, "pcd", PCD, "SIZE",
         _pcd(pcd_bytes(_cols(), size=[4, 4, 4, 2]))),
    Case("pcd-size-changes-row-length", E, "pcd", PCD, "DATA",
         _pcd(pcd_bytes(_cols(), size=[4, 4, 8, 4]))),
    Case("pcd-unknown-type", E, "pcd", PCD, "TYPE",
         _pcd(pcd_bytes(_cols(), type_=["F", "F", "F", "Q"]))),
    Case("pcd-count-2-on-x", E, "pcd", PCD, "COUNT",
         _pcd(_replace(_binary(), b"COUNT 1 1 1 1", b"COUNT 2 1 1 1"))),
    Case("pcd-count-zero", E, "pcd", PCD, "COUNT",
         _pcd(_replace(_binary(), b"COUNT 1 1 1 1", b"COUNT 1 1 1 0"))),
    Case("pcd-count-1e8-extra-field", E, "pcd", PCD, "COUNT", _pcd(_extra_field_count(10**8)),
         "built 1e8 column names before reading the data: hung, then ran out of memory"),
    Case("pcd-unknown-data-mode", E, "pcd", PCD, "DATA",
         _pcd(_replace(_binary(), b"DATA binary", b"DATA binary_zstd"))),
    Case("pcd-non-utf8-header", E, "pcd", PCD, "header",
         _pcd(_replace(_binary(), b"# .PCD v0.7", b"# .PCD v0.7 \xff\xfe\xc3("))),
    Case("pcd-padding-fields", OK, "pcd", PCD, "", _pcd(_padded()),
         "PCL '_' padding fields: ValueError 'no field of name _' (pypcd4 renames them)"),
    Case("pcd-field-name-control-char", OK, "pcd", PCD, "",
         _pcd(_replace(pcd_bytes({**_cols(), "time": np.zeros(21)}), b"FIELDS x y z intensity time",
                       b"FIELDS x y z intensity t\x00me")),
         "ValueError 'no field of name t me' (pypcd4 rewrote the name; found by fuzzing)"),
    # PCD: non-finite, zero and absurd points
    Case("pcd-few-nan", R, "pcd", PCD, "2 of 21 points have non-finite",
         _pcd(_rows_set("x", slice(3, 5), np.nan))),
    Case("pcd-signalling-nan", R, "pcd", PCD, "2 of 21 points have non-finite",
         _pcd(_signalling_nan_rows(range(2, 4))),
         "RuntimeWarning casting signalling NaNs: a stray stderr line (an error under -W error)"),
    Case("pcd-few-inf-ascii", R, "pcd", PCD, "1 of 21 points have non-finite",
         _pcd(_rows_set("z", slice(9, 10), np.inf, data="ascii"))),
    Case("pcd-all-nan", E, "pcd", PCD, "x/y/z", _pcd(_rows_set("xyz", slice(0, None), np.nan)),
         _EMPTIED),
    Case("pcd-zero-points", R, "pcd", PCD, "holds no points",
         _pcd(pcd_bytes({k: v[:0] for k, v in _cols().items()}, data="binary_compressed")),
         "an empty scan read with no warning"),
    Case("pcd-few-1e30", R, "pcd", PCD, "2 of 21 points lie beyond 1000 m",
         _pcd(_rows_set("y", slice(0, 2), 1e30)), "1e30 points were kept"),
    Case("pcd-all-1e30", E, "pcd", PCD, "x/y/z", _pcd(_rows_set("xyz", slice(0, None), 1e30)),
         "1e30 points were kept"),
    Case("pcd-millimetres", E, "pcd", PCD, "x/y/z",
         _pcd(pcd_bytes(_with(x=lambda a: a * 0 + 5e4, y=lambda a: a * 1000.0)())),
         "a cloud in millimetres passed silently"),
    Case("pcd-float64-1e300", R, "pcd", PCD, "1 of 21 points lie beyond 1000 m",
         _pcd(_rows_set("x", slice(4, 5), 1e300, dtype=np.float64)),
         "float64 1e300 became float32 inf, silently (RuntimeWarning)"),
    # calibration
    Case("calib-cam-K-8-numbers", E, "calibration", INTRINSIC, "cam_K",
         _json_edit(INTRINSIC, _set("cam_K", [60.0, 0, 31.5, 0, 62.0, 23.5, 0, 0]))),
    Case("calib-cam-K-ragged", E, "calibration", INTRINSIC, "cam_K",
         _json_edit(INTRINSIC, _set("cam_K", [[60.0, 0, 31.5], [0, 62.0], [0, 0, 1]]))),
    Case("calib-rotation-2x3", E, "calibration", TO_CAMERA, "rotation",
         _json_edit(TO_CAMERA, _set("rotation", [[1, 0, 0], [0, 1, 0]]))),
    Case("calib-translation-4", E, "calibration", TO_CAMERA, "translation",
         _json_edit(TO_CAMERA, _set("translation", [1, 2, 3, 4]))),
    Case("calib-cam-K-nan", E, "calibration", INTRINSIC, "cam_K",
         _raw(INTRINSIC, '{"cam_K": [NaN, 0, 31.5, 0, 62, 23.5, 0, 0, 1], '
                         '"width": 64, "height": 48}')),
    Case("calib-rotation-infinity", E, "calibration", TO_CAMERA, "rotation",
         _raw(TO_CAMERA, '{"rotation": [[1, 0, 0], [0, Infinity, 0], [0, 0, 1]], '
                         '"translation": [0, 0, 0]}')),
    Case("calib-rotation-singular", E, "calibration", TO_CAMERA, "rotation",
         _json_edit(TO_CAMERA, _set("rotation", [[1, 0, 0], [0, 1, 0], [1, 1, 0]]))),
    Case("calib-rotation-reflected", E, "calibration", TO_WORLD, "rotation",
         _json_edit(TO_WORLD, _set("rotation", [[0, 1, 0], [1, 0, 0], [0, 0, 1]]))),
    Case("calib-world-z-horizontal", E, "calibration", TO_WORLD, "rotation",
         _json_edit(TO_WORLD, _set("rotation", [[1, 0, 0], [0, 0, -1], [0, 1, 0]])),
         "ValueError traceback from read_v2x_map in irujax info"),
    Case("calib-world-translation-1.7e308", E, "calibration", TO_WORLD, "translation",
         _json_edit(TO_WORLD, _set("translation", [[1.7e308], [1.7e308], [0.0]])),
         "overflow in the map's sensor-frame transform: ValueError traceback in irujax info"),
    Case("calib-cam-K-1e308", E, "calibration", INTRINSIC, "cam_K",
         _json_edit(INTRINSIC, _set("cam_K", [1e308, 0, 31.5, 0, 1e308, 23.5, 0, 0, 1])),
         "fx = 1e308 passed (projections overflow downstream)"),
    Case("calib-rotation-scaled-50x", E, "calibration", TO_CAMERA, "rotation",
         _json_edit(TO_CAMERA, _set("rotation", [[0.0, -50.0, 0.0], [-0.17, 0.0, -0.985],
                                                 [0.985, 0.0, -0.17]])),
         "a 50x scaling passed as a 'non-orthonormal rotation'"),
    Case("calib-zero-focal", E, "calibration", INTRINSIC, "cam_K",
         _json_edit(INTRINSIC, _set("cam_K", [0.0, 0, 31.5, 0, 62.0, 23.5, 0, 0, 1]))),
    Case("calib-negative-focal", E, "calibration", INTRINSIC, "cam_K",
         _json_edit(INTRINSIC, _set("cam_K", [60.0, 0, 31.5, 0, -62.0, 23.5, 0, 0, 1]))),
    Case("calib-P-contradicts-cam-K", R, "calibration", INTRINSIC, "differs from cam_K",
         _json_edit(INTRINSIC, _set("P", [90.0, 0, 31.5, 0, 0, 62.0, 23.5, 0, 0, 0, 1, 0]))),
    Case("calib-non-orthonormal-rotation", R, "calibration", TO_CAMERA, "not orthonormal",
         _json_edit(TO_CAMERA, _set("rotation", [[0.0, -0.83, 0.0], [-0.17, 0.0, -0.985],
                                                 [0.985, 0.0, -0.17]]))),
    Case("calib-no-width-height", R, "calibration", INTRINSIC, "taken from the image",
         _json_edit(INTRINSIC, lambda d: (d.pop("width"), d.pop("height")))),
    Case("calib-no-cam-K-no-P", E, "calibration", INTRINSIC, "cam_K",
         _json_edit(INTRINSIC, lambda d: (d.pop("cam_K"), d.pop("P")))),
    Case("calib-no-translation", E, "calibration", TO_CAMERA, "translation",
         _json_edit(TO_CAMERA, _drop("translation"))),
    Case("calib-not-json", E, "calibration", INTRINSIC, "calib_camera_intrinsic_path",
         _raw(INTRINSIC, '{"cam_K": [60.0, 0, 31.5,')),
    Case("calib-not-utf8", E, "calibration", TO_CAMERA, "calib_virtuallidar_to_camera_path",
         lambda root: _put(root, TO_CAMERA, b'{"rotation": "\xff\xfe"}')),
    Case("calib-list-not-object", E, "calibration", INTRINSIC, "calib_camera_intrinsic_path",
         _json(INTRINSIC, [60.0, 0, 31.5, 0, 62.0, 23.5, 0, 0, 1]), _NO_FIELD),
    Case("calib-width-not-a-number", E, "calibration", INTRINSIC, "width",
         _json_edit(INTRINSIC, _set("width", "sixty-four"))),
    Case("calib-400-digit-integer", E, "calibration", INTRINSIC, "cam_K",
         _raw(INTRINSIC, f'{{"cam_K": [{_BIG_INT}, 0, 31.5, 0, 62, 23.5, 0, 0, 1], '
                         '"width": 64, "height": 48}'), "OverflowError traceback"),
    Case("calib-5000-digit-integer", E, "calibration", TO_CAMERA,
         "calib_virtuallidar_to_camera_path",
         _raw(TO_CAMERA, f'{{"rotation": [[{_HUGE_DIGITS}]]}}'), "ValueError traceback"),
    Case("calib-nested-too-deep", E, "calibration", TO_WORLD, "calib_virtuallidar_to_world_path",
         _raw(TO_WORLD, "[" * 100_000 + "]" * 100_000), "RecursionError traceback"),
    Case("calib-relative-error-400-digits", E, "calibration", TO_WORLD, "relative_error.delta_x",
         _raw(TO_WORLD, '{"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation": '
                        f'[3390, 2087, 20], "relative_error": {{"delta_x": {_BIG_INT}}}}}'),
         "OverflowError traceback"),
    Case("calib-byte-order-mark", OK, "calibration", INTRINSIC, "",
         lambda root: _put(root, INTRINSIC, "\ufeff" + (root / INTRINSIC).read_text()),
         "refused as invalid JSON (Windows editors write a byte-order mark)"),
    # images
    Case("image-truncated-jpeg", E, "image", IMAGE, "JPEG data",
         lambda root: _put(root, IMAGE, _image_bytes()[:400])),
    Case("image-wrong-size", E, "image", IMAGE, "width/height",
         lambda root: _put(root, IMAGE, _image_bytes(48, 64))),
    Case("image-grayscale", R, "image", IMAGE, "grayscale image converted to RGB",
         lambda root: _put(root, IMAGE, _image_bytes(mode="L")), _LOGGED),
    Case("image-cmyk", R, "image", IMAGE, "CMYK image converted to RGB",
         lambda root: _put(root, IMAGE, _image_bytes(mode="CMYK")), _LOGGED),
    Case("image-empty-file", E, "image", IMAGE, "image data", lambda root: _put(root, IMAGE, b"")),
    Case("image-png-under-jpg", R, "image", IMAGE, "PNG data under a .jpg name",
         lambda root: _put(root, IMAGE, _image_bytes(fmt="PNG")), _LOGGED),
    Case("image-not-an-image", E, "image", IMAGE, "image data",
         lambda root: _put(root, IMAGE, "this is not a picture\n" * 20)),
    Case("image-is-a-directory", E, "dataset", IMAGE, "image_path", _image_dir),
    Case("image-link-to-dev-zero", E, "dataset", IMAGE, "image_path",
         _symlink(IMAGE, "/dev/zero")),
    # data_info.json
    Case("info-not-json", E, "dataset", INFO, "data_info.json", _raw(INFO, "[{\"frame_id\": ")),
    Case("info-object-not-list", E, "dataset", INFO, "data_info.json",
         _json(INFO, {"frames": []}), _NO_FIELD),
    Case("info-empty-list", E, "dataset", INFO, "data_info.json", _json(INFO, []), _NO_FIELD),
    Case("info-entry-not-object", E, "dataset", INFO, "[1]",
         _info(lambda e: e.__setitem__(1, "000001"))),
    Case("info-missing-pointcloud-path", E, "dataset", INFO, "[1].pointcloud_path",
         _info(lambda e: e[1].pop("pointcloud_path"))),
    Case("info-duplicate-frame-id", E, "dataset", INFO, "[1].frame_id",
         _info(_entry(1, "frame_id", "000000"))),
    Case("info-frame-id-a-float", E, "dataset", INFO, "[1].frame_id",
         _info(_entry(1, "frame_id", 1.5))),
    Case("info-timestamps-backwards", E, "dataset", INFO, "[2].pointcloud_timestamp",
         _info(lambda e: e[2].update(pointcloud_timestamp=e[0]["pointcloud_timestamp"]))),
    Case("info-timestamp-not-numeric", E, "dataset", INFO, "[1].image_timestamp",
         _info(_entry(1, "image_timestamp", "yesterday"))),
    Case("info-timestamp-float", E, "dataset", INFO, "[1].pointcloud_timestamp",
         _info(_entry(1, "pointcloud_timestamp", 1626155124.1))),
    Case("info-timestamp-superscript-digits", E, "dataset", INFO, "[1].image_timestamp",
         _info(_entry(1, "image_timestamp", "16261551²")), "int('²') ValueError traceback"),
    Case("info-timestamp-5000-digits", E, "dataset", INFO, "[1].image_timestamp",
         _info(_entry(1, "image_timestamp", _HUGE_DIGITS)), "int() digit-limit ValueError"),
    Case("info-num-frames-not-numeric", E, "dataset", INFO, "[0].num_frames",
         _info(_entry(0, "num_frames", "three"))),
    Case("info-splits-not-a-list", E, "dataset", INFO, "[0].valid_frames_splits",
         _info(_entry(0, "valid_frames_splits", "000000-000002"))),
    Case("info-path-dotdot-escape", E, "dataset", INFO, "[1].image_path",
         _info(_entry(1, "image_path", "../../../etc/hostname"))),
    Case("info-path-absolute-outside", E, "dataset", INFO, "[1].pointcloud_path",
         _info(_entry(1, "pointcloud_path", "/etc/hostname"))),
    Case("info-path-not-a-string", E, "dataset", INFO, "[1].calib_camera_intrinsic_path",
         _info(_entry(1, "calib_camera_intrinsic_path", ["calib", "x.json"]))),
    Case("info-symlink-outside-root", R, "dataset", IMAGE, "lead outside the dataset root",
         _outside_link, "a link leaving the root was followed without a word"),
    Case("info-referenced-file-missing", E, "dataset", PCD, "pointcloud_path",
         lambda root: (root / PCD).unlink()),
    Case("info-path-with-newline", E, "dataset", f"{SIDE}/velodyne/0000\\n01.pcd",
         "pointcloud_path", _info(_entry(1, "pointcloud_path", "velodyne/0000\n01.pcd")),
         "the error message spanned two lines"),
    Case("info-path-name-too-long", E, "dataset", f"{SIDE}/velodyne/{'v' * 300}.pcd",
         "pointcloud_path", _info(_entry(1, "pointcloud_path", f"velodyne/{'v' * 300}.pcd")),
         "OSError 'File name too long' traceback"),
    # map JSON
    Case("map-malformed-point", E, "map", MAP, "LANE.l1.left_boundary[1]",
         _map(_map_set(("LANE", "l1", "left_boundary", 1), "(3440.0 2080.0)"))),
    Case("map-point-three-numbers", E, "map", MAP, "STOPLINE.sl_1.centerline[0]",
         _map(_map_set(("STOPLINE", "sl_1", "centerline", 0), "(3442.0, 2080.0, 20.1)"))),
    Case("map-point-400-digit-integer", E, "map", MAP, "STOPLINE.sl_1.centerline[0]",
         _raw(MAP, f'{{"STOPLINE": {{"sl_1": {{"centerline": [[{_BIG_INT}, 0], [1, 1]]}}}}}}'),
         "OverflowError traceback"),
    Case("map-point-1e300", R, "map", MAP,
         "CROSSWALK.cw_1.polygon: a coordinate of 1e+300 m (beyond ±1e+08 m); element skipped",
         _map(_map_set(("CROSSWALK", "cw_1", "polygon", 2), "(1e300, 2089.0)")),
         "accepted (a few times larger overflows the sensor-frame transform); an error since, "
         "now skipped with a note like every far coordinate (issue 20)"),
    Case("map-element-id-control-chars", E, "map", MAP, "CROSSWALK.cw\\x1b[2J\\n1.polygon[0]",
         _map(lambda d: d["CROSSWALK"].__setitem__("cw\x1b[2J\n1", {"polygon": ["(1; 2)"]})),
         "a newline and a terminal escape from a JSON key printed raw (found by fuzzing)"),
    Case("map-empty-polygon", R, "map", MAP, "CROSSWALK.cw_2.polygon: 0 vertices; skipped",
         _map(_map_set(("CROSSWALK", "cw_2", "polygon"), []))),
    Case("map-polygon-two-points", R, "map", MAP, "CROSSWALK.cw_2.polygon: 2 vertices; skipped",
         _map(_map_set(("CROSSWALK", "cw_2", "polygon"),
                       ["(3400.0, 2070.0)", "(3404.0, 2070.0)"]))),
    Case("map-polyline-one-point", R, "map", MAP, "STOPLINE.sl_1.centerline: 1 point(s); skipped",
         _map(_map_set(("STOPLINE", "sl_1", "centerline"), ["(3442.0, 2080.0)"]))),
    Case("map-crosswalk-without-polygon", R, "map", MAP, "CROSSWALK.cw_1: no polygon; skipped",
         _map(_map_set(("CROSSWALK", "cw_1", "polygon"), _DELETE))),
    Case("map-missing-layers", OK, "map", MAP, "",
         _map(lambda d: [d.pop(k) for k in ("STOPLINE", "CROSSWALK", "JUNCTION")])),
    Case("map-unknown-top-level-string", R, "map", MAP, "version: not a layer",
         _map(_map_set(("version",), "1.0"))),
    Case("map-layer-a-list", E, "map", MAP, "LANE", _map(_map_set(("LANE",), []))),
    Case("map-element-a-string", E, "map", MAP, "STOPLINE.sl_1",
         _map(_map_set(("STOPLINE", "sl_1"), "(3442.0, 2080.0)"))),
    Case("map-boundary-a-string", E, "map", MAP, "LANE.l2.right_boundary",
         _map(_map_set(("LANE", "l2", "right_boundary"), "(3410.0, 2087.0) (3440.0, 2087.0)"))),
    Case("map-top-level-list", E, "map", MAP, "map", _json(MAP, [MAP_DOC]), _NO_FIELD),
    Case("map-not-json", E, "map", MAP, "map", _raw(MAP, '{"LANE": {"l1": ')),
    # -- issue 20, the second pass ------------------------------------------------------------
    Case("pcd-all-at-origin", E, "pcd", PCD, "x/y/z", _pcd(_rows_set("xyz", slice(0, None), 0.0)),
         "a cloud of (0, 0, 0) points read as a frame (no ground plane, nothing mapped, no word)",
         says="21 at the sensor origin (0, 0, 0)", issue=20),
    Case("pcd-some-at-origin", R, "pcd", PCD, "3 of 21 points lie at the sensor origin",
         _pcd(_rows_set("xyz", slice(4, 7), 0.0)),
         "no-return (0, 0, 0) rows were kept as points at the sensor", issue=20),
    Case("pcd-binary-padded-2-mib", E, "pcd", PCD, "POINTS", _pcd(_binary() + b"\0" * 2 * MiB),
         "read whole (padded to 2 GiB: 57 s and 6.5 GB in irujax info), then accepted",
         says="bytes of data after the 21 points", issue=20),
    Case("pcd-compressed-padded-2-mib", E, "pcd", PCD, "DATA",
         _pcd(_compressed() + b"\0" * 2 * MiB), "read whole, then accepted",
         says="unexpected bytes after the compressed block", issue=20),
    Case("pcd-file-of-zeros", E, "pcd", PCD, "header", _pcd(b"\0" * 2 * MiB),
         "read whole before its error (2 GiB of zeros: 32 s and 6.5 GB)", issue=20),
    Case("calib-distortion", R, "calibration", INTRINSIC, "moves image points by up to",
         _json_edit(INTRINSIC, _set("cam_D", [0.3, 0.0, 0.0, 0.0, 0.0])),
         "cam_D read and ignored without a word (irujax map refuses it now)", issue=20),
    Case("calib-cam-K-numeric-strings", OK, "calibration", INTRINSIC, "",
         _json_edit(INTRINSIC, lambda d: d.__setitem__("cam_K", [str(v) for v in d["cam_K"]])),
         "read, then reported as '2 different calibrations among its frames'", issue=20),
    Case("image-exif-rotated", R, "image", IMAGE, "EXIF orientation 6 (rotated 90° clockwise) "
         "not applied", lambda root: _put(root, IMAGE, _image_bytes(exif_orientation=6)),
         "the orientation tag was ignored without a word", issue=20),
    Case("image-header-19200x10800", E, "image", IMAGE, "JPEG data",
         lambda root: _put(root, IMAGE, _jpeg_claiming(19200, 10800)),
         "called 'truncated or corrupt JPEG data'", says="image too large", issue=20),
    Case("info-frame-id-dotdot", E, "dataset", INFO, "[1].frame_id",
         _info(_entry(1, "frame_id", "../000001")), "accepted as a frame id",
         says="plain name", issue=20),
    Case("info-sequence-id-absolute", E, "dataset", INFO, "[1].sequence_id",
         _info(_entry(1, "sequence_id", "/var/data/victim")),
         "irujax map wrote that sequence's map to /var/data/victim, outside --out",
         says="plain name", issue=20),
    Case("info-sequence-id-dotdot", E, "dataset", INFO, "[1].sequence_id",
         _info(_entry(1, "sequence_id", "../../x")),
         "irujax map created a folder two levels above --out", says="plain name", issue=20),
    Case("info-timestamps-all-equal", R, "dataset", INFO, "timestamps are equal",
         _info(lambda e: [x.update(pointcloud_timestamp=e[0]["pointcloud_timestamp"],
                                   image_timestamp=e[0]["pointcloud_timestamp"]) for x in e]),
         "paired by 'nearest' timestamp in silence", issue=20),
    Case("map-point-1e9", R, "map", MAP,
         "STOPLINE.sl_1.centerline: a coordinate of 1e+09 m (beyond ±1e+08 m); element skipped",
         _map(_map_set(("STOPLINE", "sl_1", "centerline", 1), "(1e9, 2087.0)")),
         "an error for V2X-Seq maps, and silently kept in GeoJSON and MapTR maps", issue=20),
    Case("map-crosswalk-bow-tie", R, "map", MAP, "CROSSWALK.cw_1.polygon: polygon is not simple",
         _map(_map_set(("CROSSWALK", "cw_1", "polygon"),
                       ["(3445.0, 2078.0)", "(3449.0, 2089.0)", "(3449.0, 2078.0)",
                        "(3445.0, 2089.0)"])),
         "a self-intersecting crossing was read without a word", issue=20),
)

CASES_BY_ID = {c.id: c for c in CASES}
assert len(CASES_BY_ID) == len(CASES), "duplicate case ids"


def build_case(case: Case, template: Path, dest: Path) -> Path:
    """A copy of the ``template`` dataset at ``dest``, damaged by ``case``; returns its root."""
    import shutil

    shutil.copytree(template, dest, symlinks=True)
    case.build(dest)
    return dest


__all__ = ["CASES", "CASES_BY_ID", "Case", "base_dataset", "build_case"]
