"""PCD point clouds: a tolerant reader on top of ``pypcd4`` and a byte-deterministic writer.

Reading (``read_pcd``):

- DATA ``ascii``, ``binary`` and ``binary_compressed`` (LZF), any extra fields (the vehicle side's
  ``timestamp`` float64 and uint8 ``intensity``), organized clouds (``HEIGHT > 1``, flattened
  row-major), x/y/z stored as F4 or F8 (returned as float32).
- The header is checked field by field before ``pypcd4`` decodes the data, because ``pypcd4``
  trusts it: ``FIELDS``/``SIZE``/``TYPE``/``COUNT`` must have equal lengths, ``TYPE``/``SIZE``
  must name a NumPy type, ``POINTS`` must equal ``WIDTH x HEIGHT``, and the data must hold
  exactly ``POINTS`` rows (binary data cut at a row boundary would otherwise lose rows
  silently). Every problem is a one-line ``DataFormatError(path=, field=)``.
- Zero padding after the data is accepted: PCL's ``binary_compressed`` writer leaves a few KB
  of zero bytes behind the LZF block (both real DAIR-V2X-C scans end so).
- Rows with a non-finite x, y, z or intensity are dropped and counted (``num_nan_dropped``).
- Rows farther than ``max_range_m`` (default ``MAX_RANGE_M`` = 1 km) from the sensor origin
  are dropped and counted (``num_out_of_range_dropped``): the DAIR-V2X roadside LiDAR reaches
  280 m and real scans end near 290 m, so such a point is garbage
  (uninitialised floats, ``1e30`` fill values, millimetres written as metres), not a return.
  ``max_range_m=None`` keeps every finite point (a cloud in world or map coordinates); even
  then, float64 coordinates beyond float32's range, which cannot be returned, are dropped and
  counted. Rows exactly at (0, 0, 0), the "no return" value of organised scans (no return can
  lie at the sensor itself), are dropped and counted too (``num_origin_dropped``; not with
  ``max_range_m=None``). Every count is reported in ``PointCloud.warnings``. A cloud that
  declares points but keeps none (all NaN, all far, all at the origin) is an error, so that
  mapping skips and counts the frame; a cloud that declares zero points reads as empty, with a
  warning.
- Resource limits: the file is read only when it is a regular file of at most
  ``MAX_FILE_BYTES``, and only in part: first at most 64 KiB for the header, then exactly the
  data the header announces once the file size is known to hold it (plus at most
  ``_padding_limit`` bytes of padding; ascii data at most ``MAX_ASCII_BYTES``), so a valid
  cloud padded to 2 GiB or 2 GiB of zeros fail without being read. No buffer is allocated from
  header numbers before the data are known to hold them (binary: the byte count;
  binary_compressed: the LZF block can expand at most ``_LZF_MAX_RATIO`` times; ascii: the
  line count); one file may declare at most ``MAX_POINTS`` points (``max_points``; the
  ``--max-points`` flag of the commands that read clouds); a point has at most
  ``MAX_VALUES_PER_POINT`` values (sum of COUNT). A header claiming 10^12 points is an error,
  not a 16 TB allocation.
- ``_`` fields (PCL's padding) may repeat and are skipped.
- Intensity scale: integer types (uint8 on the vehicle side) are divided by
  255 when their maximum is <= 255, else by 65535. Floats with maximum <= 1 are taken as already
  normalized (the real DAIR-V2X-C infrastructure scans store k/255 in [0, 1]); floats with
  maximum <= 255 are divided by 255 (0-255 data such as the sukoncon roadside scan), <= 65535
  by 65535. Negative or larger values are an error. The factor applied is
  ``PointCloud.intensity_scale``. (A float cloud whose 0-255 values happen to be all 0 or 1
  would be read as normalized; no real scan looks like that.)
- A cloud without an ``intensity`` field is an error naming the field, by default: the BEV
  branch needs intensity and a silent zero image would map nothing. ``missing_intensity="zeros"``
  reads it with zero intensity and a warning instead (for geometry-only uses).

Writing (``write_pcd`` / ``encode_pcd``): the header of the real infrastructure scans
(``# .PCD v0.7`` comment, ``VERSION 0.7``, ``FIELDS x y z intensity``, ``SIZE 4 4 4 4``,
``TYPE F F F F``, ``COUNT 1 1 1 1``, ``VIEWPOINT 0 0 0 1 0 0 0``), float32 data, intensity in
[0, 1]; ``DATA binary_compressed`` by default. ``intensity_format`` may store the intensity
as float32 0-255 or as uint8 instead (``SIZE 4 4 4 1``, ``TYPE F F F U``), as other sensors
do; the reader's scale rule maps both back. ``pypcd4`` builds the record array; the LZF
block is always written compressed (``pypcd4`` falls back to plain binary when LZF cannot
shrink the data, which would change the DATA mode behind the caller's back), and ``ascii``
prints floats with ``%.9g`` so that float32 values survive exactly (``pypcd4`` uses ``%.10f``).
"""

import contextlib
import dataclasses
import io
import logging
import struct
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Literal

import lzf
import numpy as np
import pypcd4
from numpy.typing import ArrayLike

from irujax import atomic
from irujax.errors import DataFormatError
from irujax.io._files import MiB, open_regular_file

log = logging.getLogger(__name__)

DATA_MODES = ("ascii", "binary", "binary_compressed")
INTENSITY_FORMATS = ("float", "float255", "uint8")
"""How ``encode_pcd`` may store intensity (float32 [0, 1], float32 [0, 255], uint8)."""

_PCD_TYPES = {
    ("F", 4): np.float32,
    ("F", 8): np.float64,
    ("U", 1): np.uint8,
    ("U", 2): np.uint16,
    ("U", 4): np.uint32,
    ("U", 8): np.uint64,
    ("I", 1): np.int8,
    ("I", 2): np.int16,
    ("I", 4): np.int32,
    ("I", 8): np.int64,
}

_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
                "POINTS", "DATA")
_MAX_HEADER_BYTES = 64 * 1024

MAX_RANGE_M = 1000.0
"""Points farther than this from the sensor origin (metres) are dropped and reported."""
MAX_FILE_BYTES = 2048 * MiB
"""Larger files are refused unread (a real roadside scan is about 1 MB)."""
MAX_POINTS = 4 * 1024 * 1024
"""Most points one frame may declare (a DAIR-V2X roadside scan holds about 1e5; a 128-beam
organised scan 262,144). Read at call time, as Pillow reads ``Image.MAX_IMAGE_PIXELS``, so
that ``irujax ... --max-points N`` (``point_limit``) reaches the reader threads of a run."""
MAX_ASCII_BYTES = 64 * MiB
"""Largest ascii data block (about 1.5 million x y z intensity lines); parsing text takes
several times its size in memory, so larger clouds must be binary."""
MAX_VALUES_PER_POINT = 1024
"""Largest sum of COUNT over the fields (descriptor clouds such as SHOT-352 stay below it)."""
_LZF_MAX_RATIO = 90
"""LZF expands at most ~88x (a 3-byte back reference copies 264 bytes); more is corruption."""


@contextlib.contextmanager
def point_limit(max_points: int | None) -> Iterator[None]:
    """Sets ``MAX_POINTS`` (every thread's default) while the block runs; None keeps it.

    Raises:
      ValueError: ``max_points`` < 1.
    """
    global MAX_POINTS
    if max_points is None:
        yield
        return
    if isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 1:
        raise ValueError(f"max_points must be an integer >= 1, got {max_points!r}")
    old, MAX_POINTS = MAX_POINTS, max_points
    try:
        yield
    finally:
        MAX_POINTS = old


@dataclasses.dataclass(frozen=True, eq=False)
class PointCloud:
    """A point cloud read from a PCD file.

    Attributes:
      points: (N, 3) float32 x, y, z (metres), non-finite rows removed.
      intensity: (N,) float32 in [0, 1] (see the module docstring for the scale rule).
      num_nan_dropped: rows removed because x, y, z or intensity was NaN or infinite.
      num_out_of_range_dropped: rows removed because the point lies farther than
        ``MAX_RANGE_M`` from the sensor origin.
      num_origin_dropped: rows removed because the point is exactly (0, 0, 0).
      fields: the file's FIELDS, in order.
      data_mode: the file's DATA mode (``ascii``, ``binary`` or ``binary_compressed``).
      width: WIDTH of the file (points per row of an organized cloud).
      height: HEIGHT of the file (> 1 for an organized cloud; rows are flattened row-major).
      intensity_scale: the factor the stored intensity was multiplied by (1, 1/255, 1/65535;
        0 when the file had no intensity and ``missing_intensity="zeros"`` was asked for).
      extra: the other fields (finite rows only), e.g. ``timestamp``; (N,) or (N, COUNT).
      warnings: repaired oddities, one line each.
    """

    points: np.ndarray
    intensity: np.ndarray
    num_nan_dropped: int
    fields: tuple[str, ...]
    data_mode: str
    width: int
    height: int
    intensity_scale: float
    extra: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    num_out_of_range_dropped: int = 0
    num_origin_dropped: int = 0

    def __len__(self) -> int:
        return int(self.points.shape[0])


@dataclasses.dataclass(frozen=True)
class _Header:
    fields: tuple[str, ...]
    size: tuple[int, ...]
    type: tuple[str, ...]
    count: tuple[int, ...]
    width: int
    height: int
    points: int
    data: str
    viewpoint: tuple[float, ...]
    body_offset: int

    def row_bytes(self) -> int:
        """Bytes per point: sum of SIZE x COUNT (PCD rows are packed, no alignment)."""
        return sum(s * c for s, c in zip(self.size, self.count))


def _bad(path: Path, field: str, message: str) -> DataFormatError:
    return DataFormatError(message, path=path, field=field)


def _ints(path: Path, key: str, values: list[str], *, positive: bool) -> tuple[int, ...]:
    out = []
    for v in values:
        try:
            i = int(v)
        except ValueError:
            raise _bad(path, key, f"expected integers, got {' '.join(values)!r}") from None
        if i < (1 if positive else 0):
            raise _bad(path, key, f"expected {'positive' if positive else 'non-negative'} "
                       f"integers, got {' '.join(values)!r}")
        out.append(i)
    return tuple(out)


def _parse_header(path: Path, raw: bytes, *, complete: bool = True) -> _Header:
    """Parses and checks the header; returns it with the offset of the data.

    ``raw``: the file's first bytes (``complete``: the whole file); a header line must end
    within them.
    """
    entries: dict[str, list[str]] = {}
    pos = 0
    data_seen = False
    while pos < len(raw) and pos < _MAX_HEADER_BYTES:
        end = raw.find(b"\n", pos)
        if end < 0 and not complete:
            raise _bad(path, "header", f"not a PCD file (no end of line within the first "
                       f"{len(raw)} bytes)")
        end = len(raw) if end < 0 else end
        line_bytes = raw[pos:end]
        pos = end + 1
        try:
            line = line_bytes.decode("ascii").strip()
        except UnicodeDecodeError:
            raise _bad(path, "header",
                       "not a PCD file (binary bytes before the DATA line)") from None
        if not line or line.startswith("#"):
            continue
        key, _, rest = line.partition(" ")
        key = key.upper()
        if key not in _HEADER_KEYS:
            raise _bad(path, "header", f"unexpected header line {line[:60]!r}")
        if key in entries:
            raise _bad(path, key, "appears twice in the header")
        entries[key] = rest.split()
        if key == "DATA":
            data_seen = True
            break
    if not data_seen:
        if not entries:
            raise _bad(path, "header", "not a PCD file (no header lines)")
        raise _bad(path, "DATA", "header has no DATA line (file truncated or not a PCD file)")

    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH"):
        if key not in entries:
            raise _bad(path, key, "missing from the header")
    fields = tuple(entries["FIELDS"])
    if not fields:
        raise _bad(path, "FIELDS", "is empty")
    named = [f for f in fields if f != "_"]  # "_" is PCL's padding and may repeat
    if len(set(named)) != len(named):
        raise _bad(path, "FIELDS", f"repeats a field name: {' '.join(fields)}")
    n = len(fields)
    size = _ints(path, "SIZE", entries["SIZE"], positive=True)
    types = tuple(t.upper() for t in entries["TYPE"])
    count = (_ints(path, "COUNT", entries["COUNT"], positive=True) if "COUNT" in entries
             else (1,) * n)
    for key, vals in (("SIZE", size), ("TYPE", types), ("COUNT", count)):
        if len(vals) != n:
            raise _bad(path, key, f"has {len(vals)} entries for {n} FIELDS ({' '.join(fields)})")
    if sum(count) > MAX_VALUES_PER_POINT:
        raise _bad(path, "COUNT", f"{sum(count)} values per point (sum of COUNT); more than the "
                   f"{MAX_VALUES_PER_POINT} any point cloud here has")
    for f, s, t in zip(fields, size, types):
        if (t, s) not in _PCD_TYPES:
            key = "TYPE" if t not in ("F", "U", "I") else "SIZE"
            raise _bad(path, key, f"field {f!r} has TYPE {t} with SIZE {s}, which is not a "
                       "supported type (F 4/8, U or I 1/2/4/8)")
    (width,) = _ints(path, "WIDTH", entries["WIDTH"][:1] or ["?"], positive=False)
    height = 1
    if "HEIGHT" in entries:
        (height,) = _ints(path, "HEIGHT", entries["HEIGHT"][:1] or ["?"], positive=False)
    if "POINTS" in entries:
        (points,) = _ints(path, "POINTS", entries["POINTS"][:1] or ["?"], positive=False)
        if points != width * height:
            raise _bad(path, "POINTS", f"says {points} but WIDTH x HEIGHT = {width} x {height} "
                       f"= {width * height}")
    else:
        points = width * height
    data = (entries["DATA"] or ["?"])[0].lower()
    if data not in DATA_MODES:
        raise _bad(path, "DATA", f"unknown mode {data!r}; expected one of {', '.join(DATA_MODES)}")
    viewpoint = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    if "VIEWPOINT" in entries:
        try:
            viewpoint = tuple(float(v) for v in entries["VIEWPOINT"])
        except ValueError:
            raise _bad(path, "VIEWPOINT", "expected 7 numbers") from None
        if len(viewpoint) != 7:
            raise _bad(path, "VIEWPOINT", f"expected 7 numbers, got {len(viewpoint)}")
    for axis in ("x", "y", "z"):
        if axis not in fields:
            raise _bad(path, "FIELDS", f"has no {axis!r} field (fields: {' '.join(fields)})")
        if count[fields.index(axis)] != 1:
            raise _bad(path, "COUNT", f"field {axis!r} must have COUNT 1")
    if "intensity" in fields and count[fields.index("intensity")] != 1:
        raise _bad(path, "COUNT", "field 'intensity' must have COUNT 1")
    return _Header(fields, size, types, count, width, height, points, data, viewpoint, pos)


def _padding_limit(data_bytes: int) -> int:
    """Most bytes of padding accepted after the data: PCL's writers leave a few KB of zeros
    behind a binary_compressed block (at most the uncompressed size they reserved)."""
    return max(64 * 1024, data_bytes)


def _read_body(path: Path, f, header: _Header, body_size: int, max_points: int) -> bytes:
    """Reads the data after the header, having checked first, against the file size, that it
    can hold what the header says and not much more; never more than that is read, so memory
    is bounded by what a valid file of ``max_points`` points needs (a file padded to 2 GiB,
    or 2 GiB of zeros, fails here in milliseconds).

    The messages are those of ``_check_body``, which then checks the bytes themselves.
    """
    row = header.row_bytes()
    expected = header.points * row
    if header.data == "binary":
        if body_size < expected:
            raise _bad(path, "DATA", f"binary data truncated: {body_size} bytes for "
                       f"POINTS {header.points} x {row} bytes per point = {expected}")
        if body_size - expected > _padding_limit(expected):
            raise _bad(path, "POINTS", f"{body_size - expected} bytes of data after the "
                       f"{header.points} points the header announces (POINTS, WIDTH or SIZE is "
                       "wrong)")
    elif header.data == "binary_compressed" and header.points:
        if body_size < 8:
            raise _bad(path, "DATA", "binary_compressed data truncated (no size words)")
        compressed, uncompressed = struct.unpack("<II", f.read(8))
        f.seek(-8, io.SEEK_CUR)
        if uncompressed != expected:
            raise _bad(path, "POINTS", f"compressed block holds {uncompressed} bytes but POINTS "
                       f"{header.points} x {row} bytes per point = {expected} "
                       "(POINTS, WIDTH or SIZE is wrong)")
        if body_size - 8 < compressed:
            raise _bad(path, "DATA", f"binary_compressed data truncated: {body_size - 8} of "
                       f"{compressed} compressed bytes present")
        if uncompressed > _LZF_MAX_RATIO * compressed or \
                compressed > uncompressed + uncompressed // 16 + 64:  # fmt: skip
            raise _bad(path, "DATA", f"corrupt binary_compressed block: {compressed} LZF bytes "
                       f"cannot expand to the {uncompressed} the size word announces")
        if body_size - 8 - compressed > _padding_limit(expected):
            raise _bad(path, "DATA", f"{body_size - 8 - compressed} unexpected bytes after the "
                       "compressed block")
    elif header.data == "ascii":
        if body_size > MAX_ASCII_BYTES:
            raise _bad(path, "DATA", f"{body_size} bytes of ascii data, more than the "
                       f"{MAX_ASCII_BYTES // MiB} MiB read as text (store large clouds as binary)")
        # printed by any writer, a value takes at most about 32 bytes
        most = header.points * (sum(header.count) * 64 + 2) + _padding_limit(0)
        if body_size > most:
            raise _bad(path, "POINTS", f"{body_size} bytes of ascii data for POINTS "
                       f"{header.points} (at most about {most} expected)")
    if header.points > max_points:  # data that can hold them, but too many for one frame
        raise _bad(path, "POINTS", f"{header.points} points in one frame, more than the limit of "
                   f"{max_points} (a roadside scan holds about 1e5; raise it with --max-points)")
    data = f.read(body_size)
    if len(data) != body_size:  # the file changed while it was read
        raise _bad(path, "DATA", f"data truncated while reading ({len(data)} of {body_size} "
                   "bytes)")
    return data


def _check_body(path: Path, header: _Header, body: bytes) -> bytes:
    """Checks that the data holds exactly POINTS rows; returns the body pypcd4 should see."""
    row = header.row_bytes()
    expected = header.points * row
    if header.data == "binary":
        if len(body) < expected:
            raise _bad(path, "DATA", f"binary data truncated: {len(body)} bytes for "
                       f"POINTS {header.points} x {row} bytes per point = {expected}")
        tail = body[expected:]
        if tail.strip(b"\0 \t\r\n"):
            raise _bad(path, "POINTS", f"{len(tail)} bytes of data after the {header.points} "
                       "points the header announces (POINTS, WIDTH or SIZE is wrong)")
        return body[:expected]
    if header.data == "binary_compressed":
        if header.points == 0:
            return b""
        if len(body) < 8:
            raise _bad(path, "DATA", "binary_compressed data truncated (no size words)")
        compressed, uncompressed = struct.unpack("<II", body[:8])
        if uncompressed != expected:
            raise _bad(path, "POINTS", f"compressed block holds {uncompressed} bytes but POINTS "
                       f"{header.points} x {row} bytes per point = {expected} "
                       "(POINTS, WIDTH or SIZE is wrong)")
        if len(body) - 8 < compressed:
            raise _bad(path, "DATA", f"binary_compressed data truncated: {len(body) - 8} of "
                       f"{compressed} compressed bytes present")
        if uncompressed > _LZF_MAX_RATIO * compressed:
            raise _bad(path, "DATA", f"corrupt binary_compressed block: {compressed} LZF bytes "
                       f"cannot expand to the {uncompressed} the size word announces")
        tail = body[8 + compressed:]
        if tail.strip(b"\0"):
            raise _bad(path, "DATA", f"{len(tail)} unexpected bytes after the compressed block")
        try:
            out = lzf.decompress(body[8:8 + compressed], uncompressed)
        except ValueError:
            out = None
        if out is None or len(out) != uncompressed:
            raise _bad(path, "DATA", "corrupt LZF data in the binary_compressed block")
        return body[:8 + compressed]
    # ascii: one point per line, sum(COUNT) numbers each; normalise runs of whitespace, since
    # pypcd4 splits on single spaces.
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        raise _bad(path, "DATA", "ascii data holds non-ASCII bytes") from None
    lines = [ln.split() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if len(lines) != header.points:
        raise _bad(path, "POINTS", f"says {header.points} but the ascii data has "
                   f"{len(lines)} lines")
    width = sum(header.count)
    for i, ln in enumerate(lines):
        if len(ln) != width:
            raise _bad(path, "DATA", f"ascii line {i + 1} of the data has {len(ln)} values; "
                       f"FIELDS/COUNT want {width}")
    return ("\n".join(" ".join(ln) for ln in lines) + "\n").encode("ascii")


def _decode(path: Path, header: _Header, body: bytes) -> tuple[np.ndarray, dict[str, list[str]]]:
    """Lets pypcd4 decode the checked body under a canonical header.

    Returns the record array and, for each header field, the names of its columns in it, taken
    by position (pypcd4 renames ``_`` fields and suffixes COUNT > 1 fields).
    """
    meta = {
        "fields": header.fields,
        "size": header.size,
        "type": header.type,
        "count": header.count,
        "width": header.width,
        "height": header.height,
        "points": header.points,
        "viewpoint": header.viewpoint,
        "data": header.data,
    }
    try:
        canonical = pypcd4.MetaData.model_validate(meta).compose_header().encode("ascii")
        pc = pypcd4.PointCloud.from_fileobj(io.BytesIO(canonical + body))
    except Exception as e:  # pypcd4 raises ValueError, RuntimeError, pydantic errors, ...
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise _bad(path, "DATA", f"cannot decode the {header.data} point data ({reason})") from None
    data = pc.pc_data
    if data.shape != (header.points,):
        data = np.reshape(data, (-1,))
    if data.shape[0] != header.points:
        raise _bad(path, "POINTS", f"says {header.points} but {data.shape[0]} points decoded")
    names = list(data.dtype.names or ())
    if len(names) != sum(header.count):
        raise _bad(path, "FIELDS", f"decoded {len(names)} columns for FIELDS/COUNT "
                   f"{' '.join(header.fields)} / {' '.join(map(str, header.count))}")
    columns: dict[str, list[str]] = {}
    k = 0
    for f, c in zip(header.fields, header.count):
        if f != "_":
            columns[f] = names[k:k + c]
        k += c
    return data, columns


def _intensity_scale(path: Path, values: np.ndarray, pcd_type: str) -> float:
    if values.size == 0:
        return 1.0
    lo, hi = float(values.min()), float(values.max())
    if lo < 0:
        raise _bad(path, "intensity", f"negative values (min {lo:g}); expected reflectivity "
                   "in [0, 1], 0-255 or 0-65535")
    if pcd_type == "F" and hi <= 1.0:
        return 1.0
    if hi <= 255.0:
        return 1.0 / 255.0
    if hi <= 65535.0:
        return 1.0 / 65535.0
    raise _bad(path, "intensity", f"values up to {hi:g}; expected reflectivity in [0, 1], "
               "0-255 or 0-65535")


def read_pcd(
    path: str | Path,
    *,
    missing_intensity: Literal["error", "zeros"] = "error",
    max_range_m: float | int | None = MAX_RANGE_M,
    max_points: int | None = None,
) -> PointCloud:
    """Reads a PCD file (any DATA mode, any extra fields) as float32 points + [0, 1] intensity.

    Args:
      path: the ``.pcd`` file.
      missing_intensity: what a cloud without an ``intensity`` field gets: ``"error"``
        (default) raises; ``"zeros"`` returns zero intensity and a warning.
      max_range_m: points farther than this from the origin (metres) are dropped and
        reported; None keeps every point that float32 can hold.
      max_points: most points one file may declare (None: the module's ``MAX_POINTS`` at
        the time of the call, which ``point_limit`` sets for a whole command).

    Raises:
      MissingDataError: the file does not exist.
      DataFormatError: malformed header, truncated or corrupt data, inconsistent
        POINTS/WIDTH/HEIGHT/SIZE/TYPE, no x/y/z or intensity field, intensity out of range,
        no usable point (all non-finite or out of range), not a regular file, too large.
    """
    if max_range_m is not None and not float(max_range_m) > 0:
        raise ValueError(f"max_range_m must be > 0 or None, got {max_range_m}")
    max_points = MAX_POINTS if max_points is None else int(max_points)
    path = Path(path)
    with open_regular_file(path, field="pointcloud_path", what="point cloud file",
                           max_bytes=MAX_FILE_BYTES) as (f, size):  # fmt: skip
        try:
            head = f.read(_MAX_HEADER_BYTES)
            header = _parse_header(path, head, complete=len(head) == size)
            f.seek(header.body_offset)
            raw_body = _read_body(path, f, header, max(0, size - header.body_offset), max_points)
        except OSError as e:
            raise _bad(path, "pointcloud_path", f"cannot read the point cloud file "
                       f"({e.strerror or e})") from None
    body = _check_body(path, header, raw_body)
    del raw_body
    data, columns = _decode(path, header, body)
    warnings: list[str] = []

    # hostile data holds signalling NaNs and values beyond float32: casting them must not
    # warn (a stray stderr line; an exception under -W error); isfinite sorts them out
    with np.errstate(invalid="ignore", over="ignore"):
        def col(name: str) -> np.ndarray:
            return np.asarray(data[columns[name][0]])

        xyz = np.stack([col(a).astype(np.float64) for a in ("x", "y", "z")], axis=1)
        xyz_finite = np.all(np.isfinite(xyz), axis=1)
        finite = xyz_finite.copy()
        has_intensity = "intensity" in header.fields
        if has_intensity:
            itype = header.type[header.fields.index("intensity")]
            raw_i = col("intensity").astype(np.float64)
            finite &= np.isfinite(raw_i)
        elif missing_intensity == "zeros":
            raw_i = np.zeros(header.points)
            itype = "F"
            warnings.append(f"{path}: intensity: no intensity field (fields: "
                            f"{' '.join(header.fields)}); intensity set to 0")
        else:
            raise _bad(path, "intensity", f"no intensity field (fields: "
                       f"{' '.join(header.fields)}); irujax needs x y z intensity")
        num_dropped = int(header.points - np.count_nonzero(finite))
        absxyz = np.abs(np.where(finite[:, None], xyz, 0.0))
        if max_range_m is None:
            bound = f"float32's range ({float(np.finfo(np.float32).max):.3g})"
            near = np.all(absxyz <= float(np.finfo(np.float32).max), axis=1)
        else:
            # range from the sensor origin; |coordinates| are capped first so that squares of
            # 1e300 do not overflow (anything past the cap is out of range anyway)
            bound = f"{float(max_range_m):g} m from the sensor"
            capped = np.minimum(absxyz, max(1e6, 2.0 * float(max_range_m)))
            near = np.sum(capped * capped, axis=1) <= float(max_range_m) ** 2
        # (0, 0, 0): what organised scans hold for "no return"; no LiDAR return lies there
        at_origin = finite & near & np.all(xyz == 0.0, axis=1) & (max_range_m is not None)
        num_origin = int(np.count_nonzero(at_origin))
        near &= ~at_origin
        far = finite & ~near & ~at_origin
        num_far = int(np.count_nonzero(far))
        if header.points and num_dropped + num_far + num_origin == header.points:
            causes = []
            if np.any(~xyz_finite):
                causes.append(f"{int(np.count_nonzero(~xyz_finite))} with non-finite x/y/z")
            if has_intensity and np.any(xyz_finite & ~np.isfinite(raw_i)):
                causes.append(f"{int(np.count_nonzero(xyz_finite & ~np.isfinite(raw_i)))} with "
                              "non-finite intensity")
            if num_far:
                causes.append(f"{num_far} beyond {bound}")
            if num_origin:
                causes.append(f"{num_origin} at the sensor origin (0, 0, 0)")
            only_intensity = np.all(xyz_finite) and not num_far and not num_origin
            raise _bad(path, "intensity" if only_intensity else "x/y/z",
                       f"no usable point: all {header.points} points dropped ({', '.join(causes)})")
        if num_dropped:
            warnings.append(f"{path}: {num_dropped} of {header.points} points have non-finite "
                            "coordinates or intensity; dropped")
        if num_far:
            big = float(np.max(absxyz[far]))
            warnings.append(f"{path}: {num_far} of {header.points} points lie beyond {bound} "
                            f"(|coordinate| up to {big:.3g} m); dropped")
        if num_origin:
            warnings.append(f"{path}: {num_origin} of {header.points} points lie at the sensor "
                            "origin (0, 0, 0), where no return can be (the no-return value of "
                            "organised scans); dropped")
        if header.points == 0:
            warnings.append(f"{path}: POINTS: the cloud holds no points")
        finite = finite & near
        kept_i = raw_i[finite]
        scale = _intensity_scale(path, kept_i, itype) if has_intensity else 0.0
        intensity = np.clip(kept_i * scale, 0.0, 1.0).astype(np.float32)
        if scale == 1.0:  # keep the stored float32 bits exactly
            intensity = col("intensity")[finite].astype(np.float32)

        points = np.ascontiguousarray(xyz[finite].astype(np.float32))
        if all(col(a).dtype == np.float32 for a in ("x", "y", "z")):  # exact bits, no detour
            points = np.stack([col(a)[finite] for a in ("x", "y", "z")], axis=1)
            points = np.ascontiguousarray(points, dtype=np.float32)
        extra: dict[str, np.ndarray] = {}
        for f, c in zip(header.fields, header.count):
            if f in ("x", "y", "z", "intensity", "_"):
                continue
            if c == 1:
                extra[f] = col(f)[finite]
            else:
                extra[f] = np.stack([np.asarray(data[n])[finite] for n in columns[f]], axis=1)
    for w in warnings:
        log.debug(w)
    return PointCloud(
        points=points,
        intensity=intensity,
        num_nan_dropped=num_dropped,
        num_out_of_range_dropped=num_far,
        num_origin_dropped=num_origin,
        fields=header.fields,
        data_mode=header.data,
        width=header.width,
        height=header.height,
        intensity_scale=float(scale),
        extra=MappingProxyType(extra),
        warnings=tuple(warnings),
    )


def encode_pcd(
    points: ArrayLike,
    intensity: ArrayLike,
    *,
    data: Literal["ascii", "binary", "binary_compressed"] = "binary_compressed",
    intensity_format: Literal["float", "float255", "uint8"] = "float",
) -> bytes:
    """The bytes of a PCD file holding float32 ``x y z`` and ``intensity`` (see ``write_pcd``).

    ``intensity_format`` is how the [0, 1] intensity is stored: ``"float"`` float32 as given
    (the real infrastructure scans), ``"float255"`` float32 times 255, ``"uint8"``
    ``round(255 I)`` as an unsigned byte (``TYPE U``, ``SIZE 1``). ``read_pcd`` maps all
    three back to [0, 1] (k/255 exactly for 8-bit steps).
    """
    if data not in DATA_MODES:
        raise ValueError(f"data must be one of {DATA_MODES}, got {data!r}")
    if intensity_format not in INTENSITY_FORMATS:
        raise ValueError(f"intensity_format must be one of {INTENSITY_FORMATS}, "
                         f"got {intensity_format!r}")
    pts = np.asarray(points)
    inten = np.asarray(intensity)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points: expected (N, 3), got {pts.shape}")
    if inten.shape != (pts.shape[0],):
        raise ValueError(f"intensity: expected ({pts.shape[0]},), got {inten.shape}")
    pts = pts.astype(np.float32)
    inten = inten.astype(np.float32)
    if not np.all(np.isfinite(pts)):
        raise ValueError("points: non-finite coordinates")
    if inten.size and not (np.all(np.isfinite(inten)) and inten.min() >= 0 and inten.max() <= 1):
        raise ValueError("intensity: expected finite values in [0, 1]")
    n = int(pts.shape[0])
    stored, size, kind = inten, 4, "F"
    if intensity_format == "float255":
        stored = (inten * np.float32(255.0)).astype(np.float32)
    elif intensity_format == "uint8":
        stored, size, kind = np.round(inten.astype(np.float64) * 255.0).astype(np.uint8), 1, "U"
    cloud = pypcd4.PointCloud.from_points(
        [pts[:, 0], pts[:, 1], pts[:, 2], stored],
        ("x", "y", "z", "intensity"),
        (np.float32,) * 3 + (stored.dtype.type,),
    )
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        "FIELDS x y z intensity\n"
        f"SIZE 4 4 4 {size}\n"
        f"TYPE F F F {kind}\n"
        "COUNT 1 1 1 1\n"
        f"WIDTH {n}\n"
        "HEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\n"
        f"DATA {data}\n"
    ).encode("ascii")
    records = cloud.pc_data
    if n == 0:
        return header
    if data == "binary":
        body = np.ascontiguousarray(records).tobytes()
    elif data == "binary_compressed":
        plain = b"".join(np.ascontiguousarray(records[f]).tobytes() for f in records.dtype.names)
        # LZF's worst case grows the input by about 1/32; give it room so that it never
        # refuses (python-lzf returns None when the output does not fit).
        packed = lzf.compress(plain, len(plain) + len(plain) // 16 + 64)
        body = struct.pack("<II", len(packed), len(plain)) + packed
    else:
        buf = io.BytesIO()
        table = np.stack([pts[:, 0], pts[:, 1], pts[:, 2], stored], axis=1).astype(np.float64)
        np.savetxt(buf, table, fmt="%.9g", delimiter=" ")
        body = buf.getvalue()
    return header + body


def write_pcd(
    path: str | Path,
    points: ArrayLike,
    intensity: ArrayLike,
    *,
    data: Literal["ascii", "binary", "binary_compressed"] = "binary_compressed",
    intensity_format: Literal["float", "float255", "uint8"] = "float",
) -> Path:
    """Writes float32 ``x y z intensity`` as a PCD file, atomically and byte-deterministically.

    The header is the one of the real DAIR-V2X infrastructure scans (module docstring).

    Args:
      path: the output file.
      points: (N, 3) finite coordinates (cast to float32).
      intensity: (N,) reflectivity in [0, 1] (cast to float32).
      data: ``binary_compressed`` (default, as the real scans), ``binary`` or ``ascii``.
      intensity_format: ``float`` (default), ``float255`` or ``uint8`` (see ``encode_pcd``).

    Raises:
      ValueError: wrong shapes, non-finite points, intensity outside [0, 1], unknown ``data``
        or ``intensity_format``.
    """
    return atomic.write_bytes(path, encode_pcd(points, intensity, data=data,
                                               intensity_format=intensity_format))
