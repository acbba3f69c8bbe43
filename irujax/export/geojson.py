"""GeoJSON export and import of vector maps.

Two flavours, each saying its frame in the file:

- **With** ``origin_latlon``: strict RFC 7946. Coordinates are WGS84 longitude/latitude
  (``irujax.export._frames``: sensor axes rotated into east/north by ``T_world_lidar``'s rotation
  when given, else taken as east/north, then an azimuthal-equidistant projection centred at
  the origin). Positions are 2-D; for 3-D elements the per-vertex up component (metres, map
  frame origin's height = 0, *not* an ellipsoidal height) goes into the feature property
  ``"irujax:up_m"`` so that the map frame can be restored exactly. Top-level foreign members
  (RFC 7946 section 6.1) record ``"irujax:frame": "wgs84"``, the source frame, the origin, the
  projection and the rotation, so ``read_geojson`` can return the map in its original frame.
- **Without** an origin: "GeoJSON-like in local metres". RFC 7946 allows no other CRS, so such
  a file is not strict GeoJSON: coordinates are the map frame's metres (x, y[, z]), the frame is
  named in ``"irujax:frame"`` (``"virtual_lidar"``, or ``"world"`` when ``T_world_lidar`` was
  given and the map was moved into the SPD world frame), and a non-standard GeoJSON-2008-style
  ``"crs"`` member names it too. GIS tools open it as planar coordinates.

Features: lane dividers and stop lines are ``LineString``; crossings ``Polygon`` with the
exterior ring closed (first position repeated) and counter-clockwise (right-hand rule);
``read_geojson`` drops the repeated vertex again. Properties: ``class`` (name), ``class_id``,
``confidence``, ``source``, ``frames_used``, ``element_id``, ``style`` (``"solid"``/``"dashed"``
for dividers, else null) and ``attributes`` (the element's other attributes). The feature
``id`` is the element id.

Round trips: exact in local metres (JSON floats are written with ``repr`` precision); through
lon/lat within 1e-6 m. ``read_geojson`` also reads foreign RFC 7946 files (frame ``"wgs84"``,
points in lon/lat) as long as each feature has a ``class`` or ``class_id`` property.
"""

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from irujax import atomic, geometry
from irujax.errors import DataFormatError
from irujax.export import _frames
from irujax.io._files import read_file_bytes
from irujax.io.calib import MAX_JSON_BYTES
from irujax.io.map_checks import check_element
from irujax.types import (
    CLASS_NAMES,
    FRAME_LIDAR,
    FRAME_WGS84,
    FRAME_WORLD,
    SOURCES,
    MapClass,
    MapElement,
    VectorMap,
    class_id,
)

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""

FORMAT = "irujax-vector-map-geojson/1"
_KNOWN_PROPS = ("class", "class_id", "confidence", "source", "frames_used", "element_id", "style")


def _jsonable(v: Any) -> Any:
    """Attributes -> plain JSON values (NumPy scalars/arrays, tuples, mappings)."""
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _ccw(ring: np.ndarray) -> bool:
    x, y = ring[:, 0], ring[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0


def _clean(points: np.ndarray) -> np.ndarray:
    """Drops consecutive repeated vertices."""
    if len(points) < 2:
        return points
    step = np.any(np.diff(points, axis=0) != 0, axis=1)
    return points[np.r_[True, step]]


def geojson_dict(
    vmap: VectorMap,
    *,
    origin_latlon: ArrayIn | None = None,
    T_world_lidar: ArrayIn | None = None,
) -> dict[str, Any]:
    """The GeoJSON (FeatureCollection) object that ``write_geojson`` writes."""
    out: dict[str, Any] = {"type": "FeatureCollection", "irujax:format": FORMAT}
    R = None
    if origin_latlon is not None:
        lat, lon = _frames.check_origin(origin_latlon)
        if vmap.frame == FRAME_WGS84:
            raise ValueError("write_geojson: the map is already in lon/lat; pass no origin_latlon")
        if T_world_lidar is not None and vmap.frame != FRAME_LIDAR:
            raise ValueError(
                f"write_geojson: T_world_lidar rotates sensor axes; the map is in {vmap.frame!r}"
            )
        R = _frames.rotation_en(T_world_lidar)
        out.update(
            {
                "irujax:frame": FRAME_WGS84,
                "irujax:source_frame": vmap.frame,
                "irujax:origin_latlon": [lat, lon],
                "irujax:projection": _frames.aeqd_proj(lat, lon),
                "irujax:rotation_enu_from_source": R.tolist(),
                "irujax:axes": _frames.AXES_ROTATED
                if T_world_lidar is not None
                else _frames.AXES_ASSUMED,
                "irujax:note": (
                    "RFC 7946: WGS84 lon/lat; source-frame points were rotated into east/north and "
                    "projected from an azimuthal-equidistant plane centred at irujax:origin_latlon"
                ),
            }
        )
        frame = FRAME_WGS84
    else:
        if T_world_lidar is not None:
            if vmap.frame != FRAME_LIDAR:
                raise ValueError(
                    f"write_geojson: T_world_lidar maps sensor to world; map is in {vmap.frame!r}"
                )
            vmap = vmap.transformed(geometry.rigidify(_frames.check_T(T_world_lidar)), FRAME_WORLD)
        frame = vmap.frame
        out.update(
            {
                "irujax:frame": frame,
                "irujax:units": "m",
                "crs": {
                    "type": "name",
                    "properties": {"name": f"urn:irujax:frame:{frame}"},
                },
                "irujax:note": (
                    f"GeoJSON-like in local metres of the {frame!r} frame, not RFC 7946 (which "
                    "requires WGS84 lon/lat); the 'crs' member is non-standard"
                ),
            }
        )
    out["irujax:meta"] = _jsonable(dict(vmap.meta))

    features = []
    for k, e in enumerate(vmap.elements):
        pts = _clean(e.points)
        up = None
        if frame == FRAME_WGS84 and vmap.frame != FRAME_WGS84:
            en, up = _frames.to_enu(pts, R)
            coords = _frames.en_to_lonlat(en, lat, lon)
        else:
            coords = pts
        if e.is_polygon:
            if len(coords) < 3:
                raise ValueError(f"element {k} ({e.element_id!r}): a polygon needs >= 3 vertices")
            if not _ccw(coords[:, :2]):
                coords = coords[::-1]
                up = None if up is None else up[::-1]
            ring = np.vstack([coords, coords[:1]])
            geom = {"type": "Polygon", "coordinates": [ring.tolist()]}
            if up is not None:
                up = np.r_[up, up[:1]]
        else:
            if len(coords) < 2:
                coords = np.vstack([coords, coords])
                up = None if up is None else np.r_[up, up]
            geom = {"type": "LineString", "coordinates": coords.tolist()}
        extra = {k2: v for k2, v in e.attributes.items() if k2 != "style"}
        props = {
            "class": CLASS_NAMES[e.cls],
            "class_id": int(e.cls),
            "confidence": float(e.confidence),
            "source": e.source,
            "frames_used": int(e.frames_used),
            "element_id": e.element_id,
            "style": _jsonable(e.attributes.get("style")),
            "attributes": _jsonable(extra),
        }
        if up is not None:
            props["irujax:up_m"] = [float(u) for u in up]
        features.append(
            {"type": "Feature", "id": e.element_id or str(k), "geometry": geom, "properties": props}
        )
    out["features"] = features
    return out


def write_geojson(
    path: str | Path,
    vmap: VectorMap,
    *,
    origin_latlon: ArrayIn | None = None,
    T_world_lidar: ArrayIn | None = None,
) -> Path:
    """Writes ``vmap`` as GeoJSON, atomically (module docstring for the two flavours).

    Args:
      path: the output file (``.geojson`` by convention).
      vmap: the map; in the sensor frame for ``T_world_lidar`` to apply.
      origin_latlon: WGS84 ``(lat, lon)`` of the map frame's origin: writes strict RFC 7946.
      T_world_lidar: (4, 4) sensor -> SPD world (orthonormalized here, as
        ``irujax.io.read_v2x_map`` does). With an origin: its rotation turns sensor axes into
        east/north. Without one: the map is written in the world frame's metres (2-D points
        taken at sensor z = 0; ``read_geojson(..., T_world_lidar=T)`` inverts that exactly).

    Returns:
      The path written.
    """
    obj = geojson_dict(vmap, origin_latlon=origin_latlon, T_world_lidar=T_world_lidar)
    return atomic.write_text(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _positions(path: Path, field: str, value: Any, min_len: int) -> np.ndarray:
    if not isinstance(value, list) or len(value) < min_len:
        raise DataFormatError(
            f"expected a list of at least {min_len} positions", path=path, field=field
        )
    dims = set()
    for i, v in enumerate(value):
        if (
            not isinstance(v, list)
            or len(v) not in (2, 3)
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
        ):
            raise DataFormatError(
                "expected a position [x, y] or [x, y, z]", path=path, field=f"{field}[{i}]"
            )
        dims.add(len(v))
    if len(dims) != 1:
        raise DataFormatError("positions mix 2-D and 3-D", path=path, field=field)
    try:
        a = np.asarray(value, dtype=np.float64)
    except OverflowError:  # an integer beyond float's range
        raise DataFormatError("coordinate too large for a float", path=path, field=field) from None
    if not np.all(np.isfinite(a)):
        raise DataFormatError("non-finite coordinate", path=path, field=field)
    return a


def _element_from_feature(path: Path, i: int, feat: Any, geo: dict | None,
                          notes: list[str]) -> list[MapElement]:  # fmt: skip
    """The elements of feature ``i``; notes about skipped or odd ones go to ``notes``."""
    where = f"features[{i}]"
    if not isinstance(feat, dict) or feat.get("type") != "Feature":
        raise DataFormatError('expected a "Feature" object', path=path, field=where)
    props = feat.get("properties") or {}
    if not isinstance(props, dict):
        raise DataFormatError("expected an object", path=path, field=f"{where}.properties")
    try:
        if "class" in props:
            cls = class_id(str(props["class"]))
        elif "class_id" in props:
            cls = class_id(int(props["class_id"]))
        else:
            raise DataFormatError(
                "missing (need 'class' or 'class_id')", path=path, field=f"{where}.properties.class"
            )
        if cls == MapClass.BACKGROUND:
            raise ValueError("background is not a map class")
    except (ValueError, TypeError, OverflowError) as e:
        raise DataFormatError(str(e), path=path, field=f"{where}.properties.class") from None
    geom = feat.get("geometry")
    if not isinstance(geom, dict):
        raise DataFormatError("expected a geometry object", path=path, field=f"{where}.geometry")
    gtype = geom.get("type")
    coords = geom.get("coordinates")
    cfield = f"{where}.geometry.coordinates"
    polygon_geom = gtype in ("Polygon", "MultiPolygon")
    if gtype in ("LineString", "MultiLineString", "Polygon", "MultiPolygon") and polygon_geom != (
        cls == MapClass.PED_CROSSING
    ):
        raise DataFormatError(
            f"a {CLASS_NAMES[cls]} cannot be a {gtype}", path=path, field=f"{where}.geometry.type"
        )
    parts: list[np.ndarray] = []
    if gtype == "LineString":
        parts = [_positions(path, cfield, coords, 2)]
    elif gtype == "MultiLineString":
        if not isinstance(coords, list) or not coords:
            raise DataFormatError("expected a list of line strings", path=path, field=cfield)
        parts = [_positions(path, f"{cfield}[{k}]", c, 2) for k, c in enumerate(coords)]
    elif gtype in ("Polygon", "MultiPolygon"):
        polys = [coords] if gtype == "Polygon" else coords
        if not isinstance(polys, list) or not polys:
            raise DataFormatError("expected a list of polygons", path=path, field=cfield)
        for k, poly in enumerate(polys):
            f = cfield if gtype == "Polygon" else f"{cfield}[{k}]"
            if not isinstance(poly, list) or not poly:
                raise DataFormatError("expected a list of linear rings", path=path, field=f)
            ring = _positions(path, f"{f}[0]", poly[0], 4)
            if not np.array_equal(ring[0], ring[-1]):
                raise DataFormatError(
                    "linear ring is not closed (RFC 7946 3.1.6)", path=path, field=f"{f}[0]"
                )
            parts.append(ring[:-1])
    else:
        raise DataFormatError(
            f"unsupported geometry type {gtype!r}", path=path, field=f"{where}.geometry.type"
        )
    up = props.get("irujax:up_m")
    out = []
    for k, pts in enumerate(parts):
        if geo is not None:
            en = _frames.lonlat_to_en(pts[:, :2], *geo["origin"])
            u = None
            if up is not None:
                try:
                    u = np.asarray(up, dtype=np.float64)
                except (ValueError, TypeError, OverflowError):
                    u = np.zeros(0)
                if u.shape != (len(pts) + (1 if polygon_geom else 0),) or not np.all(
                    np.isfinite(u)
                ):
                    raise DataFormatError(
                        "expected one finite number per position of the geometry",
                        path=path,
                        field=f"{where}.properties.irujax:up_m",
                    )
                u = u[: len(pts)]
            pts = _frames.from_enu(en, u, geo["R"])
        eid = props.get("element_id", feat.get("id", ""))
        eid = "" if eid is None else str(eid)
        if len(parts) > 1:
            eid = f"{eid}/{k}"
        attrs = props.get("attributes") or {}
        if not isinstance(attrs, dict):
            raise DataFormatError(
                "expected an object", path=path, field=f"{where}.properties.attributes"
            )
        attrs = dict(attrs)
        for key, v in props.items():
            if key not in _KNOWN_PROPS and key not in ("attributes", "irujax:up_m"):
                attrs.setdefault(key, v)
        if props.get("style") is not None:
            attrs["style"] = props["style"]
        source = props.get("source", "ground_truth")
        if source not in SOURCES:
            raise DataFormatError(
                f"unknown source {source!r}; expected one of {SOURCES}",
                path=path,
                field=f"{where}.properties.source",
            )
        keep, note = check_element(cls, pts, f"{path}: {where}" + (f"[{k}]" if len(parts) > 1
                                                                    else ""))
        if note:
            notes.append(note)
        if not keep:
            continue
        try:
            out.append(
                MapElement(
                    cls=cls,
                    points=pts,
                    confidence=float(props.get("confidence", 1.0)),
                    source=source,
                    frames_used=int(props.get("frames_used", 0)),
                    element_id=eid,
                    attributes=attrs,
                )
            )
        except (ValueError, TypeError, OverflowError) as e:
            raise DataFormatError(str(e), path=path, field=f"{where}.properties") from None
    return out


FRAMES = (FRAME_LIDAR, FRAME_WORLD, FRAME_WGS84)
"""The frames a caller may name for a GeoJSON file's coordinates (``frame=``)."""

WGS84_CRS_NAMES = frozenset(
    {"epsg:4326", "urn:ogc:def:crs:epsg::4326", "urn:ogc:def:crs:ogc:1.3:crs84", "ogc:crs84",
     "crs84", "wgs84", "wgs 84"}
)  # fmt: skip
"""``crs`` names (lower case) that mean WGS84 lon/lat."""

_FRAME_HINT = ("; say what the coordinates are with frame= (irujax eval: --pred-frame / "
               "--gt-frame virtual_lidar|world|wgs84)")  # fmt: skip


def _named_frame(obj: dict, path: Path) -> str | None:
    """The frame a file without ``irujax:frame`` names through ``crs``, or None if none."""
    crs = obj.get("crs")
    if crs is None:
        return None
    name = crs.get("properties", {}).get("name") if isinstance(crs, dict) else None
    if not isinstance(name, str):
        raise DataFormatError("a 'crs' member without properties.name; irujax cannot tell its "
                              "frame" + _FRAME_HINT, path=path, field="crs")  # fmt: skip
    if name.lower() in WGS84_CRS_NAMES:
        return FRAME_WGS84
    if name.startswith("urn:irujax:frame:") and name.split(":")[-1] in FRAMES:
        return name.split(":")[-1]
    raise DataFormatError(f"the file names its frame {name[:60]!r}, which is not one irujax "
                          "can place" + _FRAME_HINT, path=path, field="crs")  # fmt: skip


def _check_lonlat(feats: list, path: Path) -> None:
    """Refuses a file taken as WGS84 whose coordinates cannot be lon/lat degrees."""
    def walk(v):
        if isinstance(v, list) and v and all(isinstance(c, (int, float)) for c in v[:2]):
            yield v
        elif isinstance(v, list):
            for c in v:
                yield from walk(c)

    for i, f in enumerate(feats):
        geom = f.get("geometry") if isinstance(f, dict) else None
        coords = geom.get("coordinates") if isinstance(geom, dict) else None
        for pos in walk(coords):
            try:
                lon, lat = float(pos[0]), float(pos[1])
            except (OverflowError, IndexError):
                continue  # the geometry reader names what is wrong with it
            if math.isfinite(lon + lat) and not (abs(lon) <= 180.0 and abs(lat) <= 90.0):
                raise DataFormatError(
                    f"the file names no frame, so it is RFC 7946 WGS84 lon/lat, but position "
                    f"[{lon:.6g}, {lat:.6g}] is not (local metres?)" + _FRAME_HINT,
                    path=path, field=f"features[{i}].geometry.coordinates")  # fmt: skip


def geojson_to_map(
    obj: Any,
    path: str | Path,
    *,
    T_world_lidar: ArrayIn | None = None,
    frame: str | None = None,
    origin_latlon: ArrayIn | None = None,
) -> VectorMap:
    """A parsed GeoJSON object -> ``VectorMap`` (``path`` names the file in errors).

    ``frame`` says what a file's coordinates are (``FRAMES``) when the file does not say it
    the irujax way; a file whose ``irujax:frame`` says otherwise is refused. ``origin_latlon``
    (with ``T_world_lidar``'s rotation, else sensor x/y taken as east/north) places a foreign
    WGS84 file in the sensor frame.
    """
    path = Path(path)
    if frame is not None and frame not in FRAMES:
        raise ValueError(f"frame: expected one of {FRAMES}, got {frame!r}")
    if not isinstance(obj, dict):
        raise DataFormatError("expected a GeoJSON object", path=path, field="type")
    if obj.get("type") == "Feature":
        obj = {"type": "FeatureCollection", "features": [obj]}
    if obj.get("type") != "FeatureCollection":
        raise DataFormatError(
            f'expected "FeatureCollection", got {obj.get("type")!r}', path=path, field="type"
        )
    feats = obj.get("features")
    if not isinstance(feats, list):
        raise DataFormatError("expected a list", path=path, field="features")
    named = obj.get("irujax:frame")
    if named is not None and not isinstance(named, str):
        raise DataFormatError("expected a string", path=path, field="irujax:frame")
    if named is not None and frame is not None and named != frame:
        raise DataFormatError(f"the file says its frame is {named!r}, not {frame!r}", path=path,
                              field="irujax:frame")  # fmt: skip
    if named is None:
        named = frame if frame is not None else _named_frame(obj, path)
        if named is None:
            _check_lonlat(feats, path)
    file_frame = named or FRAME_WGS84
    geo = None
    out_frame = file_frame
    if file_frame == FRAME_WGS84 and "irujax:origin_latlon" in obj:
        o = obj["irujax:origin_latlon"]
        try:
            if not (isinstance(o, list) and len(o) == 2
                    and all(isinstance(v, int | float) and not isinstance(v, bool) for v in o)):
                raise ValueError(f"expected [lat, lon] in degrees, got {json.dumps(o)[:40]}")
            origin = _frames.check_origin([float(v) for v in o])
        except (ValueError, OverflowError) as e:
            raise DataFormatError(str(e), path=path, field="irujax:origin_latlon") from None
        try:
            R = np.asarray(
                obj.get("irujax:rotation_enu_from_source", np.eye(3).tolist()), dtype=np.float64
            )
        except (ValueError, TypeError, OverflowError):
            R = np.zeros(0)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise DataFormatError(
                "expected a 3x3 rotation", path=path, field="irujax:rotation_enu_from_source"
            )
        geo = {"origin": origin, "R": R}
        out_frame = str(obj.get("irujax:source_frame", FRAME_LIDAR))
    elif file_frame == FRAME_WGS84 and origin_latlon is not None:
        try:
            origin = _frames.check_origin(origin_latlon)
        except ValueError as e:
            raise DataFormatError(str(e), path=path, field="origin_latlon") from None
        geo = {"origin": origin, "R": _frames.rotation_en(T_world_lidar)}
        out_frame = FRAME_LIDAR
    elements: list[MapElement] = []
    notes: list[str] = []
    for i, feat in enumerate(feats):
        elements += _element_from_feature(path, i, feat, geo, notes)
    meta = obj.get("irujax:meta", {})
    if not isinstance(meta, dict):
        raise DataFormatError("expected an object", path=path, field="irujax:meta")
    if notes:
        meta = {**meta, "warnings": tuple(notes)}
    vmap = VectorMap(tuple(elements), frame=out_frame, meta=meta)
    if T_world_lidar is not None and vmap.frame == FRAME_WORLD:
        vmap = world_to_lidar(vmap, T_world_lidar)
    return vmap


def world_to_lidar(vmap: VectorMap, T_world_lidar: ArrayIn) -> VectorMap:
    """The exact inverse of ``vmap.transformed(T, "world")``, ``T`` = ``T_world_lidar`` rigidified.

    3-D points go through the inverse transform. 2-D points were mapped at sensor z = 0, so
    they come back by solving ``xy_world = T[:2, :2] @ xy + T[:2, 3]`` (the sensor-frame
    plane z = 0), not by assuming world z = 0.
    """
    T = geometry.rigidify(_frames.check_T(T_world_lidar))
    Tinv = geometry.invert(T)
    out = []
    for e in vmap.elements:
        if e.points.shape[1] == 3:
            q = geometry.apply(Tinv, e.points)
        else:
            q = np.linalg.solve(T[:2, :2], (e.points - T[:2, 3]).T).T
        out.append(dataclasses.replace(e, points=q))
    return VectorMap(tuple(out), frame=FRAME_LIDAR, meta=dict(vmap.meta))


def read_json_file(path: str | Path) -> Any:
    """Parses a JSON map file; every failure is a one-line ``IrujaxError``.

    Only regular files of at most ``MAX_JSON_BYTES`` are read (``irujax.io._files``); text
    that is not UTF-8, bad JSON, nesting too deep for the parser and integers with more
    digits than Python converts are ``DataFormatError``s.
    """
    path = Path(path)
    raw = read_file_bytes(path, field=None, what="map file", max_bytes=MAX_JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise DataFormatError(f"cannot read: not UTF-8 text ({e.reason} at byte {e.start})",
                              path=path) from None  # fmt: skip
    if text.startswith("\ufeff"):  # a byte-order mark
        text = text[1:]
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise DataFormatError(
            f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", path=path
        ) from None
    except ValueError as e:  # an integer with more digits than int() converts
        raise DataFormatError(f"invalid JSON: {str(e).split(':')[0]}", path=path) from None
    except RecursionError:
        raise DataFormatError("invalid JSON: nested too deeply to parse", path=path) from None


def read_geojson(
    path: str | Path,
    *,
    T_world_lidar: ArrayIn | None = None,
    frame: str | None = None,
    origin_latlon: ArrayIn | None = None,
) -> VectorMap:
    """Reads a GeoJSON map written by ``write_geojson`` (or a foreign RFC 7946 file).

    An irujax lon/lat file comes back in its source frame (the sensor frame for maps written
    from it); a local-metres file in the frame it names; a foreign file in ``"wgs84"`` with
    points in lon/lat degrees, or in the sensor frame with ``origin_latlon``. A file that
    names its frame some other way (a ``crs`` member irujax cannot place, or local metres
    under no name at all) is refused unless ``frame`` says what it is (``geojson_to_map``). A
    world-frame map is moved into the sensor frame when ``T_world_lidar`` is given. Polygon
    rings lose their repeated closing vertex.

    Raises:
      MissingDataError: no such file.
      DataFormatError: bad JSON or a malformed member (named in the message).
    """
    return geojson_to_map(read_json_file(path), path, T_world_lidar=T_world_lidar, frame=frame,
                          origin_latlon=origin_latlon)  # fmt: skip


__all__ = ["geojson_dict", "geojson_to_map", "read_geojson", "write_geojson"]
