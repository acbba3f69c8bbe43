"""V2X-Seq vector-map JSON (SPD ``maps/<intersection_loc>.json``, TFD ``yizhuang_hdmap{N}.json``).

Schema: top-level layers ``LANE``, ``STOPLINE``, ``CROSSWALK``, ``JUNCTION``,
each an object ``{element_id: {...}}``; every point is a string ``"(x, y)"``. Missing layers are
fine (real subsets hold only ``LANE``).

Reading (``read_v2x_map``) gives the three irujax classes:

- lane dividers <- each LANE's ``left_boundary`` and ``right_boundary``. Neighbouring lanes
  share identical boundary polylines point for point, so a boundary equal to one already taken
  (in the same or the reverse direction) is skipped; the element keeps the ids of every lane
  that had it in ``attributes["lane_ids"]``. Element ids: ``"<lane id>.left_boundary"`` /
  ``".right_boundary"``; a lane whose two boundaries are identical (``write_v2x_map``'s
  encoding, below) gives one divider whose id is the lane id.
- stop lines <- STOPLINE ``centerline`` (id = the STOPLINE key);
- pedestrian crossings <- CROSSWALK ``polygon`` (id = the key), not closed: a repeated
  first vertex at the end is removed.
JUNCTION polygons and lane centrelines are counted in ``meta["layers"]`` but not returned.
Polylines with fewer than 2 points and polygons with fewer than 3 are skipped with a warning in
``meta["warnings"]``. The output order is dividers, stop lines, crossings, each in file order.

Points are parsed by stripping the parentheses and splitting on the comma (not by the fixed
character slices of the TFD tools); ``[x, y]`` number pairs are accepted too. A malformed point
is a ``DataFormatError`` naming the element id and key, e.g. ``LANE.123.left_boundary[4]``.
Every element then goes through ``irujax.io.map_checks.check_element``: one with a coordinate
beyond ``MAX_MAP_COORD_M`` (1e8 m, more than twice the Earth's circumference: every projected
map frame, TFD's ~4.7e6 m northings included, stays far below it; kept, it would overflow the
transform to the sensor frame) is skipped with a warning naming it, and a crossing polygon
that is not simple (self-intersecting) is kept with a warning.
A known layer (``LANE`` ...) or an element that is not a JSON object is an error; another
top-level key whose value is not an object (e.g. a ``"version"`` string) is skipped with a
warning.
Neighbour ids may be the string ``"None"``; booleans are JSON booleans. Neither matters here.

Frames (docs/formats.md): by default the map stays in the SPD world frame (``FRAME_WORLD``). With
``T_world_lidar`` the 2-D world points are brought into the sensor frame with the *rigid*
inverse (rotation orthonormalized first): each world point ``(x, y)`` is taken where the
world-vertical line through it meets the sensor-frame plane ``z = ground_z``, then mapped by
the inverse. That is "apply the inverse, then project onto the ground plane" for a 2-D map, and
it undoes exactly what mapping sensor-frame points ``(x, y, ground_z)`` by ``T_world_lidar``
and keeping ``x, y`` does. (Lifting the points to world z = 0 instead would shift them by
``~20 m x tilt`` in x/y, since the world origin sits ~20 m below the sensor.)

Writing (``write_v2x_map``), world frame only, points as ``"(%.6f, %.6f)"``: there is no lane
topology to rebuild lanes from, so every divider is written as one LANE whose
``left_boundary``, ``right_boundary`` and ``centerline`` are all the divider (a zero-width
lane, ``lane_type`` ``CITY_DRIVING``, no neighbours, ``"None"`` neighbour ids). Our reader
recovers exactly one divider per such lane with the lane id as element id; a UniV2X-style
reader that builds lane polygons from left + reversed right boundary gets a degenerate polygon
whose outline is the divider. Stop lines become STOPLINE ``centerline`` entries and crossings
CROSSWALK ``polygon`` entries; ``JUNCTION`` is written empty. Confidence, source and attributes
are not part of the schema and are not written. Round trip: ``read_v2x_map(write_v2x_map(m))``
returns ``m``'s elements (class, id, x/y) exactly when the coordinates already have 6 decimals
(otherwise rounded to 1 µm), in the order dividers, stop lines, crossings (identical duplicate
dividers collapse to one); writing again what was read from a file this function wrote
reproduces that file byte for byte.
"""

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from irujax import atomic, geometry
from irujax.errors import DataFormatError
from irujax.io.calib import read_json
from irujax.io.map_checks import MAX_MAP_COORD_M, check_element
from irujax.types import FRAME_LIDAR, FRAME_WORLD, MapClass, MapElement, VectorMap

log = logging.getLogger(__name__)

LAYERS = ("LANE", "STOPLINE", "CROSSWALK", "JUNCTION")
TFD_MINUS_SPD = (415837.234278, 4730400.970672)
"""TFD map frame minus SPD world frame (user-measured)."""


def parse_point(
    value: Any, *, path: str | Path | None = None, field: str = "",
    max_abs: float | None = MAX_MAP_COORD_M,
) -> tuple[float, float]:
    """Parses one map point ``"(x, y)"`` (or ``[x, y]``) into two finite floats.

    ``max_abs``: a larger |coordinate| is an error (None: any finite value; ``read_v2x_map``
    then skips the whole element with a warning instead).

    >>> parse_point("(2650.120000, 1740.330000)")
    (2650.12, 1740.33)
    >>> parse_point(" ( -1.5 ,2 ) ")
    (-1.5, 2.0)
    """
    xy: list[float] | None = None
    if isinstance(value, str):
        s = value.strip()
        if s.startswith("(") and s.endswith(")"):
            parts = s[1:-1].split(",")
            if len(parts) == 2:
                try:
                    xy = [float(p) for p in parts]
                except ValueError:
                    xy = None
    elif isinstance(value, list | tuple) and len(value) == 2:
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            try:
                xy = [float(v) for v in value]
            except OverflowError:  # an integer beyond float's range
                xy = None
    if xy is None or not all(math.isfinite(v) for v in xy):
        raise DataFormatError(f"expected a point \"(x, y)\", got {_show(value)}",
                              path=path, field=field or None)
    if max_abs is not None and max(abs(xy[0]), abs(xy[1])) > max_abs:
        raise DataFormatError(f"coordinate beyond ±{max_abs:g} m in {_show(value)}",
                              path=path, field=field or None)
    return (xy[0], xy[1])


def _show(value: Any) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _polyline(path: Path, field: str, value: Any) -> np.ndarray:
    if not isinstance(value, list):
        raise DataFormatError(f"expected a list of \"(x, y)\" points, got {type(value).__name__}",
                              path=path, field=field)
    pts = [parse_point(v, path=path, field=f"{field}[{i}]", max_abs=None)
           for i, v in enumerate(value)]
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def _to_lidar(xy: np.ndarray, T_world_lidar: np.ndarray, ground_z: float) -> np.ndarray:
    T = geometry.rigidify(T_world_lidar)
    R, t = T[:3, :3], T[:3, 3]
    if abs(R[2, 2]) < 1e-6:
        raise ValueError("T_world_lidar: the sensor's z axis is horizontal; no ground plane")
    dx, dy = xy[:, 0] - t[0], xy[:, 1] - t[1]
    dz = (ground_z - R[0, 2] * dx - R[1, 2] * dy) / R[2, 2]
    p_lidar = np.stack([dx, dy, dz], axis=1) @ R  # Rᵀ (p - t), row-vector form
    return p_lidar[:, :2]


def read_v2x_map(
    path: str | Path, *, T_world_lidar: ArrayLike | None = None, ground_z: float | int = 0.0
) -> VectorMap:
    """Reads a V2X-Seq map JSON as a ``VectorMap`` (module docstring for the rules).

    Args:
      path: the map file.
      T_world_lidar: (4, 4) virtual-LiDAR -> world (``Calibration.T_world_lidar``); when
        given, the map is returned in the sensor frame (``FRAME_LIDAR``), else in the world
        frame (``FRAME_WORLD``).
      ground_z: height of the ground plane in the sensor frame, metres (only with
        ``T_world_lidar``); x/y depend on it only through the sensor's tilt.

    Raises:
      MissingDataError: no such file.
      DataFormatError: bad JSON, a layer or element of the wrong type, a malformed point.
    """
    path = Path(path)
    doc = read_json(path, field="map")
    if not isinstance(doc, dict):
        raise DataFormatError(f"expected a JSON object with layers {', '.join(LAYERS)}, got "
                              f"{type(doc).__name__}", path=path, field="map")
    warnings: list[str] = []
    layers: dict[str, int] = {}
    for name, layer in list(doc.items()):
        if not isinstance(layer, dict):
            if name not in LAYERS:
                warnings.append(f"{path}: {name}: not a layer ({type(layer).__name__}); ignored")
                del doc[name]
                continue
            raise DataFormatError(f"expected an object of elements, got {type(layer).__name__}",
                                  path=path, field=str(name))
        layers[str(name)] = len(layer)
        for eid, el in layer.items():
            if not isinstance(el, dict):
                raise DataFormatError(f"expected an object, got {type(el).__name__}",
                                      path=path, field=f"{name}.{eid}")

    dividers: list[dict[str, Any]] = []
    seen: dict[bytes, int] = {}
    for lane_id, lane in doc.get("LANE", {}).items():
        bounds = []
        for key in ("left_boundary", "right_boundary"):
            if key not in lane:
                continue
            pts = _polyline(path, f"LANE.{lane_id}.{key}", lane[key])
            if len(pts) < 2:
                warnings.append(f"{path}: LANE.{lane_id}.{key}: {len(pts)} point(s); skipped")
                continue
            bounds.append((key, pts))
        if len(bounds) == 2 and np.array_equal(bounds[0][1], bounds[1][1]):
            bounds = [("", bounds[0][1])]  # a zero-width lane: one divider (our own encoding)
        for key, pts in bounds:
            fwd = np.ascontiguousarray(pts).tobytes()
            rev = np.ascontiguousarray(pts[::-1]).tobytes()
            k = seen.get(fwd, seen.get(rev))
            if k is not None:
                dividers[k]["lane_ids"].append(str(lane_id))
                continue
            seen[fwd] = len(dividers)
            dividers.append({"id": f"{lane_id}.{key}" if key else str(lane_id), "points": pts,
                             "lane_ids": [str(lane_id)], "boundary": key})

    elements: list[MapElement] = []

    def add(cls: MapClass, pts: np.ndarray, field: str, **kw) -> None:
        keep, note = check_element(cls, pts, f"{path}: {field}")
        if note:
            warnings.append(note)
        if keep:
            elements.append(MapElement(cls, pts, **kw))

    for d in dividers:
        attrs = {"lane_ids": tuple(d["lane_ids"])}
        if d["boundary"]:
            attrs["boundary"] = d["boundary"]
        field = f"LANE.{d['lane_ids'][0]}" + (f".{d['boundary']}" if d["boundary"] else "")
        add(MapClass.LANE_DIVIDER, d["points"], field, element_id=d["id"], attributes=attrs)
    for sid, sl in doc.get("STOPLINE", {}).items():
        if "centerline" not in sl:
            warnings.append(f"{path}: STOPLINE.{sid}: no centerline; skipped")
            continue
        pts = _polyline(path, f"STOPLINE.{sid}.centerline", sl["centerline"])
        if len(pts) < 2:
            warnings.append(f"{path}: STOPLINE.{sid}.centerline: {len(pts)} point(s); skipped")
            continue
        add(MapClass.STOP_LINE, pts, f"STOPLINE.{sid}.centerline", element_id=str(sid))
    for cid, cw in doc.get("CROSSWALK", {}).items():
        if "polygon" not in cw:
            warnings.append(f"{path}: CROSSWALK.{cid}: no polygon; skipped")
            continue
        pts = _polyline(path, f"CROSSWALK.{cid}.polygon", cw["polygon"])
        if len(pts) > 1 and np.array_equal(pts[0], pts[-1]):
            pts = pts[:-1]
        if len(pts) < 3:
            warnings.append(f"{path}: CROSSWALK.{cid}.polygon: {len(pts)} vertices; skipped")
            continue
        add(MapClass.PED_CROSSING, pts, f"CROSSWALK.{cid}.polygon", element_id=str(cid))

    if elements:
        big = max(float(np.max(np.abs(e.points))) for e in elements)
        if big > 1e5:
            warnings.append(
                f"{path}: coordinates up to {big:.0f} m look like the V2X-Seq TFD map frame, not "
                f"the SPD world frame (SPD = TFD - ({TFD_MINUS_SPD[0]}, {TFD_MINUS_SPD[1]}))")
    for w in warnings:
        log.debug(w)
    meta: dict[str, Any] = {"source_path": str(path), "intersection": path.stem,
                            "layers": layers, "warnings": tuple(warnings)}
    vmap = VectorMap(tuple(elements), frame=FRAME_WORLD, meta=meta)
    if T_world_lidar is None:
        return vmap
    T = np.asarray(T_world_lidar, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_world_lidar: expected (4, 4), got {T.shape}")
    out = [
        MapElement(e.cls, _to_lidar(e.xy, T, float(ground_z)), confidence=e.confidence,
                   source=e.source, frames_used=e.frames_used, element_id=e.element_id,
                   attributes=dict(e.attributes))
        for e in elements
    ]
    meta["ground_z"] = float(ground_z)
    return VectorMap(tuple(out), frame=FRAME_LIDAR, meta=meta)


def _fmt(points: np.ndarray) -> list[str]:
    return [f"({x:.6f}, {y:.6f})" for x, y in np.asarray(points, dtype=np.float64)[:, :2]]


def v2x_map_json(vmap: VectorMap) -> dict[str, Any]:
    """The V2X-Seq map document ``write_v2x_map`` writes (module docstring for the encoding)."""
    if vmap.frame != FRAME_WORLD:
        raise ValueError(f"a V2X-Seq map is in the world frame; got a map in {vmap.frame!r} "
                         "(transform it with T_world_lidar first)")
    doc: dict[str, dict[str, Any]] = {name: {} for name in LAYERS}
    prefixes = {MapClass.LANE_DIVIDER: ("LANE", "lane_divider"),
                MapClass.STOP_LINE: ("STOPLINE", "stop_line"),
                MapClass.PED_CROSSING: ("CROSSWALK", "ped_crossing")}
    for cls, (layer, stem) in prefixes.items():
        for k, e in enumerate(vmap.of_class(cls)):
            eid = e.element_id or f"{stem}_{k:04d}"
            if eid in doc[layer]:
                raise ValueError(f"duplicate element id {eid!r} in layer {layer}")
            pts = _fmt(e.points)
            if layer == "LANE":
                doc[layer][eid] = {
                    "has_traffic_control": False, "lane_type": "CITY_DRIVING",
                    "turn_direction": "NONE", "is_intersection": False,
                    "l_neighbor_id": "None", "r_neighbor_id": "None",
                    "predecessors": [], "successors": [],
                    "centerline": pts, "left_boundary": pts, "right_boundary": list(pts),
                }
            elif layer == "STOPLINE":
                doc[layer][eid] = {"centerline": pts}
            else:
                doc[layer][eid] = {"polygon": pts}
    return doc


def write_v2x_map(path: str | Path, vmap: VectorMap) -> Path:
    """Writes a world-frame ``VectorMap`` as V2X-Seq map JSON, atomically and deterministically.

    Raises:
      ValueError: the map is not in ``FRAME_WORLD``, or two elements of a layer share an id.
    """
    text = json.dumps(v2x_map_json(vmap), indent=2, ensure_ascii=True, allow_nan=False) + "\n"
    return atomic.write_text(path, text)
