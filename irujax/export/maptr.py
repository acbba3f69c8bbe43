"""MapTR / HDMapNet-style vector JSON: the submission format of HDMapNet's ``evaluate_json.py``.

::

    {"meta": {"use_camera": bool, "use_lidar": bool, "use_radar": false, "use_external": false,
              "vector": true, "irujax:frame": "virtual_lidar", "irujax:patch_center": [40.0, 0.0],
              "irujax:type_names": {"0": "lane_divider", "1": "stop_line",
                                    "2": "ped_crossing"}, ...},
     "results": {sample_token: [{"pts": [[x, y], ...], "pts_num": n, "type": t,
                                 "confidence_level": c, "irujax:...": ...}, ...]}}

- **Type numbering** (HDMapNet's classes plus the stop line):
  ``0 lane_divider, 1 stop_line, 2 ped_crossing``, i.e. ``type = MapClass - 1``. HDMapNet's
  own nuScenes numbering (0 divider, 1 ped_crossing, 2 boundary) does not apply.
- **Coordinates**: metres in the map's frame (``meta["irujax:frame"]``) minus
  ``meta["irujax:patch_center"]``, so the evaluation patch is centred at the origin as
  HDMapNet's evaluator expects (default: ``GridSpec().center`` = (40, 0) in the sensor frame).
- **Crossings** are written as their closed exterior ring (first point repeated last) so that
  an evaluator that draws open polylines draws the whole outline; ``read_maptr_json`` drops the
  repeated point again.
- Extra per-vector members ``irujax:element_id``, ``irujax:source``, ``irujax:frames_used``,
  ``irujax:attributes`` make the round trip exact; evaluators ignore them.
"""

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from irujax import atomic
from irujax.errors import DataFormatError
from irujax.export.geojson import _jsonable, read_json_file
from irujax.io.map_checks import check_element
from irujax.types import (
    CLASS_NAMES,
    MAP_CLASSES,
    SOURCES,
    GridSpec,
    MapClass,
    MapElement,
    VectorMap,
)

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""

TYPE_NAMES = {str(int(c) - 1): CLASS_NAMES[c] for c in MAP_CLASSES}
"""MapTR ``type`` -> class name (``"0"`` lane_divider, ``"1"`` stop_line, ``"2"`` ped_crossing)."""


def maptr_type(cls: MapClass) -> int:
    """The MapTR / evaluation type index of a map class (``MapClass - 1``).

    >>> maptr_type(MapClass.PED_CROSSING)
    2
    """
    if cls == MapClass.BACKGROUND:
        raise ValueError("background has no MapTR type")
    return int(cls) - 1


def _vectors(vmap: VectorMap, center: np.ndarray) -> list[dict[str, Any]]:
    out = []
    for e in vmap.elements:
        pts = e.xy - center
        if e.is_polygon:
            pts = np.vstack([pts, pts[:1]])
        out.append(
            {
                "pts": pts.tolist(),
                "pts_num": int(len(pts)),
                "type": maptr_type(e.cls),
                "confidence_level": float(e.confidence),
                "irujax:element_id": e.element_id,
                "irujax:source": e.source,
                "irujax:frames_used": int(e.frames_used),
                "irujax:attributes": _jsonable(dict(e.attributes)),
            }
        )
    return out


def maptr_dict(
    results: "VectorMap | Mapping[str, VectorMap]",
    *,
    sample_token: str = "0",
    patch_center: ArrayIn | None = None,
    use_camera: bool | None = None,
    use_lidar: bool | None = None,
) -> dict[str, Any]:
    """The JSON object ``write_maptr_json`` writes (see there)."""
    if isinstance(results, VectorMap):
        results = {sample_token: results}
    if not results:
        raise ValueError("write_maptr_json: no samples")
    center = np.asarray(
        GridSpec().center if patch_center is None else patch_center, dtype=np.float64
    )
    if center.shape != (2,) or not np.all(np.isfinite(center)):
        raise ValueError(f"patch_center: expected (x, y), got {patch_center!r}")
    frames = {m.frame for m in results.values()}
    if len(frames) != 1:
        raise ValueError(f"write_maptr_json: samples are in different frames: {sorted(frames)}")
    sources = {e.source for m in results.values() for e in m.elements}
    if use_camera is None:
        use_camera = bool(sources & {"camera", "fusion", "ipm"}) or not sources
    if use_lidar is None:
        use_lidar = bool(sources & {"lidar", "fusion"}) or not sources
    meta = {
        "use_camera": bool(use_camera),
        "use_lidar": bool(use_lidar),
        "use_radar": False,
        "use_external": False,
        "vector": True,
        "irujax:frame": frames.pop(),
        "irujax:patch_center": center.tolist(),
        "irujax:coordinates": "x, y in metres of irujax:frame minus irujax:patch_center",
        "irujax:type_names": TYPE_NAMES,
        "irujax:polygons": "ped_crossing pts are the closed exterior ring (first point repeated)",
    }
    return {"meta": meta, "results": {str(k): _vectors(v, center) for k, v in results.items()}}


def write_maptr_json(
    path: str | Path,
    results: "VectorMap | Mapping[str, VectorMap]",
    *,
    sample_token: str = "0",
    patch_center: ArrayIn | None = None,
    use_camera: bool | None = None,
    use_lidar: bool | None = None,
) -> Path:
    """Writes maps as MapTR / HDMapNet vector-submission JSON, atomically.

    Args:
      path: the output file.
      results: one map (stored under ``sample_token``) or ``{sample_token: map}``; all in
        one frame.
      sample_token: the key for a single map.
      patch_center: (x, y) subtracted from every point, metres; default ``GridSpec().center``.
      use_camera: the ``meta`` flag; by default true when an element comes from the camera
        branch (``camera``, ``fusion``, ``ipm``) or the map is empty.
      use_lidar: likewise for the LiDAR branch (``lidar``, ``fusion``).

    Returns:
      The path written.
    """
    obj = maptr_dict(
        results, sample_token=sample_token, patch_center=patch_center,
        use_camera=use_camera, use_lidar=use_lidar,
    )  # fmt: skip
    return atomic.write_text(path, json.dumps(obj, allow_nan=False) + "\n")


def _number(path: Path, field: str, v: Any) -> float:
    try:
        f = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
    except OverflowError:  # an integer beyond float's range
        f = math.nan
    if not math.isfinite(f):
        text = repr(v) if len(repr(v)) <= 40 else repr(v)[:37] + "..."
        raise DataFormatError(f"expected a finite number, got {text}", path=path, field=field)
    return f


def maptr_to_maps(obj: Any, path: str | Path) -> dict[str, VectorMap]:
    """A parsed MapTR JSON object -> ``{sample_token: VectorMap}``."""
    path = Path(path)
    if not isinstance(obj, dict):
        raise DataFormatError("expected a JSON object", path=path, field="results")
    meta = obj.get("meta", {})
    if not isinstance(meta, dict):
        raise DataFormatError("expected an object", path=path, field="meta")
    results = obj.get("results")
    if not isinstance(results, dict):
        raise DataFormatError("missing or not an object", path=path, field="results")
    frame = meta.get("irujax:frame", "bev_patch")
    if not isinstance(frame, str):
        raise DataFormatError("expected a string", path=path, field="meta.irujax:frame")
    c = meta.get("irujax:patch_center", [0.0, 0.0])
    if not (isinstance(c, list) and len(c) == 2):
        raise DataFormatError("expected [x, y]", path=path, field="meta.irujax:patch_center")
    center = np.array([_number(path, f"meta.irujax:patch_center[{i}]", v) for i, v in enumerate(c)])
    out = {}
    for token, vectors in results.items():
        notes: list[str] = []
        where = f"results.{token}"
        if not isinstance(vectors, list):
            raise DataFormatError("expected a list of vectors", path=path, field=where)
        elements = []
        for i, vec in enumerate(vectors):
            f = f"{where}[{i}]"
            if not isinstance(vec, dict):
                raise DataFormatError("expected an object", path=path, field=f)
            t = vec.get("type")
            if isinstance(t, bool) or not isinstance(t, int) or str(t) not in TYPE_NAMES:
                raise DataFormatError(
                    f"expected one of {sorted(int(k) for k in TYPE_NAMES)}, got {t!r}",
                    path=path,
                    field=f"{f}.type",
                )
            cls = MapClass(t + 1)
            pts = vec.get("pts")
            if not isinstance(pts, list) or not pts:
                raise DataFormatError(
                    "expected a non-empty list of [x, y]", path=path, field=f"{f}.pts"
                )
            n = vec.get("pts_num", len(pts))
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= len(pts):
                raise DataFormatError(
                    f"expected an int in [1, {len(pts)}], got {n!r}",
                    path=path,
                    field=f"{f}.pts_num",
                )
            xy = []
            for k, p in enumerate(pts[:n]):
                if not isinstance(p, list) or len(p) < 2:
                    raise DataFormatError("expected [x, y]", path=path, field=f"{f}.pts[{k}]")
                xy.append(
                    [
                        _number(path, f"{f}.pts[{k}][0]", p[0]),
                        _number(path, f"{f}.pts[{k}][1]", p[1]),
                    ]
                )
            with np.errstate(over="ignore"):  # beyond float's range: check_element skips it
                xy = np.asarray(xy) + center
            if cls == MapClass.PED_CROSSING and len(xy) > 1 and np.array_equal(xy[0], xy[-1]):
                xy = xy[:-1]
            if cls == MapClass.PED_CROSSING and len(np.unique(xy, axis=0)) < 3:
                raise DataFormatError(
                    "a ped_crossing needs >= 3 distinct points", path=path, field=f"{f}.pts"
                )
            if cls != MapClass.PED_CROSSING and len(xy) < 2:
                raise DataFormatError("a line needs >= 2 points", path=path, field=f"{f}.pts")
            conf = _number(path, f"{f}.confidence_level", vec.get("confidence_level", 1.0))
            if not 0.0 <= conf <= 1.0:
                raise DataFormatError(
                    f"expected a value in [0, 1], got {conf}",
                    path=path,
                    field=f"{f}.confidence_level",
                )
            source = vec.get("irujax:source", "fusion")
            if source not in SOURCES:
                raise DataFormatError(
                    f"expected one of {SOURCES}", path=path, field=f"{f}.irujax:source"
                )
            attrs = vec.get("irujax:attributes", {})
            if not isinstance(attrs, dict):
                raise DataFormatError(
                    "expected an object", path=path, field=f"{f}.irujax:attributes"
                )
            frames_used = vec.get("irujax:frames_used", 0)
            if isinstance(frames_used, bool) or not isinstance(frames_used, int) or frames_used < 0:
                raise DataFormatError(
                    "expected an int >= 0", path=path, field=f"{f}.irujax:frames_used"
                )
            keep, note = check_element(cls, xy, f"{path}: {f}")
            if note:
                notes.append(note)
            if not keep:
                continue
            elements.append(
                MapElement(
                    cls=cls,
                    points=xy,
                    confidence=conf,
                    source=source,
                    frames_used=frames_used,
                    element_id=str(vec.get("irujax:element_id", "")),
                    attributes=attrs,
                )
            )
        meta_out: dict[str, Any] = {"sample_token": str(token)}
        if notes:
            meta_out["warnings"] = tuple(notes)
        out[str(token)] = VectorMap(tuple(elements), frame=frame, meta=meta_out)
    return out


def read_maptr_json(path: str | Path) -> dict[str, VectorMap]:
    """Reads a MapTR / HDMapNet vector JSON as ``{sample_token: VectorMap}``.

    Points come back in ``meta["irujax:frame"]`` (the patch centre added back); a foreign file
    without irujax members is read in its own patch-centred frame, named ``"bev_patch"``.
    Missing ``confidence_level`` is 1 (HDMapNet's rule); ``pts_num`` limits the points used.

    Raises:
      MissingDataError: no such file.
      DataFormatError: bad JSON or a malformed member (named in the message).
    """
    return maptr_to_maps(read_json_file(path), path)
