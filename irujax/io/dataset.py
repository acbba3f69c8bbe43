"""Opening V2X-Seq-SPD, DAIR-V2X-C and DAIR-V2X-I infrastructure-side folders.

``open_dataset(path)`` accepts the dataset root (``V2X-Seq-SPD/``,
``cooperative-vehicle-infrastructure/``, the folder holding ``single-infrastructure-side/``) or
the side folder itself, reads its ``data_info.json`` (a JSON list of per-frame objects), checks
every entry and returns ``Sequence``s of paired (and unpaired) frames.

Rules:

- Layout: ``sequence_id`` in the entries -> V2X-Seq-SPD; ``batch_id`` / ``valid_batch_splits``
  / flat ``batch_start_id`` or a ``calib_virtuallidar_to_world_path`` without sequences ->
  DAIR-V2X-C; otherwise DAIR-V2X-I.
- Key names: the data's and the documentation's variants (docs/formats.md, quirk Q2) are all
  accepted: ``calib_camera_intrinsic_path`` / ``calib_camera_intrisinc_path``,
  ``calib_virtuallidar_to_camera_path`` / ``calib_virtuallidar_to_cam_path``,
  ``image_path`` / ``infrastructure_image_path`` and so on. Label keys are not needed (label
  files may be missing, as for the unreleased test split, quirk Q3).
- Paths are relative to the side folder; a path starting with the side folder's name
  (DAIR-V2X-C's root-relative ``infrastructure-side/image/000084.jpg``) is taken relative to
  the dataset root. Every path must stay inside the dataset root after normalisation (``..``
  and absolute paths elsewhere are errors): the text of ``data_info.json`` never reaches
  outside the root. Symbolic links *in the file system* are followed, so relinked image
  folders work (DAIR-V2X-C ships images as a separate archive folder); a
  referenced file that a link leads outside the root is read but reported in the sequence's
  warnings (never silently). Only regular files are read: a link to a device or a FIFO is an
  error, not an endless read.
- Timestamps: integer microseconds, as strings (or ints) parsed with Python ``int`` (never
  through JAX). Within a sequence, in frame-id order, neither time series may go backwards.
- Sequences: SPD by ``sequence_id``, DAIR-V2X-C by ``batch_id`` (else its batch split start),
  DAIR-V2X-I (no sequences) by ``intersection_loc``, one sequence per intersection (one for
  all entries when it is absent). ``valid_frames_splits`` / ``valid_batch_splits`` (or their
  flat variants) and ``num_frames`` (int or string) are checked against the entries: frames
  outside every split or a frame count that disagrees are reported, not dropped.
- Pairing (``irujax.io.pairing``): image <-> point cloud by nearest timestamp within the
  tolerance, one-to-one, per sequence; a record takes the id, point cloud and calibration of
  the entry whose point cloud it uses. Layouts without timestamps (DAIR-V2X-I) pair each
  entry's own image and point cloud, and say so. A sequence where nothing pairs (a sign of
  wrong units or clocks) is a warning that names the closest offset; with
  ``unpaired="drop"`` it is a ``PairingError`` (nothing would be left to map).
- Unpaired frames (``unpaired="keep"``, the default): a point cloud that no image paired
  with stays a record of its own (``image_path`` and ``image_timestamp_us`` None; it feeds the
  LiDAR branch), and so does an image that no point cloud paired with (``pointcloud_path``
  and ``pointcloud_timestamp_us`` None; the camera maps it by inverse perspective mapping),
  each with its own entry's id and calibration. ``Sequence.records`` is then every frame,
  paired or not, in time order: by LiDAR time, an image-only record by its image time (ties:
  records with a point cloud first, then data_info order); ``irujax.io.pairing.
  unpaired_sensor`` tells them apart. ``unpaired="drop"`` keeps the pairs only (what irujax
  did before). An unpaired frame whose file is missing (``missing_sensor_files="skip"``)
  has nothing left and is left out.
- Map: ``maps/<intersection_loc>.json`` next to the side folder (``Sequence.map_path``).
- Errors (one line, naming the file and the field, e.g. ``data_info.json: [12].image_path``):
  missing keys, malformed values, duplicate frame ids, timestamps going backwards, missing
  referenced files, paths leaving the root, unusable calibrations.
"""

import collections
import dataclasses
import logging
import os
import re
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np

from irujax.errors import ConfigError, DataFormatError, MissingDataError, PairingError
from irujax.io._files import read_file_bytes
from irujax.io.calib import MAX_JSON_BYTES, read_calibration, read_json
from irujax.io.images import image_size, read_image
from irujax.io.names import component_problem
from irujax.io.pairing import (
    closest_offset_us,
    frame_time_us,
    pair_by_timestamp,
    tolerance_us_from_ms,
    unpaired,
)
from irujax.io.pcd import read_pcd
from irujax.types import Calibration, Frame, FrameRecord, PairingReport, Sequence

log = logging.getLogger(__name__)

LAYOUT_SPD = "V2X-Seq-SPD"
LAYOUT_DAIR_C = "DAIR-V2X-C"
LAYOUT_DAIR_I = "DAIR-V2X-I"

SIDE_NAMES = ("infrastructure-side", "single-infrastructure-side")

# canonical name -> accepted data_info keys, canonical first
PATH_KEYS: dict[str, tuple[str, ...]] = {
    "image_path": ("image_path", "infrastructure_image_path"),
    "pointcloud_path": ("pointcloud_path", "infrastructure_pointcloud_path"),
    "calib_camera_intrinsic_path": ("calib_camera_intrinsic_path", "calib_camera_intrisinc_path"),
    "calib_virtuallidar_to_camera_path": ("calib_virtuallidar_to_camera_path",
                                          "calib_virtuallidar_to_cam_path"),
    "calib_virtuallidar_to_world_path": ("calib_virtuallidar_to_world_path",),
}
REQUIRED_PATHS = ("image_path", "pointcloud_path", "calib_camera_intrinsic_path",
                  "calib_virtuallidar_to_camera_path")
_BATCH_KEYS = ("batch_id", "valid_batch_splits", "batch_start_id", "batch_end_id")


@dataclasses.dataclass(frozen=True, eq=False)
class DatasetIndex:
    """What ``index_dataset`` found.

    Attributes:
      root: the dataset root (paths must stay inside it).
      side_root: the side folder that holds ``data_info.json``.
      data_info_path: the ``data_info.json`` read.
      layout: ``LAYOUT_SPD``, ``LAYOUT_DAIR_C`` or ``LAYOUT_DAIR_I``.
      num_entries: entries in ``data_info.json``.
      sequences: the paired sequences.
      warnings: dataset-level notes, one line each (sequence notes are in the sequences).
    """

    root: Path
    side_root: Path
    data_info_path: Path
    layout: str
    num_entries: int
    sequences: tuple[Sequence, ...]
    warnings: tuple[str, ...] = ()


@dataclasses.dataclass
class _Entry:
    index: int
    frame_id: str
    sequence_key: str
    intersection: str
    paths: dict[str, Path]
    image_timestamp_us: int | None
    pointcloud_timestamp_us: int | None
    splits: tuple[tuple[str, str], ...]
    num_frames: int | None
    missing: set = dataclasses.field(default_factory=set)  # sensor paths tolerated missing


def _abspath(p: str | Path) -> Path:
    return Path(os.path.normpath(os.path.abspath(p)))


def find_side(path: str | Path) -> tuple[Path, Path]:
    """(side folder, dataset root) for a dataset root, a side folder or a ``data_info.json``.

    Raises:
      MissingDataError: no ``data_info.json`` in the folder, in ``infrastructure-side/`` or in
        ``single-infrastructure-side/`` (or one level further down).
    """
    side, root, _ = _find_side(path)
    return side, root


def _is_file(p: Path) -> bool:
    try:
        return p.is_file()
    except OSError:  # permission denied, name too long, ...: not a usable file
        return False


def _is_dir(p: Path) -> bool:
    try:
        return p.is_dir()
    except OSError:
        return False


def _find_side(path: str | Path) -> tuple[Path, Path, list[str]]:
    notes: list[str] = []
    p = _abspath(path)
    try:
        exists = p.exists()
    except OSError as e:
        raise DataFormatError(f"cannot access ({e.strerror or e})", path=p,
                              field="DATA_DIR") from None
    if not exists:
        raise MissingDataError("no such file or directory", path=p, field="DATA_DIR")
    if _is_file(p):
        if p.name != "data_info.json":
            raise DataFormatError("expected a dataset directory or its data_info.json", path=p,
                                  field="DATA_DIR")
        side = p.parent
    elif _is_file(p / "data_info.json") and p.name != "cooperative":
        side = p
    else:
        found = [p / n for n in SIDE_NAMES if _is_file(p / n / "data_info.json")]
        if not found:
            try:
                children = sorted(c for c in p.iterdir() if _is_dir(c))
            except OSError as e:
                raise DataFormatError(f"cannot list the directory ({e.strerror or e})", path=p,
                                      field="DATA_DIR") from None
            found = [c / n for c in children for n in SIDE_NAMES
                     if _is_file(c / n / "data_info.json")]
        if not found:
            raise MissingDataError(
                "no data_info.json here, in infrastructure-side/ or in single-infrastructure-side/",
                path=p, field="data_info.json")
        if len(found) > 1:
            notes.append(f"{p}: several infrastructure sides ({', '.join(map(str, found))}); "
                         f"reading {found[0]}")
        side = found[0]
    parent = side.parent
    if side.name in SIDE_NAMES or _is_dir(parent / "maps") or _is_dir(parent / "cooperative"):
        return side, parent, notes
    return side, side, notes


_MAX_INT_DIGITS = 30  # ids, timestamps and counts longer than this are not numbers here


def _digits(s: str) -> bool:
    """``s`` is a short string of ASCII digits (``"²".isdigit()`` is true, ``int("²")`` fails)."""
    return 0 < len(s) <= _MAX_INT_DIGITS and s.isascii() and s.isdigit()


def _show(v: Any) -> str:
    """``repr(v)``, cut to one readable length for an error message."""
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def _same(a: Calibration, b: Calibration) -> bool:
    """Whether two calibrations hold the same values (bit for bit)."""
    def eq(x, y) -> bool:
        return (x is None) == (y is None) and (x is None or np.array_equal(x, y))

    return (tuple(a.image_size) == tuple(b.image_size) and eq(a.K, b.K)
            and eq(a.T_cam_lidar, b.T_cam_lidar) and eq(a.distortion, b.distortion)
            and eq(a.T_world_lidar, b.T_world_lidar) and eq(a.P, b.P))  # fmt: skip


def _id_key(fid: str) -> tuple[int, str]:
    return (int(fid), fid) if _digits(fid) else (-1, fid)


def _timestamp(info: Path, i: int, fid: str, e: dict, key: str) -> int | None:
    v = e.get(key)
    if v is None or v == "":
        return None
    if isinstance(v, bool):
        v = None
    elif isinstance(v, int):
        t = v
    elif isinstance(v, str) and _digits(v.strip()):
        t = int(v.strip())
    else:
        v = None
    if v is None:
        raise DataFormatError(f"expected integer microseconds (e.g. \"1626155124002000\"), got "
                              f"{_show(e.get(key))} (frame {fid})", path=info,
                              field=f"[{i}].{key}")
    if t < 0:
        raise DataFormatError(f"negative timestamp {t} (frame {fid})", path=info,
                              field=f"[{i}].{key}")
    return t


def _splits(info: Path, i: int, e: dict) -> tuple[tuple[str, str], ...]:
    out: list[tuple[str, str]] = []
    for key, a, b in (("valid_frames_splits", "start_frame_id", "end_frame_id"),
                      ("valid_batch_splits", "batch_start_id", "batch_end_id")):
        if key in e and e[key] not in (None, ""):
            v = e[key]
            if not isinstance(v, list):
                raise DataFormatError(f"expected a list of {{{a}, {b}}} objects, got "
                                      f"{type(v).__name__}", path=info, field=f"[{i}].{key}")
            for k, s in enumerate(v):
                if not (isinstance(s, dict) and isinstance(s.get(a), str | int)
                        and isinstance(s.get(b), str | int)):
                    raise DataFormatError(f"expected {{{a}, {b}}}, got {_show(s)}", path=info,
                                          field=f"[{i}].{key}[{k}]")
                out.append((str(s[a]), str(s[b])))
        elif a in e and b in e:  # the documentation's flat variant (docs/formats.md, Q2)
            out.append((str(e[a]), str(e[b])))
    return tuple(out)


def _num_frames(info: Path, i: int, e: dict) -> int | None:
    v = e.get("num_frames")
    if v is None or v == "":
        return None
    if isinstance(v, int) and not isinstance(v, bool):
        return v
    if isinstance(v, str) and _digits(v.strip()):
        return int(v.strip())
    raise DataFormatError(f"expected an integer (or a string of digits), got {_show(v)}",
                          path=info, field=f"[{i}].num_frames")


def _in_split(fid: str, split: tuple[str, str]) -> bool:
    a, b = split
    if _digits(fid) and _digits(a) and _digits(b):
        return int(a) <= int(fid) <= int(b)
    return a <= fid <= b


def _relink_hint(root: Path) -> str:
    for base in (root, root.parent):
        try:
            hits = sorted(c.name for c in base.iterdir()
                          if c.is_dir() and c.name.endswith("infrastructure-side-image"))
        except OSError:
            continue
        if hits:
            return f"; images may be in {base / hits[0]} (link it as image/)"
    return ""


SENSOR_FILES = ("image_path", "pointcloud_path")
"""The per-frame sensor files that ``missing_sensor_files="skip"`` tolerates."""


UNPAIRED_POLICIES = ("keep", "drop")
"""What ``index_dataset(unpaired=...)`` does with frames left unpaired (module docstring)."""


class _Reader:
    def __init__(self, path: str | Path, tolerance_ms: float | int,
                 missing_sensor_files: str = "error", unpaired: str = "keep",
                 distortion: str = "ignore"):  # fmt: skip
        if missing_sensor_files not in ("error", "skip"):
            raise ValueError(f"missing_sensor_files must be 'error' or 'skip', "
                             f"got {missing_sensor_files!r}")  # fmt: skip
        if unpaired not in UNPAIRED_POLICIES:
            raise ValueError(f"unpaired must be one of {UNPAIRED_POLICIES}, got {unpaired!r}")
        self.missing_sensor_files = missing_sensor_files
        self.unpaired = unpaired
        self.distortion = distortion
        try:
            self.tolerance_us = tolerance_us_from_ms(tolerance_ms)
        except ValueError as e:
            raise ConfigError(str(e), field="--tolerance-ms") from None
        self.side, self.root, self.warnings = _find_side(path)
        self.real_root = Path(os.path.realpath(self.root))
        self.info = self.side / "data_info.json"
        # calibration file paths -> (calibration, notes, the paths the notes name); files with
        # identical content share one parsed Calibration (and one set of notes)
        self._calib_cache: dict[tuple, tuple[Calibration, tuple[str, ...], tuple]] = {}
        self._content_cache: dict[tuple, tuple[Calibration, tuple[str, ...], tuple]] = {}

    # -- paths ----------------------------------------------------------------------------

    def resolve(self, i: int, fid: str, key: str, value: Any) -> Path:
        if not isinstance(value, str) or not value.strip():
            raise DataFormatError(f"expected a relative path, got {_show(value)} (frame {fid})",
                                  path=self.info, field=f"[{i}].{key}")
        rel = value.strip()
        if os.path.isabs(rel):
            cand = _abspath(rel)
        else:
            parts = PurePosixPath(rel).parts
            base = self.root if (self.root != self.side and parts and parts[0] == self.side.name) \
                else self.side
            cand = _abspath(base / rel)
        if cand != self.root and self.root not in cand.parents:
            raise DataFormatError(f"{_show(rel)} resolves to {_show(str(cand))}, outside the "
                                  f"dataset root {self.root} (frame {fid})", path=self.info,
                                  field=f"[{i}].{key}")
        return cand

    # -- entries --------------------------------------------------------------------------

    def parse_entries(self) -> tuple[str, list[_Entry]]:
        doc = read_json(self.info, field="data_info.json")
        if isinstance(doc, dict) and isinstance(doc.get("data_info"), list):
            doc = doc["data_info"]
        if not isinstance(doc, list):
            raise DataFormatError(f"expected a JSON list of per-frame objects, got "
                                  f"{type(doc).__name__}", path=self.info, field="data_info.json")
        if not doc:
            raise MissingDataError("lists no frames", path=self.info, field="data_info.json")
        for i, e in enumerate(doc):
            if not isinstance(e, dict):
                raise DataFormatError(f"expected an object, got {type(e).__name__}",
                                      path=self.info, field=f"[{i}]")
        if any("sequence_id" in e for e in doc):
            layout = LAYOUT_SPD
        elif any(k in e for e in doc for k in _BATCH_KEYS) or any(
                "calib_virtuallidar_to_world_path" in e for e in doc):
            layout = LAYOUT_DAIR_C
        else:
            layout = LAYOUT_DAIR_I
        entries = []
        first_index: dict[str, int] = {}
        for i, e in enumerate(doc):
            paths_raw: dict[str, Any] = {}
            for canon, aliases in PATH_KEYS.items():
                for k in aliases:
                    if k in e:
                        paths_raw[canon] = (k, e[k])
                        break
            fid = e.get("frame_id")
            if fid is None:
                src = paths_raw.get("pointcloud_path") or paths_raw.get("image_path")
                fid = PurePosixPath(str(src[1])).stem if src else None
            if isinstance(fid, int) and not isinstance(fid, bool):
                fid = f"{fid:06d}"
            if fid is None or fid == "":
                raise MissingDataError("missing (and no pointcloud_path to take it from)",
                                       path=self.info, field=f"[{i}].frame_id")
            if not isinstance(fid, str):
                raise DataFormatError(f"expected a string such as \"000123\", got {_show(fid)}",
                                      path=self.info, field=f"[{i}].frame_id")
            for canon in REQUIRED_PATHS:
                if canon not in paths_raw:
                    alt = " or ".join(PATH_KEYS[canon][1:])
                    raise MissingDataError(f"missing{f' (nor {alt})' if alt else ''} (frame {fid})",
                                           path=self.info, field=f"[{i}].{canon}")
            bad = component_problem(fid)
            if bad:
                raise DataFormatError(f"{_show(fid)} {bad}; a frame id must be a plain name "
                                      "(it names files)", path=self.info, field=f"[{i}].frame_id")
            if fid in first_index:
                raise DataFormatError(f"duplicate frame id {fid!r} (also entry "
                                      f"[{first_index[fid]}])",
                                      path=self.info, field=f"[{i}].frame_id")
            first_index[fid] = i
            paths = {canon: self.resolve(i, fid, k, v) for canon, (k, v) in paths_raw.items()}
            intersection = e.get("intersection_loc") or ""
            if not isinstance(intersection, str):
                raise DataFormatError(f"expected a string, got {_show(intersection)}",
                                      path=self.info, field=f"[{i}].intersection_loc")
            splits = _splits(self.info, i, e)
            if layout == LAYOUT_SPD:
                seq = e.get("sequence_id")
                if seq is None:
                    raise MissingDataError(f"missing (other entries have one) (frame {fid})",
                                           path=self.info, field=f"[{i}].sequence_id")
            elif layout == LAYOUT_DAIR_C:
                seq = e.get("batch_id")
                if seq is None and splits:
                    seq = splits[0][0]
                if seq is None:
                    seq = intersection
            else:
                seq = intersection
            if not isinstance(seq, str | int) or isinstance(seq, bool):
                raise DataFormatError(f"expected a string, got {_show(seq)}", path=self.info,
                                      field=f"[{i}].sequence_id")
            key = ("sequence_id" if layout == LAYOUT_SPD
                   else "batch_id" if layout == LAYOUT_DAIR_C and "batch_id" in e else None)
            bad = component_problem(str(seq)) if key else None
            if bad:
                raise DataFormatError(f"{_show(seq)} {bad}; a sequence id must be a plain name "
                                      "(it names output folders)", path=self.info,
                                      field=f"[{i}].{key}")
            entries.append(_Entry(
                index=i, frame_id=fid, sequence_key=str(seq), intersection=intersection.strip(),
                paths=paths,
                image_timestamp_us=_timestamp(self.info, i, fid, e, "image_timestamp"),
                pointcloud_timestamp_us=_timestamp(self.info, i, fid, e, "pointcloud_timestamp"),
                splits=splits, num_frames=_num_frames(self.info, i, e)))
        if layout == LAYOUT_DAIR_I:
            self.warnings.append(f"{self.info}: DAIR-V2X-I layout (no sequence ids): one "
                                 "sequence per intersection_loc")
        return layout, entries

    def check_files(self, e: _Entry) -> list[tuple[Path, Path]]:
        """Checks that the entry's files are regular files; returns (path, target) of those
        that symbolic links lead outside the dataset root."""
        outside = []
        for canon, p in e.paths.items():
            ref = f"referenced by {self.info} entry [{e.index}] (frame {e.frame_id})"
            try:
                ok, exists = p.is_file(), p.exists()
            except OSError as err:
                raise DataFormatError(f"cannot access ({err.strerror or err}); {ref}", path=p,
                                      field=canon) from None
            if not ok:
                hint = _relink_hint(self.root) if canon == "image_path" else ""
                if not exists and canon in SENSOR_FILES and self.missing_sensor_files == "skip":
                    e.missing.add(canon)  # the frame maps with its other sensor
                    continue
                if not exists:
                    raise MissingDataError(f"missing; {ref}{hint}", path=p, field=canon)
                raise DataFormatError(f"not a regular file; {ref}", path=p, field=canon)
            real = Path(os.path.realpath(p))
            if real != self.real_root and self.real_root not in real.parents:
                outside.append((p, real))
        return outside

    # -- calibration ----------------------------------------------------------------------

    @staticmethod
    def _calib_keys(e: _Entry) -> tuple:
        return (e.paths["calib_camera_intrinsic_path"],
                e.paths["calib_virtuallidar_to_camera_path"],
                e.paths.get("calib_virtuallidar_to_world_path"))

    def calibration(self, e: _Entry) -> tuple[Calibration, tuple[str, ...], tuple]:
        keys = self._calib_keys(e)
        if keys in self._calib_cache:
            return self._calib_cache[keys]
        content = tuple(None if p is None else read_file_bytes(
            p, field=canon, what="calibration file", max_bytes=MAX_JSON_BYTES)
            for p, canon in zip(keys, ("calib_camera_intrinsic_path",
                                       "calib_virtuallidar_to_camera_path",
                                       "calib_virtuallidar_to_world_path")))
        if content not in self._content_cache:
            notes: list[str] = []
            try:
                cal = read_calibration(*keys, notes=notes, distortion=self.distortion)
            except MissingDataError as err:
                if err.field not in ("width", "height"):
                    raise
                cal = read_calibration(*keys, image_size=image_size(e.paths["image_path"]),
                                       notes=notes, distortion=self.distortion)
            # other bytes, same values (numbers as strings, another layout): one calibration
            # (the file's own notes stay its own)
            cal = next((v[0] for v in self._content_cache.values() if _same(v[0], cal)), cal)
            self._content_cache[content] = (cal, tuple(notes), keys)
        self._calib_cache[keys] = self._content_cache[content]
        return self._calib_cache[keys]

    # -- sequences ------------------------------------------------------------------------

    def sequence(self, layout: str, key: str, entries: list[_Entry]) -> Sequence:
        entries = sorted(entries, key=lambda e: _id_key(e.frame_id))
        warnings: list[str] = []
        label = f"sequence {key!r}" if layout != LAYOUT_DAIR_I else \
            f"intersection {key!r}" if key else "all frames"
        outside: list[tuple[Path, Path]] = []
        for e in entries:
            outside += self.check_files(e)
        for canon, what in (("image_path", "image"), ("pointcloud_path", "point cloud")):
            gone = [e for e in entries if canon in e.missing]
            if gone:
                warnings.append(f"{label}: {len(gone)} {what} file(s) referenced by {self.info} "
                                f"are missing (e.g. {gone[0].paths[canon]}); those frames go "
                                "on without it")  # fmt: skip
        if outside:
            p, real = outside[0]
            warnings.append(f"{label}: {len(outside)} referenced file(s) are reached through "
                            f"symbolic links that lead outside the dataset root {self.root} "
                            f"(e.g. {p} -> {real}); followed")
        if layout != LAYOUT_DAIR_I:
            for name in ("pointcloud_timestamp", "image_timestamp"):
                prev = None
                for e in entries:
                    t = getattr(e, f"{name}_us")
                    if t is None:
                        continue
                    if prev is not None and t < getattr(prev, f"{name}_us"):
                        raise DataFormatError(
                            f"timestamps go backwards in {label}: frame {e.frame_id} at {t} is "
                            f"before frame {prev.frame_id} at {getattr(prev, f'{name}_us')}",
                            path=self.info, field=f"[{e.index}].{name}")
                    prev = e
        places = collections.Counter(e.intersection for e in entries if e.intersection)
        intersection = ""
        if places:
            intersection = sorted(places.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]
            if len(places) > 1:
                warnings.append(f"{label}: entries name several intersections "
                                f"{dict(sorted(places.items()))}; using {intersection!r}")
        splits = sorted({s for e in entries for s in e.splits})
        if splits:
            outside = [e.frame_id for e in entries
                       if not any(_in_split(e.frame_id, s) for s in splits)]
            if outside:
                warnings.append(f"{label}: {len(outside)} frame(s) outside every valid split "
                                f"{splits}: {', '.join(outside[:10])}"
                                f"{' ...' if len(outside) > 10 else ''}")
        counts = sorted({e.num_frames for e in entries if e.num_frames is not None})
        if counts and counts != [len(entries)]:
            warnings.append(f"{label}: num_frames says {', '.join(map(str, counts))} but "
                            f"data_info lists {len(entries)} entries")

        has_img = [e.image_timestamp_us is not None for e in entries]
        has_pc = [e.pointcloud_timestamp_us is not None for e in entries]
        same = [name for name, key in (("image", "image_timestamp_us"),
                                       ("point cloud", "pointcloud_timestamp_us"))
                if len(entries) > 1 and len({getattr(e, key) for e in entries}) == 1
                and getattr(entries[0], key) is not None]  # fmt: skip
        if same:  # nearest-timestamp pairing cannot tell such frames apart
            warnings.append(f"{label}: all {len(entries)} {' and '.join(same)} timestamps are "
                            "equal; each entry's image and point cloud paired by frame instead")
        if all(has_img) and all(has_pc) and not same:
            images = [(e.frame_id, e.image_timestamp_us) for e in entries]
            clouds = [(e.frame_id, e.pointcloud_timestamp_us) for e in entries]
            pairs, report = pair_by_timestamp(images, clouds, tolerance_us=self.tolerance_us)
            if not pairs:
                best = closest_offset_us(images, clouds)
                msg = (f"no image of {label} has a point cloud within "
                       f"{self.tolerance_us / 1000:g} ms (closest: {best / 1000:g} ms); check "
                       "the timestamps or raise --tolerance-ms")
                if self.unpaired == "drop":
                    raise PairingError(msg, path=self.info,
                                       field="image_timestamp/pointcloud_timestamp")  # fmt: skip
                warnings.append(f"{self.info}: image_timestamp/pointcloud_timestamp: {msg}; "
                                "every frame maps with one sensor")
            moved = sum(1 for i, j in pairs if i != j)
            if moved:
                warnings.append(f"{label}: {moved} image(s) paired with the point cloud of "
                                "another data_info entry (nearest timestamp)")
            if report.dropped_image_ids or report.dropped_pointcloud_ids:
                what = (f"{len(report.dropped_image_ids)} image(s) and "
                        f"{len(report.dropped_pointcloud_ids)} point cloud(s) with no partner "
                        f"within {self.tolerance_us / 1000:g} ms")
                warnings.append(
                    f"{label}: dropped {what}" if self.unpaired == "drop" else
                    f"{label}: {what} kept as one-sensor frames (a point cloud feeds the LiDAR "
                    "branch, an image the camera branch by inverse perspective mapping)")
        elif same or (not any(has_img) and not any(has_pc)):
            pairs = [(k, k) for k in range(len(entries))]
            report = PairingReport(tolerance_us=self.tolerance_us, num_images=len(entries),
                                   num_pointclouds=len(entries), num_pairs=len(entries))
            if not same:
                warnings.append(f"{label}: no timestamps; each entry's image and point cloud "
                                "paired by frame")
        else:
            e = next(e for e, a, b in zip(entries, has_img, has_pc) if not (a and b))
            name = "image_timestamp" if e.image_timestamp_us is None else "pointcloud_timestamp"
            raise MissingDataError(f"missing while other entries of {label} have timestamps "
                                   f"(frame {e.frame_id})", path=self.info,
                                   field=f"[{e.index}].{name}")

        # (image entry, point-cloud entry) per record; None for the sensor an unpaired one lacks
        frames: list[tuple[_Entry | None, _Entry | None]] = [(entries[i], entries[j])
                                                             for i, j in pairs]
        if self.unpaired == "keep":
            frames += [(None, entries[j]) for j in unpaired(len(entries), [j for _, j in pairs])
                       if "pointcloud_path" not in entries[j].missing]
            frames += [(entries[i], None) for i in unpaired(len(entries), [i for i, _ in pairs])
                       if "image_path" not in entries[i].missing]
        records = []
        notes: dict[str, list] = {}  # note -> [count, the paths it names, this sequence's paths]
        differing = 0
        for img_e, pc_e in frames:
            own = pc_e if pc_e is not None else img_e  # whose id and calibration the frame has
            cal, cal_notes, named = self.calibration(own)
            for n in cal_notes:
                notes.setdefault(n, [0, named, self._calib_keys(own)])[0] += 1
            if img_e is not None and img_e is not own and self.calibration(img_e)[0] is not cal:
                differing += 1
            records.append(FrameRecord(
                frame_id=own.frame_id, sequence_id=key if layout != LAYOUT_DAIR_I else "",
                intersection=intersection,
                image_path=(None if img_e is None or "image_path" in img_e.missing
                            else img_e.paths["image_path"]),
                pointcloud_path=(None if pc_e is None or "pointcloud_path" in pc_e.missing
                                 else pc_e.paths["pointcloud_path"]),
                image_timestamp_us=None if img_e is None else img_e.image_timestamp_us,
                pointcloud_timestamp_us=None if pc_e is None else pc_e.pointcloud_timestamp_us,
                calibration=cal))
        if len(records) > len(pairs):  # time order: by LiDAR time, image-only ones by theirs
            order = sorted(range(len(records)), key=lambda k: (
                frame_time_us(records[k]), records[k].pointcloud_timestamp_us is None, k))
            records = [records[k] for k in order]
        for n, (c, named, mine) in notes.items():
            for a, b in zip(named, mine):  # name a file of this sequence, not of another one
                if a is not None and b is not None:
                    n = n.replace(str(a), str(b))
            warnings.append(n if c == 1 else f"{n} (and {c - 1} more frame(s) with the same "
                            "calibration)")
        if differing:
            warnings.append(f"{label}: {differing} re-paired frame(s) whose image entry has a "
                            "different calibration; using the point cloud entry's")
        ncal = len({id(r.calibration) for r in records})
        if ncal > 1:
            warnings.append(f"{label}: {ncal} different calibrations among its frames")
        map_path = None
        safe = re.fullmatch(r"[A-Za-z0-9_.\-]+", intersection) and ".." not in intersection
        if intersection and safe:
            cand = self.side.parent / "maps" / f"{intersection}.json"
            if cand.is_file():
                map_path = cand
        for w in warnings:
            log.debug(w)
        return Sequence(sequence_id=key if layout != LAYOUT_DAIR_I else "",
                        intersection=intersection,
                        side_root=self.side, records=tuple(records), pairing=report,
                        map_path=map_path, warnings=tuple(warnings))


def index_dataset(path: str | Path, *, tolerance_ms: float | int = 50.0,
                  missing_sensor_files: str = "error",
                  unpaired: str = "keep",
                  distortion: str = "ignore") -> DatasetIndex:  # fmt: skip
    """Reads and checks a dataset's ``data_info.json``; pairs its sequences (module docstring).

    ``missing_sensor_files``: ``"error"`` (a referenced image or point cloud that does not
    exist is a ``MissingDataError``, what ``irujax info`` reports) or ``"skip"`` (such a frame
    keeps its other sensor, its record's path is None, and the sequence's warnings say how
    many were missing; what mapping uses so that one deleted file does not stop a run).
    Calibration files are always required. ``distortion``: what a non-zero ``cam_D`` gets,
    ``"ignore"`` (a note) or ``"error"`` (``irujax.io.calib.read_calibration``).

    ``unpaired``: ``"keep"`` (images and point clouds without a partner within the tolerance
    stay one-sensor records, in time order among the pairs) or ``"drop"`` (pairs only).

    Raises:
      MissingDataError, DataFormatError, CalibrationError, PairingError: one-line errors
        naming the file and the field.
    """
    r = _Reader(path, tolerance_ms, missing_sensor_files, unpaired, distortion)
    layout, entries = r.parse_entries()
    groups: dict[str, list[_Entry]] = {}
    for e in entries:
        groups.setdefault(e.sequence_key, []).append(e)
    seqs = [r.sequence(layout, k, groups[k]) for k in sorted(groups, key=lambda k: _id_key(k))]
    return DatasetIndex(root=r.root, side_root=r.side, data_info_path=r.info, layout=layout,
                        num_entries=len(entries), sequences=tuple(seqs), warnings=tuple(r.warnings))


def open_dataset(path: str | Path, *, tolerance_ms: float | int = 50.0,
                 missing_sensor_files: str = "error",
                 unpaired: str = "keep",
                 distortion: str = "ignore") -> list[Sequence]:  # fmt: skip
    """The sequences of an SPD / DAIR-V2X-C / DAIR-V2X-I infrastructure side.

    Args:
      path: the dataset root, the side folder, or its ``data_info.json``.
      tolerance_ms: largest image - LiDAR time difference a pair may have.
      missing_sensor_files: ``"error"`` or ``"skip"`` (see ``index_dataset``).
      unpaired: ``"keep"`` or ``"drop"`` (see ``index_dataset``).
      distortion: ``"ignore"`` or ``"error"`` (see ``index_dataset``).
    """
    return list(index_dataset(path, tolerance_ms=tolerance_ms,
                              missing_sensor_files=missing_sensor_files, unpaired=unpaired,
                              distortion=distortion).sequences)


def load_frame(record: FrameRecord, *,
               missing_intensity: Literal["error", "zeros"] = "error") -> Frame:
    """Reads a record's point cloud and image; the image size must match the calibration.

    Raises:
      MissingDataError, DataFormatError: unreadable files, an image whose size disagrees with
        the calibration's ``width``/``height``.
    """
    points = intensity = image = None
    if record.pointcloud_path is not None:
        pc = read_pcd(record.pointcloud_path, missing_intensity=missing_intensity)
        for w in pc.warnings:
            log.info(w)
        points, intensity = pc.points, pc.intensity
    if record.image_path is not None:
        notes: list[str] = []
        image = read_image(record.image_path, expected_size=record.calibration.image_size,
                           size_source=f"frame {record.frame_id}", notes=notes)
        for w in notes:
            log.info(w)
    return Frame(record=record, points=points, intensity=intensity, image=image)
