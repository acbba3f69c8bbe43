"""``SpdWriter``: writes the V2X-Seq-SPD infrastructure-side layout exactly.

```
<root>/
  infrastructure-side/
    image/{frame_id}.jpg                      JPEG (Pillow, fixed quality, 4:2:0)
    velodyne/{frame_id}.pcd                   float32 x y z intensity, DATA binary_compressed
    calib/camera_intrinsic/{frame_id}.json    cam_K, cam_D, width, height, P = [K|0]
    calib/virtuallidar_to_camera/{frame_id}.json   rotation 3x3, translation 3x1
    calib/virtuallidar_to_world/{frame_id}.json    rotation 3x3, translation 3x1
    label/camera/{frame_id}.json              [] unless given through add_extra
    label/virtuallidar/{frame_id}.json        [] unless given through add_extra
    data_info.json                            written by close()
  maps/<intersection_loc>.json                write_map()
```

``data_info.json`` is a list (sorted by frame id) of dicts with every SPD key in the order of
The layout: paths relative to the side folder, ``image_timestamp`` /
``pointcloud_timestamp`` as 16-digit microsecond strings, ``valid_frames_splits`` (runs of
consecutive frame ids of the sequence), ``num_frames`` an int, ``sequence_id``.

Every file is written atomically; the same input gives byte-identical output (fixed JSON
formatting with ``repr`` floats, so calibrations read back exactly; deterministic JPEG and
PCD). The writer refuses a side folder that already holds files. It writes into ``root``
directly: to get an all-or-nothing output directory, give it the temporary directory of
``irujax.atomic.output_directory``.
"""

import dataclasses
import json
import re
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from irujax import atomic
from irujax.errors import OutputExistsError
from irujax.io.calib import extrinsic_json, intrinsic_json
from irujax.io.images import encode_jpeg, jpeg_size
from irujax.io.pcd import DATA_MODES, INTENSITY_FORMATS, encode_pcd
from irujax.io.v2x_map import write_v2x_map
from irujax.types import Calibration, VectorMap

SIDE = "infrastructure-side"

_FRAME_ID = re.compile(r"\d{6}")
_SEQUENCE_ID = re.compile(r"\d{4}")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_\-]*")


def _dumps(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, ensure_ascii=True, allow_nan=False) + "\n").encode("ascii")


@dataclasses.dataclass(frozen=True)
class _Entry:
    frame_id: str
    sequence_id: str
    intersection: str
    image_timestamp_us: int
    pointcloud_timestamp_us: int
    camera_ip: str
    camera_id: str
    lidar_id: str


def _check_timestamp(name: str, t: int) -> int:
    if isinstance(t, bool) or not isinstance(t, int | np.integer):
        raise ValueError(f"{name}: expected an int (microseconds), got {type(t).__name__}")
    t = int(t)
    if not 10**15 <= t < 10**16:
        raise ValueError(f"{name}: expected 16-digit microseconds since the epoch, got {t}")
    return t


def _runs(ids: list[str]) -> list[dict[str, str]]:
    """Runs of consecutive frame ids, as ``valid_frames_splits``."""
    runs: list[dict[str, str]] = []
    start = prev = None
    for fid in ids:
        n = int(fid)
        if prev is not None and n == prev + 1:
            prev = n
            continue
        if start is not None:
            runs.append({"start_frame_id": f"{start:06d}", "end_frame_id": f"{prev:06d}"})
        start = prev = n
    if start is not None:
        runs.append({"start_frame_id": f"{start:06d}", "end_frame_id": f"{prev:06d}"})
    return runs


class SpdWriter:
    """Writes frames, extras and maps in the SPD infrastructure-side layout.

    Args:
      root: the dataset root (``V2X-Seq-SPD/``); the side folder is ``root/infrastructure-side``.
      jpeg_quality: JPEG quality of images given as arrays.
      pcd_data: PCD DATA mode (``binary_compressed`` as the real scans, ``binary``, ``ascii``).
      pcd_intensity: how PCDs store intensity (``irujax.io.pcd.encode_pcd``: ``float`` as the
        real scans, ``float255``, ``uint8``).

    Raises:
      OutputExistsError: the side folder already holds files.

    Use as a context manager (``close()`` runs on normal exit only) or call ``close()``.
    """

    def __init__(
        self,
        root: str | Path,
        *,
        jpeg_quality: int = 90,
        pcd_data: Literal["ascii", "binary", "binary_compressed"] = "binary_compressed",
        pcd_intensity: Literal["float", "float255", "uint8"] = "float",
    ):
        if pcd_data not in DATA_MODES:
            raise ValueError(f"pcd_data must be one of {DATA_MODES}, got {pcd_data!r}")
        if pcd_intensity not in INTENSITY_FORMATS:
            raise ValueError(f"pcd_intensity must be one of {INTENSITY_FORMATS}, "
                             f"got {pcd_intensity!r}")
        if not 1 <= jpeg_quality <= 95:
            raise ValueError(f"jpeg_quality must be in [1, 95], got {jpeg_quality}")
        self.root = Path(root)
        self.side_root = self.root / SIDE
        side = self.side_root
        if side.exists() and (not side.is_dir() or any(side.iterdir())):
            raise OutputExistsError("already holds files; write a new dataset into an empty "
                                    "directory", path=self.side_root, field="root")
        self.jpeg_quality = int(jpeg_quality)
        self.pcd_data = pcd_data
        self.pcd_intensity = pcd_intensity
        self._entries: dict[str, _Entry] = {}
        self._extras: set[str] = set()
        self._maps: set[str] = set()
        self._closed = False

    # -- frames ---------------------------------------------------------------------------

    def add_frame(
        self,
        *,
        frame_id: str,
        sequence_id: str,
        intersection: str,
        image: "ArrayLike | bytes",
        points: ArrayLike,
        intensity: ArrayLike,
        calibration: Calibration,
        image_timestamp_us: int,
        pointcloud_timestamp_us: int,
        camera_ip: str = "0_0_0_0",
        camera_id: str = "0",
        lidar_id: str = "0",
    ) -> None:
        """Writes one frame's image, point cloud and calibration files.

        Args:
          frame_id: 6-digit id, unique in the side (``"000123"``).
          sequence_id: 4-digit sequence id (``"0000"``).
          intersection: ``intersection_loc`` (letters, digits, ``_``, ``-``), e.g. ``yizhuang06``.
          image: (H, W, 3) uint8 RGB (encoded with ``jpeg_quality``), or JPEG bytes written
            as they are.
          points: (N, 3) x, y, z in the virtual-LiDAR frame (written as float32).
          intensity: (N,) reflectivity in [0, 1].
          calibration: with ``T_world_lidar`` (SPD has a world pose per frame); its
            ``image_size`` must match the image.
          image_timestamp_us, pointcloud_timestamp_us: 16-digit microseconds since the epoch.
          camera_ip, camera_id, lidar_id: the data_info fields of the same names (synthetic
            defaults).

        Raises:
          ValueError: a malformed id, timestamp, image, point cloud or calibration, or a
            frame id given twice.
        """
        self._check_open()
        if not (isinstance(frame_id, str) and _FRAME_ID.fullmatch(frame_id)):
            raise ValueError(f"frame_id: expected 6 digits, got {frame_id!r}")
        if frame_id in self._entries:
            raise ValueError(f"frame_id {frame_id} was added already")
        if not (isinstance(sequence_id, str) and _SEQUENCE_ID.fullmatch(sequence_id)):
            raise ValueError(f"sequence_id: expected 4 digits, got {sequence_id!r}")
        if not (isinstance(intersection, str) and _NAME.fullmatch(intersection)):
            raise ValueError(f"intersection: expected letters, digits, '_' or '-', got "
                             f"{intersection!r}")
        for name, value in (("camera_ip", camera_ip), ("camera_id", camera_id),
                            ("lidar_id", lidar_id)):
            if not isinstance(value, str):
                raise ValueError(f"{name}: expected a string, got {type(value).__name__}")
        t_img = _check_timestamp("image_timestamp_us", image_timestamp_us)
        t_pcd = _check_timestamp("pointcloud_timestamp_us", pointcloud_timestamp_us)
        if calibration.T_world_lidar is None:
            raise ValueError("calibration: the SPD layout needs T_world_lidar")
        width, height = calibration.image_size
        if isinstance(image, bytes | bytearray):
            jpeg = bytes(image)
            size = jpeg_size(jpeg)
        else:
            arr = np.asarray(image)
            if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
                raise ValueError(f"image: expected (H, W, 3) uint8 RGB, got {arr.shape} "
                                 f"{arr.dtype}")
            size = (arr.shape[1], arr.shape[0])
            jpeg = None
        if size != (width, height):
            raise ValueError(f"image is {size[0]}x{size[1]} but calibration.image_size is "
                             f"{width}x{height}")
        pcd = encode_pcd(points, intensity, data=self.pcd_data, intensity_format=self.pcd_intensity)
        if jpeg is None:
            jpeg = encode_jpeg(arr, quality=self.jpeg_quality)

        side = self.side_root
        atomic.write_bytes(side / "image" / f"{frame_id}.jpg", jpeg)
        atomic.write_bytes(side / "velodyne" / f"{frame_id}.pcd", pcd)
        atomic.write_bytes(side / "calib" / "camera_intrinsic" / f"{frame_id}.json",
                           _dumps(intrinsic_json(calibration)))
        atomic.write_bytes(side / "calib" / "virtuallidar_to_camera" / f"{frame_id}.json",
                           _dumps(extrinsic_json(calibration.T_cam_lidar)))
        atomic.write_bytes(side / "calib" / "virtuallidar_to_world" / f"{frame_id}.json",
                           _dumps(extrinsic_json(calibration.T_world_lidar)))
        self._entries[frame_id] = _Entry(frame_id, sequence_id, intersection, t_img, t_pcd,
                                         camera_ip, camera_id, lidar_id)

    # -- extras and maps ------------------------------------------------------------------

    def add_extra(self, relpath: str, data: bytes) -> Path:
        """Writes ``data`` at ``relpath`` inside the side folder (e.g. label images), atomically.

        ``label/camera/{id}.json`` and ``label/virtuallidar/{id}.json`` given here replace the
        empty label lists ``close()`` would write.

        Raises:
          ValueError: an absolute path, one leaving the side folder, one that a frame file or
            ``data_info.json`` uses, or one given twice.
        """
        self._check_open()
        p = PurePosixPath(relpath)
        if not relpath or p.is_absolute() or "\\" in relpath or any(part in ("..", ".", "")
                                                                    for part in p.parts):
            raise ValueError(f"relpath must be a plain relative path inside the side folder, "
                             f"got {relpath!r}")
        key = p.as_posix()
        reserved = key == "data_info.json" or p.parts[0] in ("image", "velodyne", "calib")
        if reserved:
            raise ValueError(f"relpath {relpath!r} is reserved for frame files / data_info.json")
        if key in self._extras:
            raise ValueError(f"relpath {relpath!r} was added already")
        self._extras.add(key)
        return atomic.write_bytes(self.side_root / key, bytes(data))

    def write_map(self, intersection: str, vmap_world: VectorMap) -> Path:
        """Writes ``maps/<intersection>.json`` next to the side folder (world frame).

        Raises:
          ValueError: a bad name, a map not in the world frame, or the same map twice.
        """
        self._check_open()
        if not (isinstance(intersection, str) and _NAME.fullmatch(intersection)):
            raise ValueError(f"intersection: expected letters, digits, '_' or '-', got "
                             f"{intersection!r}")
        if intersection in self._maps:
            raise ValueError(f"map {intersection!r} was written already")
        path = self.root / "maps" / f"{intersection}.json"
        if path.exists():
            raise OutputExistsError("exists already", path=path, field="intersection")
        self._maps.add(intersection)
        return write_v2x_map(path, vmap_world)

    # -- data_info ------------------------------------------------------------------------

    def close(self) -> Path:
        """Writes empty labels where none were given and ``data_info.json``; returns its path.

        Raises:
          ValueError: no frames, a sequence spanning several intersections, or timestamps
            that do not increase with the frame id inside a sequence.
        """
        self._check_open()
        if not self._entries:
            raise ValueError("no frames were added")
        by_seq: dict[str, list[_Entry]] = {}
        for fid in sorted(self._entries):
            e = self._entries[fid]
            by_seq.setdefault(e.sequence_id, []).append(e)
        splits: dict[str, list[dict[str, str]]] = {}
        for sid, entries in by_seq.items():
            places = {e.intersection for e in entries}
            if len(places) > 1:
                raise ValueError(f"sequence {sid} spans several intersections: {sorted(places)}")
            for a, b in zip(entries, entries[1:]):
                for name in ("pointcloud_timestamp_us", "image_timestamp_us"):
                    if getattr(b, name) <= getattr(a, name):
                        raise ValueError(f"sequence {sid}: {name} of frame {b.frame_id} "
                                         f"({getattr(b, name)}) is not after frame {a.frame_id} "
                                         f"({getattr(a, name)})")
            splits[sid] = _runs([e.frame_id for e in entries])
        info = []
        for fid in sorted(self._entries):
            e = self._entries[fid]
            for kind in ("camera", "virtuallidar"):
                rel = f"label/{kind}/{fid}.json"
                if rel not in self._extras:
                    atomic.write_bytes(self.side_root / rel, b"[]\n")
            info.append({
                "image_path": f"image/{fid}.jpg",
                "pointcloud_path": f"velodyne/{fid}.pcd",
                "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{fid}.json",
                "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{fid}.json",
                "calib_virtuallidar_to_world_path": f"calib/virtuallidar_to_world/{fid}.json",
                "label_camera_std_path": f"label/camera/{fid}.json",
                "label_lidar_std_path": f"label/virtuallidar/{fid}.json",
                "intersection_loc": e.intersection,
                "camera_ip": e.camera_ip,
                "camera_id": e.camera_id,
                "lidar_id": e.lidar_id,
                "image_timestamp": f"{e.image_timestamp_us:016d}",
                "pointcloud_timestamp": f"{e.pointcloud_timestamp_us:016d}",
                "frame_id": fid,
                "valid_frames_splits": splits[e.sequence_id],
                "num_frames": len(by_seq[e.sequence_id]),
                "sequence_id": e.sequence_id,
            })
        path = atomic.write_bytes(self.side_root / "data_info.json", _dumps(info))
        self._closed = True
        return path

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError("SpdWriter is closed")

    def __enter__(self) -> "SpdWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None and not self._closed:
            self.close()
        return False
