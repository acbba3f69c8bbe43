"""Lanelet2 OSM export (optional extra ``irujax[lanelet2]``).

The map is written with Lanelet2's own writer, so ``lanelet2.io.load`` reads it back with no
errors. Tagging follows the Lanelet2 tagging specification (``LinestringTagging.md``,
``LaneletAndAreaTagging.md``):

- lane divider: a free line string ``type=line_thin``, ``subtype=dashed`` or ``solid`` (from the
  element's ``style``; ``solid`` when unknown);
- stop line: a line string ``type=stop_line``;
- crossing: an area (OSM multipolygon relation) ``type=multipolygon``, ``subtype=crosswalk``,
  ``location=urban``, whose outer bound is one closed line string ``type=zebra_marking``,
  clockwise as Lanelet2 requires for area bounds.

Every primitive also carries ``irujax:frame`` (the map frame the metres were in),
``irujax:class``, ``irujax:confidence``, ``irujax:source``,
``irujax:frames_used`` and ``irujax:element_id`` tags.

Coordinates: Lanelet2 stores lat/lon in the file and projects them with a projector chosen at
load time. Here the map's points are first turned into east/north/up metres around
``origin_latlon`` (``irujax.export._frames``: rotated by ``T_world_lidar``'s rotation when given,
else sensor x/y taken as east/north) and written through
``lanelet2.projection.LocalCartesianProjector(Origin(lat, lon, 0))``; load with the same
projector to get those metres back (``read_lanelet2_osm`` does, and rotates back into the map
frame). ``ele`` is the up component relative to the origin (2-D points are taken at map-frame
z = 0, so a tilted ``T_world_lidar`` gives them a small ``ele``); ``read_lanelet2_osm`` returns
3-D points.
"""

import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from irujax import atomic
from irujax.errors import DataFormatError, IrujaxError, MissingDataError
from irujax.export import _frames
from irujax.types import CLASS_NAMES, FRAME_LIDAR, MapClass, MapElement, VectorMap

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""


def _lanelet2():
    try:
        import lanelet2
        import lanelet2.core
        import lanelet2.io
        import lanelet2.projection
    except ImportError:
        raise IrujaxError(
            "Lanelet2 export needs the optional package lanelet2: pip install 'irujax[lanelet2]'",
            field="lanelet2",
        ) from None
    return lanelet2


def _projector(ll, origin_latlon: ArrayIn):
    lat, lon = _frames.check_origin(origin_latlon)
    return ll.projection.LocalCartesianProjector(ll.io.Origin(lat, lon, 0.0))


def _tags(e: MapElement, frame: str) -> dict[str, str]:
    return {
        "irujax:frame": frame,
        "irujax:class": CLASS_NAMES[e.cls],
        "irujax:confidence": repr(float(e.confidence)),
        "irujax:source": e.source,
        "irujax:frames_used": str(int(e.frames_used)),
        "irujax:element_id": e.element_id,
    }


def write_lanelet2_osm(
    path: str | Path,
    vmap: VectorMap,
    *,
    origin_latlon: ArrayIn,
    T_world_lidar: ArrayIn | None = None,
) -> Path:
    """Writes ``vmap`` as a Lanelet2 OSM file, atomically (module docstring for the tagging).

    Args:
      path: the output file (``.osm``).
      vmap: the map (sensor frame for ``T_world_lidar`` to apply).
      origin_latlon: WGS84 ``(lat, lon)`` of the map frame's origin.
      T_world_lidar: (4, 4) sensor -> SPD world; its rotation turns sensor axes into
        east/north.

    Raises:
      IrujaxError: lanelet2 is not installed.
    """
    import itertools

    ll = _lanelet2()
    from lanelet2.core import Area, AttributeMap, LaneletMap, LineString3d, Point3d

    # ids from a counter of this file, not lanelet2's process-wide getId(): the same map
    # gives the same bytes however many exports the process made before
    ids = itertools.count(1)

    def getId() -> int:  # noqa: N802  (mirrors lanelet2.core.getId)
        return next(ids)

    if T_world_lidar is not None and vmap.frame != FRAME_LIDAR:
        raise ValueError(
            f"write_lanelet2_osm: T_world_lidar rotates sensor axes; the map is in {vmap.frame!r}"
        )
    proj = _projector(ll, origin_latlon)
    R = _frames.rotation_en(T_world_lidar)
    m = LaneletMap()
    for e in vmap.elements:
        p3 = e.points if e.points.shape[1] == 3 else np.c_[e.points, np.zeros(len(e.points))]
        q = p3 @ R.T  # east, north, up (2-D points at map-frame z = 0)
        keep = np.r_[True, np.any(np.diff(q, axis=0) != 0, axis=1)]
        q = q[keep]
        tags = _tags(e, vmap.frame)
        if e.is_polygon:
            ring = q
            x, y = ring[:, 0], ring[:, 1]
            if float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0:
                ring = ring[::-1]  # Lanelet2 area bounds run clockwise
            pts = [Point3d(getId(), *map(float, p)) for p in ring]
            bound = LineString3d(
                getId(), pts + [pts[0]], AttributeMap({"type": "zebra_marking", **tags})
            )
            attrs = {"type": "multipolygon", "subtype": "crosswalk", "location": "urban", **tags}
            m.add(Area(getId(), [bound], [], AttributeMap(attrs)))
        else:
            if len(q) < 2:
                continue
            if e.cls == MapClass.STOP_LINE:
                attrs = {"type": "stop_line", **tags}
            else:
                style = str(e.attributes.get("style", "solid"))
                attrs = {
                    "type": "line_thin",
                    "subtype": "dashed" if style == "dashed" else "solid",
                    **tags,
                }
            pts = [Point3d(getId(), *map(float, p)) for p in q]
            m.add(LineString3d(getId(), pts, AttributeMap(attrs)))
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix=".irujax-osm-") as tmp:
        tmp_file = Path(tmp) / "map.osm"
        ll.io.write(str(tmp_file), m, proj)
        data = tmp_file.read_bytes()
    return atomic.write_bytes(path, data)


def read_lanelet2_osm(
    path: str | Path,
    *,
    origin_latlon: ArrayIn,
    T_world_lidar: ArrayIn | None = None,
) -> VectorMap:
    """Reads the dividers, stop lines and crosswalk areas of a Lanelet2 OSM file.

    ``line_thin``/``line_thick`` line strings (not area bounds) are lane dividers (``style``
    from ``subtype``), ``stop_line`` line strings stop lines, areas with ``subtype=crosswalk``
    crossings. Points come back in the map frame they were written from (the inverse of
    ``write_lanelet2_osm`` with the same origin and transform), 3-D (z from ``ele``).

    Raises:
      IrujaxError: lanelet2 is not installed.
      MissingDataError: no such file.
      DataFormatError: Lanelet2 reports errors while loading.
    """
    ll = _lanelet2()
    path = Path(path)
    if not path.is_file():
        raise MissingDataError("no such file", path=path)
    proj = _projector(ll, origin_latlon)
    lmap, errors = ll.io.loadRobust(str(path), proj)
    if errors:
        raise DataFormatError(
            f"Lanelet2 reports {len(errors)} error(s), first: {errors[0]}", path=path, field="osm"
        )
    R = _frames.rotation_en(T_world_lidar)
    frames = set()

    def xyz(prim) -> np.ndarray:
        enu = np.array([[p.x, p.y, p.z] for p in prim], dtype=np.float64)
        return _frames.from_enu(enu[:, :2], enu[:, 2], R)

    def common(attrs) -> dict:
        get = {k: v for k, v in attrs.items()}
        frames.add(get.get("irujax:frame", FRAME_LIDAR))
        out = {
            "confidence": float(get.get("irujax:confidence", "1.0")),
            "source": get.get("irujax:source", "ground_truth"),
            "frames_used": int(get.get("irujax:frames_used", "0")),
            "element_id": get.get("irujax:element_id", ""),
        }
        return out

    elements = []
    bound_ids = set()
    for area in lmap.areaLayer:
        for b in area.outerBound:
            bound_ids.add(b.id)
        subtype = area.attributes["subtype"] if "subtype" in area.attributes else ""
        if subtype != "crosswalk":
            continue
        if len(area.outerBound) == 0:
            continue
        pts = np.concatenate([xyz(b) for b in area.outerBound])
        if len(pts) > 1 and np.allclose(pts[0], pts[-1], atol=1e-9, rtol=0):
            pts = pts[:-1]
        pts = pts[::-1]  # back to counter-clockwise
        try:
            elements.append(
                MapElement(cls=MapClass.PED_CROSSING, points=pts, **common(area.attributes))
            )
        except ValueError as e:
            raise DataFormatError(str(e), path=path, field=f"area {area.id}") from None
    for ls in lmap.lineStringLayer:
        if ls.id in bound_ids:
            continue
        attrs = ls.attributes
        t = attrs["type"] if "type" in attrs else ""
        if t in ("line_thin", "line_thick"):
            cls = MapClass.LANE_DIVIDER
            extra = {"style": attrs["subtype"]} if "subtype" in attrs else {}
        elif t == "stop_line":
            cls, extra = MapClass.STOP_LINE, {}
        else:
            continue
        try:
            elements.append(MapElement(cls=cls, points=xyz(ls), attributes=extra, **common(attrs)))
        except ValueError as e:
            raise DataFormatError(str(e), path=path, field=f"linestring {ls.id}") from None
    elements.sort(key=lambda e: (int(e.cls), e.element_id))
    if len(frames) > 1:
        raise DataFormatError(
            f"primitives name different frames {sorted(frames)}", path=path, field="irujax:frame"
        )
    frame = frames.pop() if frames else FRAME_LIDAR
    return VectorMap(tuple(elements), frame=frame, meta={"source_file": str(path)})
