"""What a map saw: its coverage raster and the support of each element (``coverage.npz``).

A map says where the markings are; it does not say where it looked. Two maps of one
intersection differ wherever one of them saw less (fewer frames, a parked bus, rain), and a
comparison that takes every absence for a removal sends a crew for nothing. Every map irujax
writes therefore carries its evidence beside ``map.geojson``:

- ``lidar_points``: LiDAR ground returns per coverage cell, all frames together (the points the
  ground fit kept, i.e. the BEV statistics' point counts);
- ``camera_points``: ground samples the camera branch saw per cell (the camera votes of every
  class, background included: LiDAR ground points that projected into an image, and image
  pixels mapped by inverse perspective mapping);
- ``paint_points``: of the LiDAR ground returns, those in cells the LiDAR sees as paint
  (``irujax.fusion.CellLabels.paint``: at least ``irujax.fusion.EVIDENCE_MIN_CONTRAST`` times
  the asphalt level of their range ring, on the ground), whatever either network labelled
  there. Paint is
  physical evidence: a remap whose networks missed a marking still sees its paint, and a
  marking burnt off leaves asphalt. Absent from files of irujax before this raster (read as
  unknown);
- per element (in the order of ``map.geojson``): ``element_support``, the class evidence of
  the element's own cells (camera votes for its class + 1 per LiDAR label, the pipeline's
  ``CellLabels.support``) summed over the cells under it, and ``element_samples``, the ground
  samples under it (``samples`` below, summed over the same cells).

The raster is the map's BEV grid summed into blocks of about ``COVERAGE_CELL_M`` (0.5 m; the
block is a whole number of grid cells), in the sensor frame (``virtual_lidar``): cell
``(i, j)`` covers ``x in [x_min + i*cell, x_min + (i+1)*cell)``, ``y`` likewise, as
``irujax.types.GridSpec``. ``Coverage.samples`` is the per-cell maximum of the two counts:
the ground samples from whichever branch saw the place better (a paired frame gives the camera
a subset of the LiDAR's ground points; an image-only frame gives it pixels the LiDAR lacks).

The file is a deflated ``.npz`` (NumPy arrays, no pickles) written with fixed zip timestamps,
so that the same map gives the same bytes (``irujax map-many`` outputs must equal ``irujax map``'s).
"""

import dataclasses
import io
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from irujax import atomic
from irujax.errors import DataFormatError
from irujax.types import GridSpec, MapElement, VectorMap

COVERAGE_NAME = "coverage.npz"
"""The evidence file beside ``map.geojson``."""

COVERAGE_CELL_M = 0.5
"""Target size of a coverage cell (metres); the block is a whole number of BEV grid cells."""

FORMAT = "irujax-coverage/1"

_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


@dataclasses.dataclass(frozen=True, eq=False)
class Coverage:
    """A map's evidence (see the module docstring).

    Attributes:
      grid: the coverage raster's grid (sensor frame).
      lidar_points: (nx, ny) int64 LiDAR ground returns per cell.
      camera_points: (nx, ny) int64 ground samples the camera branch saw per cell.
      frames: frames that went into the map.
      modality: the modality the map was made with.
      element_ids: the map's element ids, in its order ("" where an element has none).
      element_support: (E,) class evidence under each element.
      element_samples: (E,) ground samples under each element.
      paint_points: (nx, ny) int64 LiDAR ground returns in paint cells, None when unknown (a
        file written before the raster existed).
    """

    grid: GridSpec
    lidar_points: np.ndarray
    camera_points: np.ndarray
    frames: int = 0
    modality: str = ""
    element_ids: tuple[str, ...] = ()
    element_support: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    element_samples: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    paint_points: np.ndarray | None = None

    @property
    def samples(self) -> np.ndarray:
        """(nx, ny) ground samples per cell from the branch that saw it better."""
        return np.maximum(self.lidar_points, self.camera_points)

    def _at(self, raster: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """``raster`` at the cells holding the (N, 2) sensor-frame points (0 outside)."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        g = self.grid
        i = np.floor((xy[:, 0] - g.x_min) / g.cell).astype(np.int64)
        j = np.floor((xy[:, 1] - g.y_min) / g.cell).astype(np.int64)
        inside = (i >= 0) & (i < g.nx) & (j >= 0) & (j < g.ny)
        out = np.zeros(len(xy), np.float64)
        out[inside] = raster[i[inside], j[inside]]
        return out

    def samples_at(self, xy: np.ndarray) -> np.ndarray:
        """Ground samples of the cells holding the (N, 2) sensor-frame points (0 outside)."""
        return self._at(self.samples, xy)

    def lidar_points_at(self, xy: np.ndarray) -> np.ndarray:
        """LiDAR ground returns of the cells holding the (N, 2) points (0 outside)."""
        return self._at(self.lidar_points, xy)

    def paint_fraction_at(self, xy: np.ndarray) -> np.ndarray | None:
        """Fraction of the LiDAR ground returns that are paint in the cells holding the (N, 2)
        points (0 where a cell has none or lies outside); None when the raster is unknown."""
        if self.paint_points is None:
            return None
        return self._at(self.paint_points / np.maximum(self.lidar_points, 1), xy)

    def observed_fraction(self, min_samples: float) -> float:
        """Fraction of the raster's cells with at least ``min_samples`` ground samples."""
        return float(np.mean(self.samples >= min_samples)) if self.samples.size else 0.0


def block_factor(grid: GridSpec, cell_m: float = COVERAGE_CELL_M) -> int:
    """Grid cells per coverage cell along each axis (at least 1)."""
    return max(1, int(round(cell_m / grid.cell)))


def block_sum(a: np.ndarray, k: int) -> np.ndarray:
    """(nx, ny) summed over k x k blocks (the last block of each axis may be partial)."""
    a = np.asarray(a, np.int64)
    nx, ny = a.shape
    px, py = -nx % k, -ny % k
    if px or py:
        a = np.pad(a, ((0, px), (0, py)))
    return a.reshape(a.shape[0] // k, k, a.shape[1] // k, k).sum(axis=(1, 3))


def coarse_grid(grid: GridSpec, k: int) -> GridSpec:
    """The grid of ``k`` x ``k`` blocks of ``grid`` (same origin)."""
    return GridSpec(x_min=grid.x_min, y_min=grid.y_min, cell=grid.cell * k,
                    nx=-(-grid.nx // k), ny=-(-grid.ny // k))  # fmt: skip


def footprint_points(e: MapElement, spacing: float) -> np.ndarray:
    """(N, 2) points covering an element: along a polyline every ``spacing`` metres (vertices
    included); a crossing's outline likewise plus its interior on a ``spacing`` lattice."""
    xy = np.asarray(e.xy, np.float64)
    ring = np.vstack([xy, xy[:1]]) if e.is_polygon else xy
    pts = [ring[:1]]
    for p, q in zip(ring[:-1], ring[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(q - p) / spacing)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        pts.append(p + t * (q - p))
    out = np.concatenate(pts)
    if e.is_polygon and len(xy) >= 3:
        from matplotlib.path import Path as MplPath

        lo, hi = xy.min(axis=0), xy.max(axis=0)
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0], spacing) + spacing / 2,
                             np.arange(lo[1], hi[1], spacing) + spacing / 2, indexing="ij")
        cand = np.c_[gx.ravel(), gy.ravel()]
        if len(cand):
            out = np.vstack([out, cand[MplPath(xy).contains_points(cand)]])
    return out


def _cells(points: np.ndarray, grid: GridSpec) -> np.ndarray:
    """Unique flat indices of the grid cells holding ``points`` (those inside the grid)."""
    i = np.floor((points[:, 0] - grid.x_min) / grid.cell).astype(np.int64)
    j = np.floor((points[:, 1] - grid.y_min) / grid.cell).astype(np.int64)
    keep = (i >= 0) & (i < grid.nx) & (j >= 0) & (j < grid.ny)
    return np.unique(i[keep] * grid.ny + j[keep])


def element_evidence(vmap: VectorMap, grid: GridSpec, support: np.ndarray,
                     samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``(support, samples)`` summed over the fine-grid cells under each element.

    ``support`` is (3, nx, ny), one channel per map class (lane divider, stop line, crossing),
    ``samples`` (nx, ny); an element takes the cells its footprint points (every half cell)
    fall in, and its own class's channel.
    """
    sup = np.zeros(len(vmap), np.float64)
    smp = np.zeros(len(vmap), np.float64)
    for k, e in enumerate(vmap.elements):
        cells = _cells(footprint_points(e, grid.cell / 2), grid)
        sup[k] = float(support[int(e.cls) - 1].reshape(-1)[cells].sum())
        smp[k] = float(samples.reshape(-1)[cells].sum())
    return sup, smp


def from_map_result(result: Any, grid: GridSpec, modality: str,
                    cell_m: float = COVERAGE_CELL_M) -> Coverage:  # fmt: skip
    """The coverage of a ``pipeline.MapResult`` mapped on ``grid``."""
    count = np.asarray(result.state.count, np.int64)
    camera = np.asarray(result.state.votes, np.int64).sum(axis=-1)
    painted = np.asarray(result.labels.paint, bool)
    k = block_factor(grid, cell_m)
    vmap = result.vector_map
    sup, smp = element_evidence(vmap, grid, np.asarray(result.labels.support, np.float64),
                                np.maximum(count, camera))  # fmt: skip
    return Coverage(grid=coarse_grid(grid, k), lidar_points=block_sum(count, k),
                    camera_points=block_sum(camera, k), frames=int(result.frames_used),
                    modality=modality,
                    element_ids=tuple(e.element_id or "" for e in vmap.elements),
                    element_support=sup, element_samples=smp,
                    paint_points=block_sum(np.where(painted, count, 0), k))  # fmt: skip


def to_bytes(cov: Coverage) -> bytes:
    """The ``.npz`` bytes of ``cov`` (deterministic: fixed member order and timestamps)."""
    g = cov.grid
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT),
        "frame": np.array("virtual_lidar"),
        "grid": np.array([g.x_min, g.y_min, g.cell, g.nx, g.ny], np.float64),
        "lidar_points": np.asarray(cov.lidar_points, np.int64),
        "camera_points": np.asarray(cov.camera_points, np.int64),
        "frames": np.array(int(cov.frames), np.int64),
        "modality": np.array(cov.modality),
        "element_ids": np.array(list(cov.element_ids), dtype=str).reshape(-1),
        "element_support": np.asarray(cov.element_support, np.float64).reshape(-1),
        "element_samples": np.asarray(cov.element_samples, np.float64).reshape(-1),
    }
    if cov.paint_points is not None:
        arrays["paint_points"] = np.asarray(cov.paint_points, np.int64)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, arr in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, arr, allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, member.getvalue())
    return buf.getvalue()


def write_coverage(path: str | Path, cov: Coverage) -> Path:
    """Writes ``cov`` to ``path`` atomically."""
    return atomic.write_bytes(path, to_bytes(cov))


def read_coverage(path: str | Path) -> Coverage:
    """Reads a ``coverage.npz`` (a one-line ``DataFormatError`` naming the field if it is bad)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise DataFormatError(f"unreadable coverage file ({type(e).__name__}: {e})",
                              path=path) from None  # fmt: skip
    for name in ("format", "grid", "lidar_points", "camera_points"):
        if name not in data:
            raise DataFormatError("missing array", path=path, field=name)
    if str(data["format"]) != FORMAT:
        raise DataFormatError(f"expected {FORMAT!r}, got {str(data['format'])!r}", path=path,
                              field="format")  # fmt: skip
    g = np.asarray(data["grid"], np.float64).reshape(-1)
    if g.size != 5 or not np.all(np.isfinite(g)) or g[2] <= 0 or g[3] < 1 or g[4] < 1:
        raise DataFormatError("expected [x_min, y_min, cell > 0, nx >= 1, ny >= 1]", path=path,
                              field="grid")  # fmt: skip
    grid = GridSpec(x_min=float(g[0]), y_min=float(g[1]), cell=float(g[2]), nx=int(g[3]),
                    ny=int(g[4]))  # fmt: skip
    rasters = {}
    for name in ("lidar_points", "camera_points", "paint_points"):
        if name not in data:  # paint_points: optional (older files)
            continue
        a = data[name]
        if a.shape != grid.shape or not np.issubdtype(a.dtype, np.integer) or (a < 0).any():
            raise DataFormatError(f"expected non-negative integers of shape {grid.shape}, got "
                                  f"{a.dtype} {a.shape}", path=path, field=name)  # fmt: skip
        rasters[name] = a.astype(np.int64)
    if "paint_points" in rasters and (rasters["paint_points"] > rasters["lidar_points"]).any():
        raise DataFormatError("more paint returns than LiDAR ground returns in a cell",
                              path=path, field="paint_points")  # fmt: skip
    ids = tuple(str(s) for s in data.get("element_ids", np.zeros(0, str)).reshape(-1))
    per_el = {}
    for name in ("element_support", "element_samples"):
        a = np.asarray(data.get(name, np.zeros(len(ids))), np.float64).reshape(-1)
        if len(a) != len(ids):
            raise DataFormatError(f"expected {len(ids)} values (one per element id), got "
                                  f"{len(a)}", path=path, field=name)  # fmt: skip
        per_el[name] = a
    return Coverage(grid=grid, frames=int(data.get("frames", 0)),
                    modality=str(data.get("modality", "")), element_ids=ids, **rasters,
                    **per_el)  # fmt: skip


def beside(map_path: str | Path) -> Path:
    """Where the coverage of the map at ``map_path`` lies (same folder)."""
    return Path(map_path).with_name(COVERAGE_NAME)


def read_beside(map_path: str | Path) -> Coverage | None:
    """The coverage beside ``map_path``, or None when the folder has none."""
    p = beside(map_path)
    return read_coverage(p) if p.is_file() else None
