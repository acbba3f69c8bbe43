"""MapTR vector JSON: the ``results`` file MapTR's evaluation reads, and its ``GTs`` file.

Written exactly in the layout of MapTR's ``nuscenes_map_dataset.py`` (``_format_bbox`` /
``_format_gt``, hustvl/MapTR @ a6872d8)::

    results file: {"meta": {"use_camera": bool, "use_lidar": bool, "use_radar": false,
                            "use_map": false, "use_external": false, "irujax:...": ...},
                   "results": [{"sample_token": str,
                                "vectors": [{"pts": [[x, y], ...], "pts_num": 20,
                                             "cls_name": "divider", "type": 0,
                                             "confidence_level": 0.93, "irujax:...": ...}]}]}
    GTs file:     {"GTs": [{"sample_token": str,
                            "vectors": [{"pts": ..., "pts_num": n, "cls_name": ..., "type": ...}]}],
                   "meta": {"irujax:...": ...}}

- **Classes** (``classes=``): ``"maptr"`` is MapTR's own ``map_classes``
  ``[divider, ped_crossing, boundary]`` (type = index), lane dividers -> ``divider``, crossings
  -> ``ped_crossing``, stop lines dropped (MapTR has no such class; the meta member
  ``irujax:dropped`` counts them). ``"irujax"`` keeps them as a fourth class, ``stop_line``
  (type 3): set ``map_classes = ['divider', 'ped_crossing', 'boundary', 'stop_line']`` in the
  MapTR config to evaluate it. irujax has no road-boundary class, so ``boundary`` stays empty.
- **Coordinates**: metres of the map's frame minus the patch centre, i.e. centred on
  MapTR's ``pc_range`` ``[-W/2, -H/2, zmin, W/2, H/2, zmax]`` (``meta["irujax:pc_range_xy"]``
  gives ``[-W/2, -H/2, W/2, H/2]``; default patch: ``GridSpec()``'s 60 x 60 m around (40, 0)).
- **Instances**, as MapTR builds its GT from a map: every element is clipped to the patch; a
  line gives one instance per piece (pieces that join are merged), a crossing the exterior
  ring(s) of the polygon's part inside the patch, closed (first point repeated last).
- **Points**: a results instance holds ``num_points`` points (MapTR's
  ``fixed_ptsnum_per_pred_line``, 20 by default) evenly spaced along it, both ends included;
  MapTR stacks predictions into one array, so the count must be the same for all. A GT
  instance keeps its vertices (MapTR resamples GT itself).
- Samples are written in the order given: MapTR pairs the results and GTs lists by position.
- Extra members (``irujax:element_id``, ``irujax:source``, ``irujax:frames_used``,
  ``irujax:attributes``; meta ``irujax:frame``, ``irujax:patch_center``, ...) are ignored by
  MapTR and let ``read_maptr_json`` put the map back into its frame.

``read_maptr_json`` also reads MapTR's own files (no irujax members: frame ``"bev_patch"``,
patch-centred) and the HDMapNet submission layout (``results`` an object keyed by sample
token; types 0 divider, 1 ped_crossing, 2 boundary unless ``meta["irujax:type_names"]``, which
files of earlier irujax versions carry, says otherwise).
"""

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike

from irujax import atomic
from irujax.errors import DataFormatError
from irujax.export.geojson import _jsonable, read_json_file
from irujax.io.map_checks import check_element
from irujax.types import SOURCES, GridSpec, MapClass, MapElement, VectorMap

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""

MAPTR_CLASSES: tuple[str, ...] = ("divider", "ped_crossing", "boundary")
"""MapTR's ``map_classes`` on nuScenes / Argoverse 2 (``type`` is the index)."""

CLASS_SETS: dict[str, tuple[str, ...]] = {
    "maptr": MAPTR_CLASSES,
    "irujax": MAPTR_CLASSES + ("stop_line",),
}
"""The class lists ``classes=`` chooses from: MapTR's three, or those plus ``stop_line``."""

NUM_POINTS = 20
"""MapTR's ``fixed_ptsnum_per_pred_line`` (points per predicted instance)."""

_NAME_OF_CLASS = {
    MapClass.LANE_DIVIDER: "divider",
    MapClass.PED_CROSSING: "ped_crossing",
    MapClass.STOP_LINE: "stop_line",
}
_CLASS_OF_NAME: dict[str, MapClass | None] = {
    "divider": MapClass.LANE_DIVIDER,
    "lane_divider": MapClass.LANE_DIVIDER,
    "ped_crossing": MapClass.PED_CROSSING,
    "stop_line": MapClass.STOP_LINE,
    "boundary": None,  # no irujax class: read as skipped
    "contours": None,  # HDMapNet's name for it
}
HDMAPNET_TYPES = ("divider", "ped_crossing", "boundary")
"""Type numbering of the HDMapNet submission layout."""


def class_list(classes: "str | Sequence[str]") -> tuple[str, ...]:
    """The class names of ``classes`` (``"maptr"``, ``"irujax"`` or an explicit list).

    >>> class_list("irujax")
    ('divider', 'ped_crossing', 'boundary', 'stop_line')
    """
    if isinstance(classes, str):
        if classes not in CLASS_SETS:
            raise ValueError(f"classes: expected one of {sorted(CLASS_SETS)}, got {classes!r}")
        return CLASS_SETS[classes]
    names = tuple(str(c) for c in classes)
    unknown = [n for n in names if n not in _CLASS_OF_NAME]
    if unknown or len(set(names)) != len(names):
        raise ValueError(f"classes: unknown or repeated class names in {names}")
    return names


def resample_evenly(xy: np.ndarray, num: int) -> np.ndarray:
    """``num`` points evenly spaced in arc length along the polyline ``xy``, both ends included.

    >>> resample_evenly(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]), 4)
    array([[0., 0.],
           [1., 0.],
           [2., 0.],
           [2., 1.]])
    """
    xy = np.asarray(xy, np.float64)[:, :2]
    line = shapely.LineString(xy)
    d = np.linspace(0.0, line.length, num)
    out = shapely.get_coordinates(shapely.line_interpolate_point(line, d))
    out[0], out[-1] = xy[0], xy[-1]  # exact ends (a closed ring stays closed)
    return out


def _ring_parts(geom) -> list[np.ndarray]:
    if geom.is_empty:
        return []
    if geom.geom_type == "Polygon":
        return [np.asarray(geom.exterior.coords, np.float64)[:, :2]]
    if hasattr(geom, "geoms"):
        return [r for g in geom.geoms for r in _ring_parts(g)]
    return []  # a point or line left by the clip: no area


def _line_parts(geom) -> list[np.ndarray]:
    if geom.is_empty:
        return []
    if geom.geom_type in ("MultiLineString", "GeometryCollection"):
        lines = [g for g in geom.geoms if g.geom_type == "LineString" and g.length > 0]
        if not lines:
            return []
        geom = shapely.line_merge(shapely.MultiLineString(lines))
    if geom.geom_type == "LineString":
        return [np.asarray(geom.coords, np.float64)[:, :2]] if geom.length > 0 else []
    return [np.asarray(g.coords, np.float64)[:, :2] for g in geom.geoms if g.length > 0]


def instances(e: MapElement, center: np.ndarray, half: np.ndarray) -> list[np.ndarray]:
    """The MapTR instances of one element: patch-centred (P, 2) polylines inside the patch.

    A crossing's instances are closed rings (first point repeated last).
    """
    xy = e.xy - center
    inside = bool(np.all(np.abs(xy) <= half))
    if e.is_polygon:
        ring = np.vstack([xy, xy[:1]])
        if inside:
            return [ring] if len(np.unique(xy, axis=0)) >= 3 else []  # kept as drawn
        poly = shapely.make_valid(shapely.Polygon(ring))
        return _ring_parts(shapely.intersection(poly, shapely.box(*(-half), *half)))
    if inside:
        return [xy] if np.any(np.diff(xy, axis=0) != 0) else []
    return _line_parts(shapely.intersection(shapely.LineString(xy), shapely.box(*(-half), *half)))


def _patch(patch_center: ArrayIn | None, patch_size: ArrayIn | None) -> tuple[np.ndarray, ...]:
    g = GridSpec()
    center = np.asarray(g.center if patch_center is None else patch_center, dtype=np.float64)
    if center.shape != (2,) or not np.all(np.isfinite(center)):
        raise ValueError(f"patch_center: expected (x, y), got {patch_center!r}")
    size = np.asarray(
        (g.x_max - g.x_min, g.y_max - g.y_min) if patch_size is None else patch_size, np.float64
    )
    if size.shape != (2,) or not np.all(np.isfinite(size)) or not np.all(size > 0):
        raise ValueError(f"patch_size: expected (width, height) > 0, got {patch_size!r}")
    return center, size / 2.0


def _vectors(
    vmap: VectorMap,
    center: np.ndarray,
    half: np.ndarray,
    names: tuple[str, ...],
    num_points: int | None,
    ground_truth: bool,
    dropped: dict[str, int],
) -> list[dict[str, Any]]:
    out = []
    for e in vmap.elements:
        name = _NAME_OF_CLASS[e.cls]
        if name not in names:
            dropped[name] = dropped.get(name, 0) + 1
            continue
        for pts in instances(e, center, half):
            if num_points is not None:
                pts = resample_evenly(pts, num_points)
            vec: dict[str, Any] = {
                "pts": pts.tolist(),
                "pts_num": int(len(pts)),
                "cls_name": name,
                "type": names.index(name),
            }
            if not ground_truth:
                vec["confidence_level"] = float(e.confidence)
            vec.update(
                {
                    "irujax:element_id": e.element_id,
                    "irujax:source": e.source,
                    "irujax:frames_used": int(e.frames_used),
                    "irujax:attributes": _jsonable(dict(e.attributes)),
                }
            )
            out.append(vec)
    return out


def maptr_dict(
    results: "VectorMap | Mapping[str, VectorMap]",
    *,
    sample_token: str = "0",
    patch_center: ArrayIn | None = None,
    patch_size: ArrayIn | None = None,
    num_points: int | None = NUM_POINTS,
    classes: "str | Sequence[str]" = "maptr",
    ground_truth: bool = False,
    use_camera: bool | None = None,
    use_lidar: bool | None = None,
) -> dict[str, Any]:
    """The JSON object ``write_maptr_json`` writes (see there)."""
    if isinstance(results, VectorMap):
        results = {sample_token: results}
    if not results:
        raise ValueError("write_maptr_json: no samples")
    names = class_list(classes)
    if num_points is not None and (isinstance(num_points, bool) or int(num_points) < 2):
        raise ValueError(f"num_points: expected an int >= 2 or None, got {num_points!r}")
    center, half = _patch(patch_center, patch_size)
    frames = {m.frame for m in results.values()}
    if len(frames) != 1:
        raise ValueError(f"write_maptr_json: samples are in different frames: {sorted(frames)}")
    sources = {e.source for m in results.values() for e in m.elements}
    if use_camera is None:
        use_camera = bool(sources & {"camera", "fusion", "ipm"}) or not sources
    if use_lidar is None:
        use_lidar = bool(sources & {"lidar", "fusion"}) or not sources
    dropped: dict[str, int] = {}
    samples = [
        {
            "sample_token": str(tok),
            "vectors": _vectors(m, center, half, names, num_points, ground_truth, dropped),
        }
        for tok, m in results.items()
    ]
    if len({s["sample_token"] for s in samples}) != len(samples):
        raise ValueError("write_maptr_json: repeated sample tokens")
    irujax_meta = {
        "irujax:frame": frames.pop(),
        "irujax:patch_center": center.tolist(),
        "irujax:pc_range_xy": [*(-half).tolist(), *half.tolist()],
        "irujax:coordinates": "x, y in metres of irujax:frame minus irujax:patch_center; "
        "elements clipped to the patch",
        "irujax:map_classes": list(names),
        "irujax:num_points": num_points,
        "irujax:dropped": dropped,
    }
    if ground_truth:
        return {"GTs": samples, "meta": irujax_meta}
    meta = {
        "use_camera": bool(use_camera),
        "use_lidar": bool(use_lidar),
        "use_radar": False,
        "use_map": False,
        "use_external": False,
        **irujax_meta,
    }
    return {"meta": meta, "results": samples}


def write_maptr_json(
    path: str | Path,
    results: "VectorMap | Mapping[str, VectorMap]",
    *,
    sample_token: str = "0",
    patch_center: ArrayIn | None = None,
    patch_size: ArrayIn | None = None,
    num_points: int | None = NUM_POINTS,
    classes: "str | Sequence[str]" = "maptr",
    ground_truth: bool = False,
    use_camera: bool | None = None,
    use_lidar: bool | None = None,
) -> Path:
    """Writes maps as a MapTR results file (or, ``ground_truth=True``, a GTs file), atomically.

    Args:
      path: the output file.
      results: one map (stored under ``sample_token``) or ``{sample_token: map}`` in the order
        the samples should have; all in one frame.
      sample_token: the token of a single map.
      patch_center: (x, y) of the patch centre (MapTR's ego origin), metres; default
        ``GridSpec().center``.
      patch_size: (width, height) of the patch (the x and y extents of MapTR's ``pc_range``);
        default ``GridSpec()``'s, 60 x 60 m. Elements are clipped to it.
      num_points: points per instance, evenly spaced (MapTR's ``fixed_ptsnum_per_pred_line``);
        None keeps each instance's vertices. ``ground_truth`` files keep them by default.
      classes: ``"maptr"`` (stop lines dropped), ``"irujax"`` (stop lines as class 3), or an
        explicit list of class names.
      ground_truth: write MapTR's ``GTs`` layout (no ``confidence_level``) instead.
      use_camera: the ``meta`` flag; by default true when an element comes from the camera
        branch (``camera``, ``fusion``, ``ipm``) or the map is empty.
      use_lidar: likewise for the LiDAR branch (``lidar``, ``fusion``).

    Returns:
      The path written.
    """
    obj = maptr_dict(
        results, sample_token=sample_token, patch_center=patch_center, patch_size=patch_size,
        num_points=num_points, classes=classes, ground_truth=ground_truth,
        use_camera=use_camera, use_lidar=use_lidar,
    )  # fmt: skip
    return atomic.write_text(path, json.dumps(obj, allow_nan=False) + "\n")


def write_maptr_gts(path: str | Path, maps: "VectorMap | Mapping[str, VectorMap]", **kw) -> Path:
    """``write_maptr_json(path, maps, ground_truth=True, num_points=None, **kw)``: MapTR's
    ``GTs`` file, each instance with its own vertices."""
    kw.setdefault("num_points", None)
    return write_maptr_json(path, maps, ground_truth=True, **kw)


def _number(path: Path, field: str, v: Any) -> float:
    try:
        f = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
    except OverflowError:  # an integer beyond float's range
        f = math.nan
    if not math.isfinite(f):
        text = repr(v) if len(repr(v)) <= 40 else repr(v)[:37] + "..."
        raise DataFormatError(f"expected a finite number, got {text}", path=path, field=field)
    return f


def _samples(obj: dict, path: Path) -> tuple[list[tuple[str, str, Any]], bool, tuple[str, ...]]:
    """``([(token, field, vectors)], ground_truth, type names)`` of any supported layout."""
    meta = obj.get("meta", {})
    if not isinstance(meta, dict):
        raise DataFormatError("expected an object", path=path, field="meta")
    if "GTs" in obj:
        key, ground_truth = "GTs", True
    elif "results" in obj:
        key, ground_truth = "results", False
    else:
        raise DataFormatError("missing: expected 'results' or 'GTs'", path=path, field="results")
    entries = obj[key]
    out = []
    if isinstance(entries, list):  # MapTR
        names = meta.get("irujax:map_classes", MAPTR_CLASSES)
        field = "meta.irujax:map_classes"
        for i, s in enumerate(entries):
            where = f"{key}[{i}]"
            if not isinstance(s, dict):
                raise DataFormatError("expected an object", path=path, field=where)
            tok = s.get("sample_token")
            if not isinstance(tok, str) or not tok:
                raise DataFormatError("expected a non-empty string", path=path,
                                      field=f"{where}.sample_token")  # fmt: skip
            out.append((tok, f"{where}.vectors", s.get("vectors")))
    elif isinstance(entries, dict):  # HDMapNet: {token: [vectors]}
        legacy = meta.get("irujax:type_names")
        field = "meta.irujax:type_names"
        if legacy is None:
            names = HDMAPNET_TYPES
        elif isinstance(legacy, dict) and all(isinstance(k, str) for k in legacy):
            try:
                names = tuple(legacy[str(i)] for i in range(len(legacy)))
            except KeyError:
                raise DataFormatError("expected keys '0', '1', ...", path=path,
                                      field=field) from None  # fmt: skip
        else:
            raise DataFormatError("expected an object", path=path, field=field)
        out = [(str(tok), f"{key}.{tok}", v) for tok, v in entries.items()]
    else:
        raise DataFormatError("expected a list of samples", path=path, field=key)
    if not (isinstance(names, (list, tuple)) and all(n in _CLASS_OF_NAME for n in names)):
        raise DataFormatError(f"expected a list of class names from {sorted(_CLASS_OF_NAME)}",
                              path=path, field=field)  # fmt: skip
    toks = [t for t, _, _ in out]
    if len(set(toks)) != len(toks):
        dup = next(t for t in toks if toks.count(t) > 1)
        raise DataFormatError(f"sample {dup!r} appears twice", path=path, field=key)
    return out, ground_truth, tuple(names)


def maptr_to_maps(obj: Any, path: str | Path) -> dict[str, VectorMap]:
    """A parsed MapTR results / GTs (or HDMapNet) object -> ``{sample_token: VectorMap}``."""
    path = Path(path)
    if not isinstance(obj, dict):
        raise DataFormatError("expected a JSON object", path=path, field="results")
    samples, ground_truth, names = _samples(obj, path)
    meta = obj.get("meta", {})
    frame = meta.get("irujax:frame", "bev_patch")
    if not isinstance(frame, str):
        raise DataFormatError("expected a string", path=path, field="meta.irujax:frame")
    c = meta.get("irujax:patch_center", [0.0, 0.0])
    if not (isinstance(c, list) and len(c) == 2):
        raise DataFormatError("expected [x, y]", path=path, field="meta.irujax:patch_center")
    center = np.array([_number(path, f"meta.irujax:patch_center[{i}]", v) for i, v in enumerate(c)])
    default_source = "ground_truth" if ground_truth else "fusion"
    out = {}
    for token, where, vectors in samples:
        notes: list[str] = []
        skipped: dict[str, int] = {}
        if not isinstance(vectors, list):
            raise DataFormatError("expected a list of vectors", path=path, field=where)
        elements = []
        for i, vec in enumerate(vectors):
            f = f"{where}[{i}]"
            if not isinstance(vec, dict):
                raise DataFormatError("expected an object", path=path, field=f)
            name = vec.get("cls_name")
            if name is not None:
                if name not in _CLASS_OF_NAME:
                    raise DataFormatError(f"expected one of {sorted(_CLASS_OF_NAME)}, got "
                                          f"{str(name)[:40]!r}", path=path,
                                          field=f"{f}.cls_name")  # fmt: skip
            else:
                t = vec.get("type")
                if isinstance(t, bool) or not isinstance(t, int) or not 0 <= t < len(names):
                    raise DataFormatError(f"expected one of {list(range(len(names)))} (classes "
                                          f"{', '.join(names)}), got {t!r}", path=path,
                                          field=f"{f}.type")  # fmt: skip
                name = names[t]
            cls = _CLASS_OF_NAME[name]
            if cls is None:
                skipped[name] = skipped.get(name, 0) + 1
                continue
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
            source = vec.get("irujax:source", default_source)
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
        for name, k in skipped.items():
            notes.append(f"{path}: {where}: {k} {name} instance(s) skipped (irujax has no "
                         f"{name} class)")  # fmt: skip
        meta_out: dict[str, Any] = {"sample_token": token}
        if "stop_line" not in names:
            meta_out["absent_classes"] = ("stop_line",)
        if notes:
            meta_out["warnings"] = tuple(notes)
        out[token] = VectorMap(tuple(elements), frame=frame, meta=meta_out)
    return out


def read_maptr_json(path: str | Path) -> dict[str, VectorMap]:
    """Reads a MapTR results or GTs file (or an HDMapNet submission) as ``{token: VectorMap}``.

    Samples come in file order. Points come back in ``meta["irujax:frame"]`` (the patch centre
    added back); a foreign file without irujax members is read in its own patch-centred frame,
    named ``"bev_patch"``. A vector's class is its ``cls_name`` when present, else its
    ``type`` in the file's class list (MapTR's ``divider, ped_crossing, boundary`` unless
    ``meta["irujax:map_classes"]`` names another). ``boundary`` instances are skipped with a
    note. Missing ``confidence_level`` is 1 (HDMapNet's rule; GT files have none);
    ``pts_num`` limits the points used. A file whose class list lacks ``stop_line`` (MapTR's
    own) says so in each map's ``meta["absent_classes"]``.

    Raises:
      MissingDataError: no such file.
      DataFormatError: bad JSON or a malformed member (named in the message).
    """
    return maptr_to_maps(read_json_file(path), path)
