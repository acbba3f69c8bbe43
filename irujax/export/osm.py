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

Every primitive of an element also says the frame of its nodes and how to get back to the
map's: ``irujax:node_frame=wgs84``, ``irujax:origin_latlon`` ("lat lon"),
``irujax:rotation_enu_from_map`` (the 3x3 rotation from the map frame into east/north/up,
row-major), ``irujax:axes`` and ``irujax:map_frame`` (the frame the map was in), so that
``read_lanelet2_osm`` needs neither the origin nor the pose. It also carries ``irujax:class``, ``irujax:confidence``, ``irujax:source``,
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
from irujax.errors import DataFormatError, IrujaxError
from irujax.export import _frames
from irujax.io._files import check_regular_file
from irujax.io.map_checks import check_element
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


FRAME_TAGS = ("irujax:origin_latlon", "irujax:rotation_enu_from_map", "irujax:map_frame")
"""The tags that say how the nodes' lat/lon go back to the map frame."""


def _frame_tags(frame: str, origin: tuple[float, float], R: np.ndarray, rotated: bool) -> dict:
    return {
        "irujax:node_frame": "wgs84",
        "irujax:origin_latlon": f"{origin[0]!r} {origin[1]!r}",
        "irujax:rotation_enu_from_map": " ".join(repr(float(v)) for v in R.reshape(-1)),
        "irujax:axes": "rotated by T_world_lidar" if rotated else "map x/y taken as east/north",
        "irujax:map_frame": frame,
    }


def _tags(e: MapElement, frame_tags: dict[str, str]) -> dict[str, str]:
    return {
        **frame_tags,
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
    from lanelet2.core import (
        Area,
        AttributeMap,
        Lanelet,
        LaneletMap,
        LineString3d,
        Point3d,
        AllWayStop,
        LaneletWithStopLine,
    )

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
    frame_tags = _frame_tags(vmap.frame, _frames.check_origin(origin_latlon), R,
                             T_world_lidar is not None)  # fmt: skip
    m = LaneletMap()
    dividers: list = []
    stops: list = []
    for e in vmap.elements:
        p3 = e.points if e.points.shape[1] == 3 else np.c_[e.points, np.zeros(len(e.points))]
        q = p3 @ R.T  # east, north, up (2-D points at map-frame z = 0)
        keep = np.r_[True, np.any(np.diff(q, axis=0) != 0, axis=1)]
        q = q[keep]
        tags = _tags(e, frame_tags)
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
            ls = LineString3d(getId(), pts, AttributeMap(attrs))
            m.add(ls)
            (stops if e.cls == MapClass.STOP_LINE else dividers).append((ls, q[:, :2]))
    with_stop = []
    for stop, lanes in approach_lanes(dividers, stops):
        for left, left_inv, right, right_inv in lanes:
            lb = left.invert() if left_inv else left
            rb = right.invert() if right_inv else right
            attrs = {"type": "lanelet", "subtype": "road", "location": "urban",
                     "one_way": "yes", "participant:vehicle": "yes",
                     "irujax:derived": "between neighbouring dividers that end at a stop line"}
            with_stop.append((Lanelet(getId(), lb, rb, AttributeMap(attrs)), stop))  # fmt: skip
    if with_stop:
        # every approach has a stop line and no signal is mapped: Lanelet2's rule for that
        attrs = {"type": "regulatory_element", "subtype": "all_way_stop",
                 "irujax:derived": "each approach lanelet stops at its stop line (ref_line)"}
        rule = AllWayStop(getId(), AttributeMap(attrs),
                          [LaneletWithStopLine(lt, st) for lt, st in with_stop])  # fmt: skip
        for lt, _ in with_stop:
            lt.addRegulatoryElement(rule)
            m.add(lt)
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix=".irujax-osm-") as tmp:
        tmp_file = Path(tmp) / "map.osm"
        ll.io.write(str(tmp_file), m, proj)
        data = tmp_file.read_bytes()
    return atomic.write_bytes(path, data)


APPROACH_REACH_M = 3.0
"""A divider belongs to a stop line's approach when one of its ends is this close to it."""
LANE_WIDTH_M = (2.2, 5.5)
"""Neighbouring approach dividers this far apart (along the stop line) bound a lane."""


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def approach_lanes(dividers: list, stops: list) -> list:
    """The lanes of each stop line's approach, from the geometry alone.

    A divider belongs to a stop line's approach when one of its ends lies within
    ``APPROACH_REACH_M`` of the stop line and it meets the line at more than 60 degrees; it
    is oriented to end there (traffic runs towards the stop line). Approach dividers are
    ordered along the stop line, and each neighbouring pair ``LANE_WIDTH_M`` apart bounds one
    lane, its left bound the one on the left of the driving direction.

    Args:
      dividers, stops: ``[(handle, (P, 2) east/north points)]``.

    Returns:
      ``[(stop handle, [(left handle, left reversed?, right handle, right reversed?)])]`` for
      the stop lines with at least one lane.
    """
    out = []
    for stop, sq in stops:
        a, b = sq[0], sq[-1]
        length = float(np.hypot(*(b - a)))
        if length == 0:
            continue
        u = (b - a) / length
        ends = []
        for handle, q in dividers:
            for reversed_, end, prev in ((False, q[-1], q[-2]), (True, q[0], q[1])):
                t = float(np.dot(end - a, u))
                off = abs(_cross(u, end - a))
                d = end - prev
                n = float(np.hypot(*d))
                if n == 0 or not -APPROACH_REACH_M <= t <= length + APPROACH_REACH_M:
                    continue
                if off <= APPROACH_REACH_M and abs(float(np.dot(d / n, u))) < 0.5:
                    ends.append((t, handle, reversed_, d / n))
                    break
        ends.sort(key=lambda x: x[0])
        lanes = []
        for (t0, h0, r0, d0), (t1, h1, r1, d1) in zip(ends, ends[1:], strict=False):
            if not LANE_WIDTH_M[0] <= t1 - t0 <= LANE_WIDTH_M[1] or np.dot(d0, d1) < 0.8:
                continue
            drive = (d0 + d1) / np.linalg.norm(d0 + d1)
            # the divider further along the stop line lies left of the drive when u points left
            left_is_1 = _cross(drive, u) > 0
            lanes.append((h1, r1, h0, r0) if left_is_1 else (h0, r0, h1, r1))
        if lanes:
            out.append((stop, lanes))
    return out


def read_lanelet2_osm(
    path: str | Path,
    *,
    origin_latlon: ArrayIn | None = None,
    T_world_lidar: ArrayIn | None = None,
) -> VectorMap:
    """Reads the dividers, stop lines and crosswalk areas of a Lanelet2 OSM file.

    ``line_thin``/``line_thick`` line strings (not area bounds) are lane dividers (``style``
    from ``subtype``), ``stop_line`` line strings stop lines, areas with ``subtype=crosswalk``
    crossings. Points come back in the map frame they were written from (the inverse of
    ``write_lanelet2_osm``), 3-D (z from ``ele``). The origin and rotation come from the
    file's ``irujax:`` frame tags; ``origin_latlon`` / ``T_world_lidar`` are needed only for
    files without them (e.g. from other tools: without ``T_world_lidar`` their east/north are
    taken as the sensor's x/y, with a note), and are refused when they contradict the tags.

    The file is first checked to be well-formed XML whose root is ``<osm>`` (stdlib
    ``xml.etree.ElementTree.iterparse``, element by element, so memory stays bounded);
    Lanelet2's own parser, which raises a bare ``RuntimeError`` on a truncated file, only sees
    files that pass. Every element then goes through ``irujax.io.map_checks.check_element``
    (far coordinates skipped, self-intersecting crossings kept; notes in
    ``meta["warnings"]``).

    Raises:
      IrujaxError: lanelet2 is not installed.
      MissingDataError: no such file.
      DataFormatError: not valid OSM XML, Lanelet2 reports errors while loading, an
        ``irujax:`` tag holds an unusable value, no origin is known, or the given origin or
        rotation contradicts the file's.
    """
    path = Path(path)
    found = check_osm_xml(path)
    origin, R, file_frame, notes = _file_frame(path, found, origin_latlon, T_world_lidar)
    ll = _lanelet2()
    proj = _projector(ll, origin)
    try:
        lmap, errors = ll.io.loadRobust(str(path), proj)
    except RuntimeError as e:  # lanelet2 raises this for files its parser cannot read
        raise DataFormatError(f"Lanelet2 cannot load it ({_first_line(e)})", path=path,
                              field="osm") from None  # fmt: skip
    if errors:
        raise DataFormatError(
            f"Lanelet2 reports {len(errors)} error(s), first: {errors[0]}", path=path, field="osm"
        )
    frames = {file_frame} if file_frame else set()

    def xyz(prim) -> np.ndarray:
        enu = np.array([[p.x, p.y, p.z] for p in prim], dtype=np.float64).reshape(-1, 3)
        return _frames.from_enu(enu[:, :2], enu[:, 2], R)

    def common(attrs, where: str) -> dict:
        get = {k: v for k, v in attrs.items()}
        if not file_frame:  # written by irujax before the frame tags
            frames.add(get.get("irujax:frame", FRAME_LIDAR))
        try:
            out = {
                "confidence": float(get.get("irujax:confidence", "1.0")),
                "source": get.get("irujax:source", "ground_truth"),
                "frames_used": int(get.get("irujax:frames_used", "0")),
                "element_id": get.get("irujax:element_id", ""),
            }
        except (ValueError, OverflowError) as e:
            raise DataFormatError(f"unusable irujax tag ({_first_line(e)})", path=path,
                                  field=where) from None  # fmt: skip
        return out

    def add(cls: MapClass, pts: np.ndarray, where: str, **kw) -> None:
        keep, note = check_element(cls, pts, f"{path}: {where}")
        if note:
            notes.append(note)
        if not keep:
            return
        try:
            elements.append(MapElement(cls=cls, points=pts, **kw))
        except ValueError as e:
            raise DataFormatError(str(e), path=path, field=where) from None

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
        where = f"area {area.id}"
        add(MapClass.PED_CROSSING, pts, where, **common(area.attributes, where))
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
        where = f"linestring {ls.id}"
        add(cls, xyz(ls), where, attributes=extra, **common(attrs, where))
    elements.sort(key=lambda e: (int(e.cls), e.element_id))
    if len(frames) > 1:
        raise DataFormatError(
            f"primitives name different frames {sorted(frames)}", path=path, field="irujax:frame"
        )
    frame = frames.pop() if frames else FRAME_LIDAR
    meta: dict[str, Any] = {"source_file": str(path)}
    if notes:
        meta["warnings"] = tuple(notes)
    return VectorMap(tuple(elements), frame=frame, meta=meta)


def _file_frame(path: Path, found: dict[str, set[str]], origin_latlon, T_world_lidar):
    """``(origin, R, map frame or "", notes)`` from the file's frame tags and the caller's."""
    for k, vals in found.items():
        if len(vals) > 1:
            raise DataFormatError(f"primitives disagree: {sorted(vals)[:2]}", path=path, field=k)
    notes: list[str] = []
    tag = {k: next(iter(v)) for k, v in found.items()}
    origin = None
    if "irujax:origin_latlon" in tag:
        try:
            origin = _frames.check_origin([float(v) for v in tag["irujax:origin_latlon"].split()])
        except ValueError as e:
            raise DataFormatError(_first_line(e), path=path,
                                  field="irujax:origin_latlon") from None  # fmt: skip
        if origin_latlon is not None:
            given = _frames.check_origin(origin_latlon)
            if max(abs(a - b) for a, b in zip(given, origin, strict=True)) > 1e-9:
                raise DataFormatError(f"the file was written with origin {origin[0]:.7f},"
                                      f"{origin[1]:.7f}, not {given[0]:.7f},{given[1]:.7f}; "
                                      "leave --origin-latlon out", path=path,
                                      field="irujax:origin_latlon")  # fmt: skip
    elif origin_latlon is not None:
        origin = _frames.check_origin(origin_latlon)
    else:
        raise DataFormatError("the file does not record its origin: pass the origin it was "
                              "written with (origin_latlon, irujax eval --origin-latlon)",
                              path=path, field="origin_latlon")  # fmt: skip
    if "irujax:rotation_enu_from_map" in tag:
        try:
            R = np.array([float(v) for v in tag["irujax:rotation_enu_from_map"].split()])
            if R.shape != (9,) or not np.all(np.isfinite(R)):
                raise ValueError("expected 9 finite numbers")
        except ValueError as e:
            raise DataFormatError(_first_line(e), path=path,
                                  field="irujax:rotation_enu_from_map") from None  # fmt: skip
        R = R.reshape(3, 3)
        if T_world_lidar is not None:
            given = _frames.rotation_en(T_world_lidar)
            if np.max(np.abs(given - R)) > 1e-6:
                raise DataFormatError("T_world_lidar's rotation differs from the one the file "
                                      "was written with; leave the pose out", path=path,
                                      field="irujax:rotation_enu_from_map")  # fmt: skip
    else:
        R = _frames.rotation_en(T_world_lidar)
        if T_world_lidar is None:
            notes.append(f"{path}: the file does not record its rotation and no T_world_lidar "
                         "was given: east/north taken as the sensor's x/y")  # fmt: skip
    return origin, R, tag.get("irujax:map_frame", ""), notes


def _first_line(e: BaseException) -> str:
    lines = str(e).strip().splitlines()
    return lines[0][:200] if lines else type(e).__name__


MAX_OSM_BYTES = 1024 * 1024 * 1024
"""Larger OSM files are refused unread (the merged V2X-Seq TFD map is about 88 MB as JSON)."""


def check_osm_xml(path: str | Path) -> dict[str, set[str]]:
    """Checks that ``path`` is a well-formed XML document whose root element is ``<osm>``.

    Parsed with the standard library's expat (``iterparse``; entity expansion is bounded by
    expat's amplification limits) one element at a time, each cleared once read.

    Returns:
      The values of the ``FRAME_TAGS`` found, per key.

    Raises:
      MissingDataError: no such file.
      DataFormatError: not a regular file, too large, not XML, truncated XML, or XML whose
        root is not ``<osm>`` (``not valid OSM XML``).
    """
    import xml.etree.ElementTree as ET

    path = Path(path)
    check_regular_file(path, field="osm", what="OSM file", max_bytes=MAX_OSM_BYTES)
    root, depth = None, 0
    found: dict[str, set[str]] = {}
    try:
        for event, elem in ET.iterparse(path, events=("start", "end")):
            if event == "end" and elem.tag == "tag" and elem.get("k") in FRAME_TAGS:
                found.setdefault(elem.get("k"), set()).add(str(elem.get("v")))
            if event == "start":
                depth += 1
                if root is None:
                    root = elem
                    if elem.tag != "osm":
                        raise DataFormatError(f"not valid OSM XML: the root element is "
                                              f"<{str(elem.tag)[:40]}>, not <osm>", path=path,
                                              field="osm")  # fmt: skip
            else:
                depth -= 1
                if depth == 1:  # a child of the root is complete: drop it
                    root.clear()
    except ET.ParseError as e:
        raise DataFormatError(f"not valid OSM XML ({_first_line(e)})", path=path,
                              field="osm") from None  # fmt: skip
    except OSError as e:
        raise DataFormatError(f"cannot read the OSM file ({e.strerror or e})", path=path,
                              field="osm") from None  # fmt: skip
    if root is None:
        raise DataFormatError("not valid OSM XML (no element)", path=path, field="osm")
    return found
