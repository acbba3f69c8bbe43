"""Frame helpers shared by the exports: sensor x/y -> east/north, local metres <-> lon/lat.

A map in the sensor frame is placed on the globe by two things the caller supplies:

- ``origin_latlon``: WGS84 latitude and longitude, degrees, of the map frame's origin (for a
  sensor-frame map: the LiDAR's position);
- optionally ``T_world_lidar``: its (orthonormalized) rotation turns sensor axes into the SPD
  world axes, which are east / north / up. Only the rotation is used; the
  translation is what ``origin_latlon`` says. Without it, sensor x / y are taken as east /
  north, and the files say so.

East/north metres map to lon/lat through an azimuthal-equidistant projection centred at the
origin (``pyproj``, WGS84 ellipsoid): exact distances and bearings from the origin, and an
exact inverse, so a round trip costs far below a millimetre.
"""

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from irujax import geometry

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""

AXES_ROTATED = "sensor axes rotated into east/north by the rotation of T_world_lidar"
AXES_ASSUMED = "no T_world_lidar given: sensor x taken as east and sensor y as north"


def check_origin(origin_latlon: ArrayIn) -> tuple[float, float]:
    """``(lat, lon)`` as floats, validated (|lat| < 90, |lon| <= 180)."""
    o = np.asarray(origin_latlon, dtype=np.float64).reshape(-1)
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin_latlon: expected (lat, lon) in degrees, got {origin_latlon!r}")
    lat, lon = float(o[0]), float(o[1])
    if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0):
        raise ValueError(f"origin_latlon: (lat, lon) out of range: {(lat, lon)}")
    return lat, lon


def check_T(T_world_lidar: ArrayIn) -> np.ndarray:
    """``T_world_lidar`` as a finite (4, 4) float64 array (ValueError otherwise)."""
    T = np.asarray(T_world_lidar, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_world_lidar: expected a finite (4, 4) matrix, got shape {T.shape}")
    return T


def rotation_en(T_world_lidar: ArrayIn | None) -> np.ndarray:
    """(3, 3) rotation from the map frame into east/north/up (identity without a transform)."""
    if T_world_lidar is None:
        return np.eye(3)
    return geometry.orthonormalize(check_T(T_world_lidar)[:3, :3])


def to_enu(points: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Map-frame points -> (P, 2) east/north and, for 3-D points, (P,) up (else None).

    2-D points are taken at z = 0 (so that ``from_enu`` inverts them exactly).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[1] == 2:
        return p @ R[:2, :2].T, None
    q = p @ R.T
    return q[:, :2], q[:, 2]


def from_enu(en: np.ndarray, up: np.ndarray | None, R: np.ndarray) -> np.ndarray:
    """Inverse of ``to_enu``: (P, 2) for 2-D input (``up`` None), else (P, 3)."""
    en = np.asarray(en, dtype=np.float64)
    if up is None:
        return np.linalg.solve(R[:2, :2], en.T).T
    q = np.c_[en, np.asarray(up, dtype=np.float64)]
    return q @ R  # R^T q, row-vector form


def aeqd_proj(lat: float, lon: float) -> str:
    """The PROJ string of the azimuthal-equidistant projection centred at (lat, lon)."""
    return f"+proj=aeqd +lat_0={lat!r} +lon_0={lon!r} +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"


@functools.lru_cache(maxsize=16)
def _transformers(lat: float, lon: float):
    import pyproj

    local = pyproj.CRS.from_proj4(aeqd_proj(lat, lon))
    fwd = pyproj.Transformer.from_crs(local, "EPSG:4326", always_xy=True)
    inv = pyproj.Transformer.from_crs("EPSG:4326", local, always_xy=True)
    return fwd, inv


def en_to_lonlat(en: np.ndarray, lat: float, lon: float) -> np.ndarray:
    """(P, 2) east/north metres around the origin -> (P, 2) lon/lat degrees."""
    fwd, _ = _transformers(lat, lon)
    lo, la = fwd.transform(en[:, 0], en[:, 1])
    return np.c_[np.asarray(lo, dtype=np.float64), np.asarray(la, dtype=np.float64)]


def lonlat_to_en(lonlat: np.ndarray, lat: float, lon: float) -> np.ndarray:
    """(P, 2) lon/lat degrees -> (P, 2) east/north metres around the origin."""
    _, inv = _transformers(lat, lon)
    e, n = inv.transform(lonlat[:, 0], lonlat[:, 1])
    return np.c_[np.asarray(e, dtype=np.float64), np.asarray(n, dtype=np.float64)]
