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

Lanes (``approach_lanes``; the thresholds are the module constants below). The map has no lane
objects, only markings, so lanes are read off the markings' geometry:

- Inbound (approach) lane: two dividers, each with an end within ``APPROACH_REACH_M`` (3 m) of
  a stop line's line and along it (at most ``SPAN_MARGIN_M`` beyond its ends), arriving across
  it, neighbours along the stop line, ``LANE_WIDTH_M`` (2.2-5.5 m) apart and within about
  25 degrees of parallel (``PARALLEL_COS``). Of a divider's two ends the one nearer the stop
  line counts (a map cropped at the stop line leaves short pieces with both ends near it).
  The lanelet drives towards the stop line; its bounds are the dividers themselves.
- Outbound lane: left of an approach (traffic keeps right), two neighbouring dividers that run
  away from the junction and whose junction-side ends lie within ``OUTBOUND_WINDOW_M`` (20 m
  back to 12 m ahead) of the stop line: an outbound dashed line starts at its first dash,
  which may lie far back. Their spacing must be within ``SAME_ROAD_WIDTH`` (25 %) of the
  approach lanes' mean width; lines closer than ``DOUBLE_LINE_M`` are one marking (a double
  centre line: the far line bounds the outbound side); a gap between two yellow lines (a
  divider's ``color`` attribute, when the map has one) is a painted median, not a lane.
- Junction (``lane_connections``): each approach's movements into the other approaches'
  outbound lanes, straight under ``THROUGH_DEG`` (45 degrees of heading change), left or
  right up to ``UTURN_DEG`` (150 degrees; U-turns are not connected); an approach's lanes
  share its movements from the left (the leftmost lane takes the leftmost movements), right
  turns into the rightmost outbound lane. A connector lanelet (``type=virtual`` bounds,
  ``turn_direction``) starts on the approach lanelet's two bound end points and ends on the
  outbound lanelet's two start points, Lanelet2's successor rule. Its bounds cannot cross: at
  each end the lane's two bounds are run straight on along their own lines to one line across
  the lane (through the end lying furthest on, or the start lying furthest back: a centre line
  often ends past the stop line, an outbound dashed line starts a dash period back), and
  between those two cross-sections both bounds are one centre curve (a cubic Hermite curve,
  tangents sized to make a symmetric turn a circular arc) offset by half the lane width to
  either side.

Rule: one ``all_way_stop`` regulatory element (Lanelet2's regulatory element tagging spec)
lists every approach lanelet as a ``yield`` lanelet with its stop line as ``ref_line``. A
``traffic_light`` element must refer to a mapped light and ``right_of_way`` must say which
lanelets have priority; the map knows neither, and an all-way stop is the element whose roles
the map fills exactly (stop at the line, then go), so nothing is claimed that was not mapped.

Checks: the ``lanelet2`` wheel on PyPI has no ``lanelet2.validation`` module. The tests check
instead what its checks that concern these lanelets would: ``lanelet2.io.loadRobust`` reports
no errors, ``RoutingGraph.checkValidity()`` none, both bounds run the same way with the right
one on the right, neither bound crosses itself or the other (shapely), successors share their
bound points, every approach and outbound lanelet is one of a simulated intersection's lanes.
"""

import dataclasses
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
        LaneletMap,
        LineString3d,
        Point3d,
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
            if e.cls == MapClass.STOP_LINE:
                stops.append((ls, q[:, :2]))
            else:
                dividers.append((ls, q[:, :2], str(e.attributes.get("color", "")) == "yellow"))
    _add_lanelets(m, dividers, stops, getId)
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix=".irujax-osm-") as tmp:
        tmp_file = Path(tmp) / "map.osm"
        ll.io.write(str(tmp_file), m, proj)
        data = tmp_file.read_bytes()
    return atomic.write_bytes(path, data)


APPROACH_REACH_M = 3.0
"""A divider bounds a stop line's approach lane when one of its ends lies this close to the
stop line's line (across it: a centre line often runs on past the stop line)."""
SPAN_MARGIN_M = 1.0
"""... and lies along the stop line, or at most this far beyond one of its ends."""
LANE_WIDTH_M = (2.2, 5.5)
"""Neighbouring parallel dividers this far apart bound a lane."""
SAME_ROAD_WIDTH = 0.25
"""An outbound lane's width is within this fraction of the approach lanes' mean width (a
median between the two directions is not a lane)."""
DOUBLE_LINE_M = 1.0
"""Dividers closer than this are one marking (a double centre line)."""
OUTBOUND_WINDOW_M = (-20.0, 12.0)
"""An outbound divider's junction-side end lies this far from the stop line (positive: towards
the junction; a dashed line begins where its first dash does, up to a dash period back)."""
PARALLEL_COS = 0.9
"""Dividers of one arm run within about 25 degrees of each other."""
CONNECTOR_POINTS = 9
"""Points per bound of a connector lanelet through the junction."""
THROUGH_DEG, UTURN_DEG = 45.0, 150.0
"""A heading change under 45 degrees is straight on, over 150 a U-turn (not connected)."""


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.hypot(*v))
    return v / n if n > 0 else None


@dataclasses.dataclass
class Approach:
    """One stop line's arm: its inbound lanes (towards the stop line) and outbound lanes.

    A bound is ``(handle, reversed?)``: the divider, and whether it runs against the lane.
    Lanes are ordered from the left of their driving direction; ``drive`` is the inbound
    driving direction (towards the junction), unit east/north.
    """

    stop: Any
    drive: np.ndarray
    inbound: list[tuple[tuple[Any, bool], tuple[Any, bool]]]
    outbound: list[tuple[tuple[Any, bool], tuple[Any, bool]]]
    outbound_dir: np.ndarray | None = None


def _ends(q: np.ndarray):
    """``(reversed?, end point, unit direction arriving at it)`` for both ends of ``q``."""
    for rev, end, prev in ((False, q[-1], q[-2]), (True, q[0], q[1])):
        d = _unit(end - prev)
        if d is not None:
            yield rev, end, d


def approach_lanes(dividers: list, stops: list) -> list[Approach]:
    """The lanes of each stop line's approach, from the geometry alone (rules: module
    docstring, "Lanes").

    Args:
      dividers: ``[(handle, (P, 2) east/north points, yellow?)]`` (``yellow``: the map says
        the line is yellow, a line between opposing traffic).
      stops: ``[(handle, (P, 2) east/north points)]``.

    Returns:
      One ``Approach`` per stop line with at least one inbound lane.
    """
    out = []
    for stop, sq in stops:
        a, b = sq[0], sq[-1]
        u = _unit(b - a)
        if u is None:
            continue
        length = float(np.hypot(*(b - a)))
        ends = []  # (position along the stop line, handle, reversed?, direction)
        for handle, q, _ in dividers:
            near = []  # the end nearer the stop line's line (a short piece has both near)
            for rev, end, d in _ends(q):
                t = float(np.dot(end - a, u))
                across = abs(_cross(u, end - a))
                if (-SPAN_MARGIN_M <= t <= length + SPAN_MARGIN_M
                        and across <= APPROACH_REACH_M
                        and abs(float(np.dot(d, u))) < 0.5):
                    near.append((across, (t, handle, rev, d, end)))
            if near:
                ends.append(min(near, key=lambda x: x[0])[1])
        ends.sort(key=lambda x: x[0])
        lanes, widths, drives = [], [], []
        for (t0, h0, r0, d0, _), (t1, h1, r1, d1, _) in zip(ends, ends[1:], strict=False):
            if not LANE_WIDTH_M[0] <= t1 - t0 <= LANE_WIDTH_M[1] or np.dot(d0, d1) < PARALLEL_COS:
                continue
            drive = _unit(d0 + d1)
            # the divider further along the stop line is on the left when u points left
            left_is_1 = _cross(drive, u) > 0
            lanes.append(((h1, r1), (h0, r0)) if left_is_1 else ((h0, r0), (h1, r1)))
            widths.append(t1 - t0)
            drives.append(drive)
        if not lanes:
            continue
        drive = _unit(np.sum(drives, axis=0))
        left_first = _cross(drive, u) < 0  # u runs from the left of the drive to its right
        if not left_first:
            lanes = lanes[::-1]
        # the approach's leftmost bound: where the outbound side begins
        left_end = [e for e in ends if (e[1], e[2]) == lanes[0][0]][0][4]
        # lateral offsets from the left bound, distances along the drive from the stop line
        origin = left_end - drive * float(np.dot(left_end - a, drive))
        outbound = _outbound_lanes(dividers, origin, drive, float(np.mean(widths)))
        out.append(Approach(stop, drive, lanes, outbound,
                            -drive if outbound else None))  # fmt: skip
    return out


def _outbound_lanes(dividers: list, origin: np.ndarray, drive: np.ndarray, width: float) -> list:
    """The lanes left of an approach that run away from the junction (module docstring)."""
    left = np.array([-drive[1], drive[0]])
    cand = []  # (offset to the left of the approach's left bound, handle, reversed?, yellow?)
    for handle, q, yellow in dividers:
        for rev, end, d in _ends(q):
            # ``d`` arrives at ``end``; an outbound divider leaves the junction from it
            s = float(np.dot(end - origin, drive))
            lat = float(np.dot(end - origin, left))
            if (OUTBOUND_WINDOW_M[0] <= s <= OUTBOUND_WINDOW_M[1] and lat >= -0.5
                    and float(np.dot(d, drive)) > PARALLEL_COS):
                cand.append((lat, handle, not rev, yellow))
                break
    cand.sort(key=lambda x: x[0])
    lanes: list = []
    lo, hi = width * (1 - SAME_ROAD_WIDTH), width * (1 + SAME_ROAD_WIDTH)
    prev = None
    for c in cand:
        if prev is not None and c[0] - prev[0] < DOUBLE_LINE_M:
            prev = c  # the far line of a double line bounds the outbound side
            continue
        if prev is not None:
            gap = c[0] - prev[0]
            if prev[3] and c[3] and not lanes:
                pass  # between two yellow lines: a painted median, no lane
            elif lo <= gap <= hi:
                # driving away from the junction, the centre side is on the left
                lanes.append(((prev[1], prev[2]), (c[1], c[2])))
            elif lanes or gap > LANE_WIDTH_M[1]:
                break  # the carriageway ends (a median before it is skipped)
        prev = c
    return lanes


def _movement(d_in: np.ndarray, d_out: np.ndarray) -> tuple[str, float] | None:
    ang = float(np.degrees(np.arctan2(_cross(d_in, d_out), float(np.dot(d_in, d_out)))))
    if abs(ang) > UTURN_DEG:
        return None
    return ("straight" if abs(ang) <= THROUGH_DEG else "left" if ang > 0 else "right"), ang


def lane_connections(approaches: list[Approach]) -> list[tuple[int, int, int, int, str]]:
    """Which inbound lane continues into which outbound lane (module docstring, "Junction").

    Returns:
      ``(approach, inbound lane, target approach, outbound lane, movement)`` tuples, lanes
      indexed from the left of their driving direction.
    """
    out = []
    for i, ap in enumerate(approaches):
        moves = []
        for j, other in enumerate(approaches):
            if j == i or not other.outbound:
                continue
            mv = _movement(ap.drive, other.outbound_dir)
            if mv is not None:
                moves.append((-mv[1], j, mv[0]))  # the leftmost movement first
        moves.sort()
        n, k = len(ap.inbound), len(moves)
        if not k:
            continue
        groups: dict[int, list[int]] = {m: [] for m in range(k)}
        for lane in range(n):
            first, last = (lane * k) // n, -(-(lane + 1) * k // n) - 1
            for m in range(first, last + 1):
                groups[m].append(lane)
        for m, (_, j, kind) in enumerate(moves):
            lanes_in, n_out = groups[m], len(approaches[j].outbound)
            for g, lane in enumerate(lanes_in):
                if kind == "right":  # right turns keep to the right
                    g_r = len(lanes_in) - 1 - g
                    target = n_out - 1 - min(g_r, n_out - 1)
                else:
                    target = min(g, n_out - 1)
                out.append((i, lane, j, target, kind))
    return out


def _add_lanelets(m, dividers: list, stops: list, new_id) -> None:
    """Adds the approach, outbound and junction lanelets and the stop rule to ``m``."""
    from lanelet2.core import (
        AllWayStop,
        AttributeMap,
        Lanelet,
        LaneletWithStopLine,
    )

    approaches = approach_lanes(dividers, stops)
    base = {"type": "lanelet", "subtype": "road", "location": "urban", "one_way": "yes",
            "participant:vehicle": "yes"}  # fmt: skip

    def bound(b):
        return b[0].invert() if b[1] else b[0]

    def lanelet(left, right, why: str, **extra) -> Any:
        attrs = {**base, **extra, "irujax:derived": why}
        return Lanelet(new_id(), left, right, AttributeMap(attrs))

    inbound = [[lanelet(bound(lb), bound(rb), "between neighbouring dividers that end at a "
                        "stop line") for lb, rb in ap.inbound] for ap in approaches]  # fmt: skip
    outbound = [[lanelet(bound(lb), bound(rb), "between neighbouring dividers left of an "
                         "approach, leaving the junction") for lb, rb in ap.outbound]
                for ap in approaches]  # fmt: skip
    connectors = []
    for i, lane, j, target, kind in lane_connections(approaches):
        src, dst = inbound[i][lane], outbound[j][target]
        left, right = _connector_bounds(src, dst, new_id)
        connectors.append(lanelet(left, right, "connects an approach lane to an outbound "
                                  "lane through the junction", turn_direction=kind))  # fmt: skip
    with_stop = [(lt, ap.stop) for ap, lts in zip(approaches, inbound, strict=True) for lt in lts]
    if with_stop:
        attrs = {"type": "regulatory_element", "subtype": "all_way_stop",
                 "irujax:derived": "no signal or priority is mapped: every approach lane "
                 "yields at its stop line (ref_line)"}  # fmt: skip
        rule = AllWayStop(new_id(), AttributeMap(attrs),
                          [LaneletWithStopLine(lt, st) for lt, st in with_stop])  # fmt: skip
        for lt, _ in with_stop:
            lt.addRegulatoryElement(rule)
    for lt in [lt for lts in inbound + outbound for lt in lts] + connectors:
        m.add(lt)


def _xy_dir(ls, end: bool) -> tuple[np.ndarray, np.ndarray]:
    """A line string's last (``end``) or first point and its unit direction there (east/north),
    pointing along the line string."""
    n = len(ls)
    p, q = (ls[n - 1], ls[n - 2]) if end else (ls[0], ls[1])
    a, b = np.array([p.x, p.y]), np.array([q.x, q.y])
    d = _unit(a - b if end else b - a)
    return a, (d if d is not None else np.zeros(2))


def _cross_section(left, right, end: bool):
    """Where a lane's two bounds meet one line across the lane (module docstring, "Junction").

    ``end``: the lane's end (its bounds run on along their own directions to the section
    through the end that lies furthest on); else its start (the bounds are run back to the
    section through the start that lies furthest back). Returns ``(left point, right point,
    lane direction)``; the two points lie on a line perpendicular to the direction.
    """
    (a_l, e_l), (a_r, e_r) = _xy_dir(left, end), _xy_dir(right, end)
    d = _unit(e_l + e_r)
    if d is None or min(float(e_l @ d), float(e_r @ d)) < PARALLEL_COS:
        d = _unit(e_l) if _unit(e_l) is not None else np.array([1.0, 0.0])
        e_l = e_r = d  # bounds not near-parallel: extend both along one direction
    s_l, s_r = float(a_l @ d), float(a_r @ d)
    s = max(s_l, s_r) if end else min(s_l, s_r)
    p_l = a_l + e_l * ((s - s_l) / float(e_l @ d))
    p_r = a_r + e_r * ((s - s_r) / float(e_r @ d))
    return p_l, p_r, d


def _connector_bounds(src, dst, new_id):
    """The two ``type=virtual`` bounds of the junction lanelet from lanelet ``src`` into
    ``dst``: each starts at ``src``'s bound end point and ends at ``dst``'s bound start point
    (the bounds' own points, so Lanelet2 sees the three lanelets as successors). Between the
    two lanes' cross-sections (``_cross_section``) both bounds are one centre curve offset by
    half the lane width to either side, so they cannot cross while the curve's radius exceeds
    half the width; before and after it each bound runs straight along its own lane line."""
    from lanelet2.core import AttributeMap, LineString3d, Point3d

    p_l, p_r, d_in = _cross_section(src.leftBound, src.rightBound, end=True)
    q_l, q_r, d_out = _cross_section(dst.leftBound, dst.rightBound, end=False)
    m0, m1 = 0.5 * (p_l + p_r), 0.5 * (q_l + q_r)
    w0, w1 = float(np.hypot(*(p_l - p_r))), float(np.hypot(*(q_l - q_r)))
    chord = float(np.hypot(*(m1 - m0)))
    turn = abs(float(np.arctan2(_cross(d_in, d_out), float(d_in @ d_out))))
    # tangent length that makes the Hermite curve a circular arc for a symmetric turn
    # (chord for a straight line)
    reach = chord * (2 * np.tan(turn / 4) / np.sin(turn / 2) if turn > 1e-6 else 1.0)
    s = np.linspace(0.0, 1.0, CONNECTOR_POINTS)[1:-1, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    c = h00 * m0 + h10 * reach * d_in + h01 * m1 + h11 * reach * d_out
    dc = ((6 * s**2 - 6 * s) * m0 + (3 * s**2 - 4 * s + 1) * reach * d_in
          + (-6 * s**2 + 6 * s) * m1 + (3 * s**2 - 2 * s) * reach * d_out)  # fmt: skip
    normal = np.c_[-dc[:, 1], dc[:, 0]] / np.hypot(dc[:, 0], dc[:, 1])[:, None]
    half = 0.5 * ((1 - s) * w0 + s * w1)
    bounds = []
    for first, last, p, q, side in ((src.leftBound, dst.leftBound, p_l, q_l, 1.0),
                                    (src.rightBound, dst.rightBound, p_r, q_r, -1.0)):
        a, b = first[len(first) - 1], last[0]
        xy = [p, *(c + side * half * normal), q]
        if np.hypot(a.x - p[0], a.y - p[1]) < 1e-6:
            xy = xy[1:]
        if np.hypot(b.x - q[0], b.y - q[1]) < 1e-6:
            xy = xy[:-1]
        # heights: along the bound's length, from the first point's to the last one's
        full = np.array([[a.x, a.y], *xy, [b.x, b.y]])
        cum = np.r_[0.0, np.cumsum(np.hypot(*np.diff(full, axis=0).T))]
        z = a.z + (b.z - a.z) * cum / max(cum[-1], 1e-9)
        pts = [a, *(Point3d(new_id(), float(x), float(y), float(h))
                    for (x, y), h in zip(xy, z[1:-1], strict=True)), b]  # fmt: skip
        bounds.append(LineString3d(new_id(), pts, AttributeMap({"type": "virtual"})))
    return bounds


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
