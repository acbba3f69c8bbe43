"""The irujax data model: the class table, calibration, frames, sequences, grids and vector maps.

Dimension key (suffixes used in array names inside function bodies, after Shazeer):

    N  points                      B  batch (frames of a chunk)
    H  image rows / grid rows      W  image columns / grid columns
    C  channels or classes         K  neighbours
    M  capacity (max elements)     P  polyline / polygon vertices
    F  frames                      D  spatial dimension (2 or 3)

Frames: the virtual-LiDAR frame of the V2X-Seq / DAIR-V2X infrastructure side (x forward into the
intersection, y left, z up; the ground is *not* at z = 0). Transforms are 4x4 matrices named
``T_dst_src`` that map homogeneous points from ``src`` to ``dst``: ``p_cam = T_cam_lidar @ p_lidar``.
Units: metres, radians, pixels; timestamps in integer microseconds since the Unix epoch.

Host-side records (``Calibration``, ``FrameRecord``, ``Frame``, ``Sequence``, ``VectorMap``) hold
NumPy arrays; they never enter ``jax.jit``. Stages take plain arrays.
"""

import dataclasses
import enum
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from jaxtyping import Array, Bool, Float, Int  # noqa: F401  (re-exported aliases for stages)

# --------------------------------------------------------------------------------------------
# The class table: one numbering for networks, rasters, metrics and exports.
# --------------------------------------------------------------------------------------------


class MapClass(enum.IntEnum):
    """Semantic classes. 0 is background; the three map classes follow in the evaluation's
    order (``irujax.metrics.evaluation``)."""

    BACKGROUND = 0
    LANE_DIVIDER = 1
    STOP_LINE = 2
    PED_CROSSING = 3


CLASS_NAMES: tuple[str, ...] = ("background", "lane_divider", "stop_line", "ped_crossing")
"""Class names indexed by class id."""

NUM_CLASSES: int = 4
"""Network output channels (background included)."""

MAP_CLASSES: tuple[MapClass, ...] = (
    MapClass.LANE_DIVIDER,
    MapClass.STOP_LINE,
    MapClass.PED_CROSSING,
)
"""The classes a map holds. The evaluation numbers them from 0: metric index = class id - 1."""

POLYLINE_CLASSES: tuple[MapClass, ...] = (MapClass.LANE_DIVIDER, MapClass.STOP_LINE)
POLYGON_CLASSES: tuple[MapClass, ...] = (MapClass.PED_CROSSING,)

CLASS_COLORS_RGB: Mapping[int, tuple[int, int, int]] = MappingProxyType(
    {
        MapClass.BACKGROUND: (0, 0, 0),
        MapClass.LANE_DIVIDER: (0, 200, 0),  # green, as in the paper's figures
        MapClass.STOP_LINE: (255, 215, 0),  # yellow
        MapClass.PED_CROSSING: (30, 100, 255),  # blue
    }
)
"""Display colours (paper: dividers green, stop lines yellow, crossings blue)."""


def class_id(name_or_id: "str | int") -> MapClass:
    """Returns the ``MapClass`` for a class name (``"stop_line"``) or id (``2``).

    >>> class_id("stop_line")
    <MapClass.STOP_LINE: 2>
    >>> int(class_id(3))
    3
    """
    if isinstance(name_or_id, str):
        try:
            return MapClass(CLASS_NAMES.index(name_or_id))
        except ValueError:
            raise ValueError(f"unknown class name {name_or_id!r}; expected one of {CLASS_NAMES}")
    return MapClass(int(name_or_id))


# --------------------------------------------------------------------------------------------
# Frames of reference that a map or an export can be in.
# --------------------------------------------------------------------------------------------

FRAME_LIDAR = "virtual_lidar"
"""The sequence's virtual-LiDAR (sensor) frame, metres."""
FRAME_WORLD = "world"
"""The SPD / DAIR world frame (UTM-50N minus a fixed offset; x east, y north), metres."""
FRAME_WGS84 = "wgs84"
"""Longitude / latitude in degrees (RFC 7946)."""


# --------------------------------------------------------------------------------------------
# Calibration
# --------------------------------------------------------------------------------------------


def _as_matrix(a: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    m = np.asarray(a, dtype=np.float64)
    if m.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {m.shape}")
    m = m.copy()
    m.flags.writeable = False
    return m


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """Intrinsics and extrinsics of one roadside camera + LiDAR pair.

    Attributes:
      K: (3, 3) pinhole intrinsics in pixels, ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``;
        fx != fy on DAIR-like cameras (non-square pixels).
      image_size: (width, height) in pixels of the images this calibration belongs to.
      T_cam_lidar: (4, 4) virtual-LiDAR -> camera, exactly as given in the file. Its rotation
        may be non-orthonormal; use it as given for 3D -> 2D projection,
        which is how the dataset's labels were made.
      T_cam_lidar_rigid: (4, 4) the same with its rotation orthonormalized (polar / SVD), for
        rigid operations (inverses, camera centre, BEV warps).
      distortion: (5,) plumb-bob coefficients (k1, k2, p1, p2, k3); official tools ignore them.
      T_world_lidar: (4, 4) virtual-LiDAR -> SPD world, as given, or None when the layout has
        no world pose (DAIR-V2X-I).
      T_world_lidar_rigid: orthonormalized copy of ``T_world_lidar`` or None.
      P: (3, 4) projection matrix from the intrinsics file, when present.
    """

    # Annotations name what the constructor accepts; after __post_init__ every matrix is a
    # read-only float64 np.ndarray of the documented shape and image_size a tuple of ints.
    K: ArrayLike
    image_size: "tuple[int, int] | list[int]"
    T_cam_lidar: ArrayLike
    T_cam_lidar_rigid: ArrayLike | None = None
    distortion: ArrayLike | None = None
    T_world_lidar: ArrayLike | None = None
    T_world_lidar_rigid: ArrayLike | None = None
    P: ArrayLike | None = None

    def __post_init__(self):
        from irujax import geometry  # local: geometry imports nothing from here at import time

        set_ = object.__setattr__
        set_(self, "K", _as_matrix(self.K, (3, 3), "K"))
        w, h = (int(v) for v in self.image_size)
        if w <= 0 or h <= 0:
            raise ValueError(f"image_size: expected positive (width, height), got {self.image_size}")
        set_(self, "image_size", (w, h))
        set_(self, "T_cam_lidar", _as_matrix(self.T_cam_lidar, (4, 4), "T_cam_lidar"))
        if self.T_cam_lidar_rigid is None:
            set_(self, "T_cam_lidar_rigid", geometry.rigidify(self.T_cam_lidar))
        else:
            set_(self, "T_cam_lidar_rigid", _as_matrix(self.T_cam_lidar_rigid, (4, 4), "T_cam_lidar_rigid"))
        dist = np.zeros(5) if self.distortion is None else self.distortion
        set_(self, "distortion", _as_matrix(np.ravel(dist), (5,), "distortion"))
        if self.T_world_lidar is not None:
            set_(self, "T_world_lidar", _as_matrix(self.T_world_lidar, (4, 4), "T_world_lidar"))
            if self.T_world_lidar_rigid is None:
                set_(self, "T_world_lidar_rigid", geometry.rigidify(self.T_world_lidar))
            else:
                set_(
                    self,
                    "T_world_lidar_rigid",
                    _as_matrix(self.T_world_lidar_rigid, (4, 4), "T_world_lidar_rigid"),
                )
        if self.P is not None:
            set_(self, "P", _as_matrix(self.P, (3, 4), "P"))

    @property
    def projection(self) -> np.ndarray:
        """(3, 4) ``K @ T_cam_lidar[:3]``: homogeneous LiDAR point -> homogeneous pixel."""
        return self.K @ self.T_cam_lidar[:3]

    @property
    def camera_center_lidar(self) -> np.ndarray:
        """(3,) camera centre in the LiDAR frame, from the rigid extrinsics."""
        from irujax import geometry

        return geometry.invert(self.T_cam_lidar_rigid)[:3, 3]

    def scaled(self, width: int, height: int) -> "Calibration":
        """The calibration of the same camera resampled to ``width`` x ``height`` pixels.

        Pixel centres are kept: ``u' = (u + 0.5) * width / W - 0.5``.
        """
        S = resample_matrix(self.image_size, (width, height))
        P = None if self.P is None else S @ self.P
        return dataclasses.replace(self, K=S @ self.K, image_size=(width, height), P=P)


def resample_matrix(from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """(3, 3) float64 map of pixel coordinates of an image of ``from_size`` = (W, H) to those of
    the same view resampled to ``to_size`` = (w, h), keeping pixel centres:
    ``u' = (u + 0.5) * w / W - 0.5`` (``Calibration.scaled``; ``S @ P`` projects into the
    resampled image)."""
    sx = to_size[0] / from_size[0]
    sy = to_size[1] / from_size[1]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# Frames and sequences
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class FrameRecord:
    """One frame of a sequence as listed on disk: ids, timestamps, paths, calibration.

    Nothing heavy is loaded; ``irujax.io`` turns a record into a ``Frame``.

    Attributes:
      frame_id: 6-digit id (file stem), e.g. ``"000123"``.
      sequence_id: 4-digit SPD sequence id, or ``""`` where the layout has none (DAIR-V2X-I).
      intersection: ``intersection_loc`` (e.g. ``"yizhuang06"``), or ``""`` when unknown.
      image_path: absolute path of the JPEG, or None when the frame has no image.
      pointcloud_path: absolute path of the PCD, or None when the frame has no point cloud.
      image_timestamp_us: image time, integer microseconds since the epoch, or None.
      pointcloud_timestamp_us: LiDAR time, integer microseconds since the epoch, or None.
      calibration: the frame's calibration.
    """

    frame_id: str
    sequence_id: str
    intersection: str
    image_path: Path | None
    pointcloud_path: Path | None
    image_timestamp_us: int | None
    pointcloud_timestamp_us: int | None
    calibration: Calibration


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """One loaded frame: the image and the point cloud of a paired record.

    Attributes:
      record: where it came from (ids, timestamps, calibration).
      points: (N, 3) float32 xyz in the virtual-LiDAR frame, metres; NaN rows already dropped.
      intensity: (N,) float32 reflectivity normalised to [0, 1].
      image: (H, W, 3) uint8 RGB, or None when the frame has no usable image.
    """

    record: FrameRecord
    points: np.ndarray | None
    intensity: np.ndarray | None
    image: np.ndarray | None

    @property
    def frame_id(self) -> str:
        return self.record.frame_id

    @property
    def calibration(self) -> Calibration:
        return self.record.calibration


@dataclasses.dataclass(frozen=True)
class PairingReport:
    """What pairing images with point clouds by nearest timestamp did, for one sequence.

    Attributes:
      tolerance_us: the pairing tolerance used.
      num_images: image entries seen.
      num_pointclouds: point-cloud entries seen.
      num_pairs: frames kept.
      dropped_image_ids: frame ids whose image found no point cloud within the tolerance.
      dropped_pointcloud_ids: frame ids whose point cloud found no image within the tolerance.
      offsets_us: image minus LiDAR time of each kept pair, in microseconds.
    """

    tolerance_us: int
    num_images: int
    num_pointclouds: int
    num_pairs: int
    dropped_image_ids: tuple[str, ...] = ()
    dropped_pointcloud_ids: tuple[str, ...] = ()
    offsets_us: tuple[int, ...] = ()


@dataclasses.dataclass(frozen=True, eq=False)
class Sequence:
    """A roadside sequence: paired frame records of one unit at one intersection.

    Attributes:
      sequence_id: SPD sequence id, or ``""``.
      intersection: ``intersection_loc``, or ``""`` when unknown.
      side_root: the side folder (``.../infrastructure-side``) that relative paths resolve in.
      records: the paired frames, in time order.
      pairing: what pairing kept and dropped.
      map_path: the V2X-Seq map JSON of the intersection, when one was found.
      warnings: repaired oddities (non-orthonormal rotations, NaN rows, ...), one line each.
    """

    sequence_id: str
    intersection: str
    side_root: Path
    records: tuple[FrameRecord, ...]
    pairing: PairingReport
    map_path: Path | None = None
    warnings: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[FrameRecord]:
        return iter(self.records)


# --------------------------------------------------------------------------------------------
# BEV grids
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """A regular BEV grid on the ground plane of the sensor frame.

    Cell ``(i, j)`` covers ``x in [x_min + i*cell, x_min + (i+1)*cell)`` and
    ``y in [y_min + j*cell, y_min + (j+1)*cell)`` (the paper's Eq. 2): arrays are indexed
    ``[i, j]`` = ``[x index, y index]``, shape ``(nx, ny)``. Pictures flip this for display.

    The default covers x in [10, 70) m, y in [-30, 30) m at 0.1 m: the 60 m x 60 m patch in
    front of the pole that holds the paper's 15-65 m distance bands.

    >>> g = GridSpec()
    >>> g.shape, g.center
    ((600, 600), (40.0, 0.0))
    """

    x_min: float = 10.0
    y_min: float = -30.0
    cell: float = 0.1
    nx: int = 600
    ny: int = 600

    def __post_init__(self):
        if not self.cell > 0:
            raise ValueError(f"GridSpec.cell must be > 0, got {self.cell}")
        if self.nx <= 0 or self.ny <= 0:
            raise ValueError(f"GridSpec.nx/ny must be > 0, got {(self.nx, self.ny)}")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.nx, self.ny)

    @property
    def x_max(self) -> float:
        return self.x_min + self.nx * self.cell

    @property
    def y_max(self) -> float:
        return self.y_min + self.ny * self.cell

    @property
    def center(self) -> tuple[float, float]:
        return (self.x_min + 0.5 * self.nx * self.cell, self.y_min + 0.5 * self.ny * self.cell)

    @classmethod
    def from_bounds(
        cls, x_min: float, x_max: float, y_min: float, y_max: float, cell: float
    ) -> "GridSpec":
        """The grid of ``cell``-sized cells covering the box (rounded up to whole cells)."""
        nx = int(np.ceil((x_max - x_min) / cell - 1e-9))
        ny = int(np.ceil((y_max - y_min) / cell - 1e-9))
        return cls(x_min=float(x_min), y_min=float(y_min), cell=float(cell), nx=nx, ny=ny)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """(nx,) x and (ny,) y of the cell centres, metres."""
        xs = self.x_min + (np.arange(self.nx) + 0.5) * self.cell
        ys = self.y_min + (np.arange(self.ny) + 0.5) * self.cell
        return xs, ys


# --------------------------------------------------------------------------------------------
# Vector maps
# --------------------------------------------------------------------------------------------

SOURCES = ("ground_truth", "camera", "lidar", "fusion", "ipm")
"""Where a map element came from. ``ipm``: camera-only mapping on an assumed ground plane."""


@dataclasses.dataclass(frozen=True, eq=False)
class MapElement:
    """One vector map element.

    Attributes:
      cls: the element's class (one of ``MAP_CLASSES``).
      points: (P, 2) or (P, 3) float64 vertices in the map's frame. A polyline for lane
        dividers and stop lines; for crossings the polygon's exterior ring, *not* closed
        (the first vertex is not repeated).
      confidence: in [0, 1]; 1.0 for ground truth.
      source: one of ``SOURCES``.
      frames_used: how many frames supported the element (0 when not applicable).
      element_id: a stable id within the map (e.g. the V2X-Seq key), or ``""``.
      attributes: free extra attributes: ``style`` (``"solid"``/``"dashed"``), ``color``, ...
    """

    # Accepted on construction: a class name or id, any (P, 2|3) array-like; stored as a
    # MapClass and a read-only float64 array.
    cls: "MapClass | int | str"
    points: ArrayLike
    confidence: float = 1.0
    source: str = "ground_truth"
    frames_used: int = 0
    element_id: str = ""
    attributes: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "cls", class_id(self.cls))
        if self.cls == MapClass.BACKGROUND:
            raise ValueError("a map element cannot be of class background")
        pts = np.array(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise ValueError(f"MapElement.points: expected (P, 2) or (P, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("MapElement.points: non-finite coordinates")
        pts.flags.writeable = False
        set_(self, "points", pts)
        if not 0.0 <= float(self.confidence) <= 1.0:
            raise ValueError(f"MapElement.confidence must be in [0, 1], got {self.confidence}")
        set_(self, "confidence", float(self.confidence))
        if self.source not in SOURCES:
            raise ValueError(f"MapElement.source must be one of {SOURCES}, got {self.source!r}")
        set_(self, "attributes", MappingProxyType(dict(self.attributes)))

    @property
    def is_polygon(self) -> bool:
        return self.cls in POLYGON_CLASSES

    @property
    def xy(self) -> np.ndarray:
        """(P, 2) the planar vertices."""
        return self.points[:, :2]


@dataclasses.dataclass(frozen=True, eq=False)
class VectorMap:
    """A vector map of one intersection.

    Attributes:
      elements: the elements, in a stable order.
      frame: the frame the coordinates are in (``FRAME_LIDAR``, ``FRAME_WORLD``, ...).
      meta: provenance: intersection, sequence, modality, frames used, config digest, ...
    """

    elements: "tuple[MapElement, ...] | list[MapElement]" = ()
    frame: str = FRAME_LIDAR
    meta: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "elements", tuple(self.elements))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    def __len__(self) -> int:
        return len(self.elements)

    def __iter__(self) -> Iterator[MapElement]:
        return iter(self.elements)

    def of_class(self, cls: "MapClass | int | str") -> tuple[MapElement, ...]:
        c = class_id(cls)
        return tuple(e for e in self.elements if e.cls == c)

    def counts(self) -> dict[str, int]:
        """Number of elements per map class name."""
        return {CLASS_NAMES[c]: len(self.of_class(c)) for c in MAP_CLASSES}

    def transformed(self, T_dst_src: np.ndarray, frame: str) -> "VectorMap":
        """The map with every vertex mapped by the 4x4 ``T_dst_src`` (2-D points get z = 0).

        2-D input stays 2-D (only x, y of the result are kept).
        """
        from irujax import geometry

        out = []
        for e in self.elements:
            p3 = e.points if e.points.shape[1] == 3 else np.c_[e.points, np.zeros(len(e.points))]
            q = geometry.apply(T_dst_src, p3)
            q = q if e.points.shape[1] == 3 else q[:, :2]
            out.append(dataclasses.replace(e, points=q))
        return VectorMap(tuple(out), frame=frame, meta=dict(self.meta))
