"""Road structure that separates markings from what merely looks like them.

A segmentation network labels what is bright and thin as a divider and what is bright and wide
as a crossing, wherever it is: kerbs, sidewalk slabs and corner arcs included. Markings obey
rules that those do not, and the map's own elements establish them. ``irujax.vectorize`` applies
these checks (``StructureParams``) to the elements it builds, and counts every rejection in
the map's ``meta["dropped"]``:

- **Zebra periodicity** (crossings): the bars of a zebra repeat every 0.8-1.6 m across the
  crossing. Along a direction ``n``, the fraction of the observed cells (those with a LiDAR
  return) that are labelled crossing is a function of ``t = p . n``, binned at
  ``period_bin``. Of ``zebra_directions`` directions in [0, 180) degrees the one whose profile
  varies most is the bars' normal (across the bars the profile alternates between full and
  empty bins; along any other direction the bars smear into each other); the zebra's
  *strength* is the share of that profile's power (its mean removed) held by a fundamental
  period in ``zebra_period`` and its first two harmonics (a bar pattern is a square wave). A labelled region at least ``zebra_min_extent`` across whose strength is below
  ``zebra_min_strength`` is rejected (``no_zebra_period``). The fraction, not the count of
  labelled cells, is what is tested: a LiDAR's rings make the *observed* cells periodic along
  the range, and the fraction divides that out. Without observation rasters (points labelled
  without a grid) the labelled points' own density is used.
- **One crossing, one polygon**: parts of one zebra cut apart by a queued vehicle are merged
  when their bars are parallel (within ``crossing_merge_angle_deg``), each part's centre lies
  within ``crossing_merge_lateral`` of the other's band axis (``band_axis``: the long axis
  of its points, or its bars' normal for a short part), and they are at most
  ``crossing_merge_gap`` apart. The merged crossing's polygon is
  the convex hull of the parts' outlines.
- **Road directions** (dividers): the directions the roads of the intersection run in are
  those of the crossings' bars (zebra bars run along the road), the normals of the stop lines
  and the dividers at least ``direction_min_length`` long. A divider shorter than
  ``off_direction_max_length`` whose direction is more than ``direction_tolerance_deg`` from
  every one of them is rejected (``off_road_direction``): the arcs of kerbs at the corners and
  fragments of text run across the roads. Nothing is rejected when the map establishes no
  direction.
- **Kerbs** (dividers): a kerb is a step in the ground, a marking is not. The ground's height
  (``irujax.stages.ring_contrast.ground_residual``) is sampled ``kerb_probe_offset`` to either side
  along the divider; where both sides were observed and the median step exceeds ``kerb_step``
  the divider is rejected (``kerb``).
- **Stop lines beside a crossing, from the paint** (``stop_from_paint``): a stop line is a
  solid bar of paint across the lanes of an approach, perpendicular to the lanes (so to the
  bars of the zebra beside it, which run along the road), a little before the crossing. A
  network that did not transfer often labels the crossing and misses the stop line, whose
  paint the LiDAR still sees. Beside each kept crossing the paint cells ``stop_clearance``
  cells away from every labelled cell an element accounts for (``Observation.labelled``
  within ``label_reach`` of a kept element; a label no element was made of explains no
  paint) are searched for such a line: directions within ``stop_angle_deg`` of the bars'
  normal, cells ``stop_min_offset``-``stop_search_distance`` from the crossing's outline
  (from its nearest point, so a lobe of the outline does not move the band) beyond either
  long side, within its extent along the line. A
  line is a dense band ``2 stop_half_width`` wide of those cells; its run is the longest
  stretch of the band's paint, labelled or not (a stretch the network labelled is no gap),
  with no gap over ``stop_max_gap``, at least ``stop_min_length`` long and holding
  ``stop_min_cells`` of the searched cells, and *solid*: at least ``stop_min_fill`` of the ``period_bin``-long
  stretches of the run that the LiDAR observed hold paint (a dashed line fills about half),
  with asphalt beside it: at most ``stop_max_flank`` of the observed cells 0.1-0.4 m beyond
  its band on either side are paint (a bright sidewalk or a wide patch of paint is no line).
  The best line on each side becomes a stop line (``attributes["from_paint"]``, confidence
  ``stop_confidence`` times its fill) unless a stop line lies within
  ``stop_duplicate_distance`` of it. Without a paint raster (a camera-only map) nothing is
  added.
- **Dividers behind a stop line, from the paint** (``divider_from_paint``): the lane dividers
  of an approach end at its stop line, perpendicular to it. Where their paint is not labelled
  (a divider's paint joined to the stop line's makes one L-shaped region, which the cell
  completion of ``irujax.stages.paint`` cannot call a thin line), the same search runs behind
  each stop line that has a kept crossing within ``stop_search_distance`` plus
  ``divider_start_within`` on its other side: directions within ``stop_angle_deg`` of the
  stop line's normal, away from the crossing; offsets along the stop line within its ends
  plus ``divider_start_within``; distances up to ``divider_search_length`` behind it. Every
  band peak (``stop_half_width``, ``stop_min_cells``) whose nearest run (``stop_max_gap``)
  starts within ``divider_start_within`` of the stop line and is at least
  ``divider_run_length`` long, with asphalt beside it (``stop_max_flank``), is a divider,
  strongest first, none within
  ``divider_separation`` of another or of a divider the map has. They then pass the divider
  checks below like any other.
- **Dividers meet their stop line**: a lane divider ends at the stop line of its approach. A
  divider end within ``stop_extend_distance`` of a stop line, heading towards it (its end
  tangent within ``direction_tolerance_deg`` of the stop line's normal) and reaching it within
  the stop line's extent, is extended to it (``attributes["extended_to_stop_line"]``, metres).

>>> import numpy as np
>>> t = np.arange(0.0, 6.0, 0.1)
>>> bars = np.stack([t[np.mod(t, 1.0) < 0.45], np.zeros(int(np.sum(np.mod(t, 1.0) < 0.45)))], 1)
>>> pts = np.concatenate([bars + [0.0, y] for y in np.arange(0.0, 3.0, 0.1)])
>>> strength, normal = zebra_strength(pts, StructureParams())
>>> bool(strength > 0.3), np.round(np.abs(normal), 3).tolist()
(True, [1.0, 0.0])
"""

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import shapely

from irujax.vectorize import lines
from irujax.types import GridSpec, MapClass


@dataclasses.dataclass(frozen=True)
class StructureParams:
    """Thresholds of the road-structure checks (module docstring).

    Attributes:
      enabled: False skips every check (the paper's plain vectorization).
      zebra_period: (shortest, longest) bar period of a zebra, metres.
      zebra_min_strength: smallest spectral share of a zebra period; crossings below it are
        rejected.
      zebra_min_extent: regions narrower than this along their best direction are not tested,
        metres (too few periods to tell).
      zebra_directions: directions tried over [0, 180) degrees.
      period_bin: bin of the periodicity profile, metres.
      crossing_merge_gap: parts of a crossing at most this far apart are merged, metres.
      crossing_merge_angle_deg: their bars must be parallel within this, degrees.
      crossing_merge_lateral: each part's centre within this of the other's band axis, metres.
      direction_tolerance_deg: a divider within this of a road direction runs along it.
      direction_min_length: dividers this long establish a road direction themselves, metres.
      off_direction_max_length: dividers at least this long are never rejected for their
        direction, metres.
      kerb_step: a ground step larger than this across a divider makes it a kerb, metres.
      kerb_probe_offset: how far to either side the ground is sampled, metres.
      stop_extend_distance: longest extension of a divider to its stop line, metres.
      stop_from_paint: stop lines missed by the networks are found in the paint beside the
        crossings (module docstring; needs ``Observation.paint``).
      stop_clearance: paint within this many cells (4-neighbourhood) of a labelled cell that
        an element accounts for is not searched.
      label_reach: a labelled cell within this of an element (inside or around a crossing's
        polygon, around a line) is that element's, metres; other labelled cells count as
        unlabelled paint.
      stop_angle_deg: the directions searched, within this of the crossing's bars' normal.
      stop_min_offset / stop_search_distance: the band searched beyond each long side of
        the crossing's outline, metres.
      stop_half_width: half the width of the band of cells a line is made of, metres.
      stop_min_length / stop_max_gap / stop_min_cells: the run of a line (metres, metres,
        cells).
      stop_min_fill: the observed share of the run that holds paint (solid, not dashed).
      stop_confidence: confidence of a stop line found in the paint, times its fill.
      stop_duplicate_distance: no stop line is added this close to another, metres.
      stop_max_flank: a line found in the paint has asphalt beside it: at most this share of
        the observed cells 0.1-0.4 m beyond its band, on both sides along its run, is paint.
      divider_from_paint: dividers missed by the networks are found in the paint behind the
        stop lines that have a crossing beside them (module docstring; needs the paint).
      divider_search_length: how far behind a stop line the paint is searched, metres.
      divider_start_within: a divider found there starts at most this far from the stop
        line, and within this beyond its ends, metres.
      divider_run_length: the shortest such divider (its first run), metres.
      divider_separation: none starts within this of another divider, metres.
    """

    enabled: bool = True
    zebra_period: tuple[float, float] = (0.7, 2.0)
    zebra_min_strength: float = 0.12
    zebra_min_extent: float = 3.0
    zebra_directions: int = 36
    period_bin: float = 0.1
    crossing_merge_gap: float = 10.0
    crossing_merge_angle_deg: float = 10.0
    crossing_merge_lateral: float = 1.5
    direction_tolerance_deg: float = 15.0
    direction_min_length: float = 12.0
    off_direction_max_length: float = 20.0
    kerb_step: float = 0.05
    kerb_probe_offset: float = 0.2
    stop_extend_distance: float = 6.0
    stop_from_paint: bool = True
    stop_clearance: int = 3
    label_reach: float = 0.5
    stop_angle_deg: float = 10.0
    stop_min_offset: float = 0.3
    stop_search_distance: float = 4.0
    stop_half_width: float = 0.2
    stop_min_length: float = 2.5
    stop_max_gap: float = 1.0
    stop_min_cells: int = 10
    stop_min_fill: float = 0.7
    stop_confidence: float = 0.5
    stop_duplicate_distance: float = 1.5
    stop_max_flank: float = 0.25
    divider_from_paint: bool = True
    divider_search_length: float = 20.0
    divider_start_within: float = 1.5
    divider_run_length: float = 3.0
    divider_separation: float = 1.0

    def __post_init__(self):
        lo, hi = self.zebra_period
        if not 0 < lo < hi:
            raise ValueError(f"structure.zebra_period must be 0 < lo < hi, got {self.zebra_period}")
        if not 0 <= self.zebra_min_strength <= 1:
            raise ValueError("structure.zebra_min_strength must be in [0, 1]")
        if self.zebra_directions < 1:
            raise ValueError("structure.zebra_directions must be >= 1")
        if self.stop_clearance < 0 or self.stop_min_cells < 1:
            raise ValueError("structure.stop_clearance must be >= 0, stop_min_cells >= 1")
        if not (0 <= self.stop_min_fill <= 1 and 0 <= self.stop_confidence <= 1
                and 0 <= self.stop_max_flank <= 1):  # fmt: skip
            raise ValueError("structure.stop_min_fill, stop_confidence and stop_max_flank "
                             "must be in [0, 1]")  # fmt: skip
        if not 0 <= self.stop_min_offset < self.stop_search_distance:
            raise ValueError("structure.stop_min_offset must be in [0, stop_search_distance)")
        for name in ("period_bin", "kerb_probe_offset", "stop_half_width", "label_reach"):
            if not getattr(self, name) > 0:
                raise ValueError(f"structure.{name} must be > 0")
        for name in ("zebra_min_extent", "crossing_merge_gap", "crossing_merge_angle_deg",
                     "crossing_merge_lateral", "direction_tolerance_deg",
                     "direction_min_length", "off_direction_max_length", "kerb_step",
                     "stop_extend_distance", "stop_angle_deg", "stop_min_length",
                     "stop_max_gap", "stop_duplicate_distance", "divider_search_length",
                     "divider_start_within", "divider_run_length",
                     "divider_separation"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"structure.{name} must be a finite number >= 0, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Observation:
    """What the sensors observed on the BEV grid, for the checks that need it.

    Attributes:
      grid: the grid.
      observed: (nx, ny) bool, cells with at least one ground return.
      height: (nx, ny) float, ground height above the fitted plane, metres (0 where empty).
      paint: (nx, ny) bool, cells the LiDAR sees as paint (``irujax.fusion.CellLabels.paint``),
        or None where the map may not use it (no stop line is then found in the paint).
      labelled: (nx, ny) bool, cells some class was selected on (needed with ``paint``).
    """

    grid: GridSpec
    observed: np.ndarray
    height: np.ndarray
    paint: np.ndarray | None = None
    labelled: np.ndarray | None = None

    def __post_init__(self):
        shape = np.shape(self.observed)
        for name in ("height", "paint", "labelled"):
            a = getattr(self, name)
            if a is not None and np.shape(a) != shape:
                raise ValueError(f"Observation.{name}: shape {np.shape(a)}, observed {shape}")
        if (self.paint is None) != (self.labelled is None):
            raise ValueError("Observation.paint and Observation.labelled go together")

    def centres(self, mask: np.ndarray) -> np.ndarray:
        """(M, 2) centres of the cells of ``mask``, row-major."""
        g = self.grid
        ii, jj = np.nonzero(mask)
        return np.c_[g.x_min + (ii + 0.5) * g.cell, g.y_min + (jj + 0.5) * g.cell]

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell indices of points and whether they are on the grid."""
        g = self.grid
        i = np.floor((xy[:, 0] - g.x_min) / g.cell).astype(np.int64)
        j = np.floor((xy[:, 1] - g.y_min) / g.cell).astype(np.int64)
        inside = (i >= 0) & (i < g.nx) & (j >= 0) & (j < g.ny)
        return np.where(inside, i * g.ny + j, 0), inside

    def observed_centres(self, region: shapely.Geometry) -> np.ndarray:
        """(M, 2) centres of the observed cells inside ``region``."""
        g = self.grid
        x0, y0, x1, y1 = region.bounds
        i0 = max(0, int(math.floor((x0 - g.x_min) / g.cell)))
        i1 = min(g.nx, int(math.ceil((x1 - g.x_min) / g.cell)) + 1)
        j0 = max(0, int(math.floor((y0 - g.y_min) / g.cell)))
        j1 = min(g.ny, int(math.ceil((y1 - g.y_min) / g.cell)) + 1)
        if i0 >= i1 or j0 >= j1:
            return np.zeros((0, 2))
        ii, jj = np.nonzero(self.observed[i0:i1, j0:j1])
        xy = np.c_[g.x_min + (ii + i0 + 0.5) * g.cell, g.y_min + (jj + j0 + 0.5) * g.cell]
        return xy[shapely.contains_xy(region, xy[:, 0], xy[:, 1])]


# --------------------------------------------------------------------------------------------
# Crossings
# --------------------------------------------------------------------------------------------


def _unit(theta: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def _profile(t: np.ndarray, t0: float, m: int, b: float) -> np.ndarray:
    return np.bincount(np.floor((t - t0) / b).astype(np.int64), minlength=m)[:m].astype(float)


def _spectral_share(prof: np.ndarray, lo: float, hi: float, b: float) -> float:
    """Largest share of a profile's power (mean removed) that a fundamental period in
    [lo, hi] and its first ``_HARMONICS - 1`` harmonics hold."""
    prof = prof - prof.mean()
    power = np.abs(np.fft.rfft(prof)) ** 2
    total = power[1:].sum()
    if total <= 1e-12:
        return 0.0
    k = np.arange(len(power))
    period = np.where(k > 0, len(prof) * b / np.maximum(k, 1), np.inf)
    best = 0.0
    for f in np.flatnonzero((period >= lo) & (period <= hi)):
        h = f * np.arange(1, _HARMONICS + 1)
        best = max(best, float(power[h[h < len(power)]].sum()))
    return best / float(total)


_HARMONICS = 3


def zebra_strength(points: np.ndarray, params: StructureParams,
                   observed: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """The zebra strength of labelled points and the direction it was measured along (the
    unit normal of the bars).

    The profile along a direction is the labelled points' count per ``period_bin`` or, with
    ``observed`` (centres of the observed cells of the region), the labelled fraction of the
    observed cells. The direction is the one of ``zebra_directions`` whose profile varies
    most (coefficient of variation): across the bars a zebra alternates between full and
    empty bins, along any other direction the bars smear into each other. The strength is
    the periodic share (``_spectral_share``) of the profile along it.
    """
    p = np.asarray(points, np.float64)
    lo, hi = params.zebra_period
    b = params.period_bin
    best_cv, best = -1.0, (0.0, np.array([1.0, 0.0]))
    if len(p) < 3:
        return best[0], best[1]
    use_obs = observed is not None and len(observed) >= len(p)
    for n in _unit(np.arange(params.zebra_directions) * (math.pi / params.zebra_directions)):
        t = p @ n
        if use_obs:
            to = observed @ n
            t0 = min(t.min(), to.min())
            m = int(math.floor((max(t.max(), to.max()) - t0) / b)) + 1
            obs = _profile(to, t0, m, b)
            seen = obs > 0
            if m < 4 or seen.sum() < 4:
                continue
            frac = np.minimum(_profile(t, t0, m, b) / np.maximum(obs, 1.0), 1.0)
            prof = np.where(seen, frac, frac[seen].mean())
        else:
            m = int(math.floor(np.ptp(t) / b)) + 1
            if m < 4:
                continue
            prof = _profile(t, t.min(), m, b)
        mean = prof.mean()
        cv = float(prof.std() / mean) if mean > 0 else 0.0
        if cv > best_cv:
            best_cv, best = cv, (_spectral_share(prof, lo, hi, b), n)
    return best[0], best[1]


def crossing_is_zebra(points: np.ndarray, params: StructureParams,
                      obs: Observation | None) -> tuple[bool, float, np.ndarray]:
    """Whether a crossing's labelled points show a zebra's period (or are too small to tell),
    its strength and its bars' normal."""
    p = np.asarray(points, np.float64)
    observed = None
    if obs is not None and len(p) >= 3:
        region = shapely.convex_hull(shapely.multipoints(p))
        observed = obs.observed_centres(shapely.buffer(region, 0.5 * obs.grid.cell))
    strength, normal = zebra_strength(p, params, observed)
    extent = float(np.ptp(p @ normal)) if len(p) else 0.0
    return (extent < params.zebra_min_extent or strength >= params.zebra_min_strength,
            strength, normal)


def _bar_direction(normal: np.ndarray) -> np.ndarray:
    return np.array([-normal[1], normal[0]])


def band_axis(points: np.ndarray, normal: np.ndarray, min_elongation: float = 1.5) -> np.ndarray:
    """The direction a crossing part's band runs in: its points' principal axis when they are
    elongated (a skewed zebra's bars are not perpendicular to its band), else its bars' normal
    (a few bars of a cut-off part)."""
    p = np.asarray(points, np.float64)
    if len(p) >= 3:
        _, s, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
        if s[1] > 1e-9 and s[0] / s[1] >= min_elongation:
            return vt[0]
    return np.asarray(normal, np.float64)


def merge_crossing_parts(parts: list[dict[str, Any]], params: StructureParams) -> list[list[int]]:
    """Groups crossing parts that are one zebra (module docstring).

    Args:
      parts: dicts with ``points`` ((N, 2) labelled points), ``normal`` (unit normal of the
        bars) and ``polygon`` (its outline, a shapely Polygon).

    Returns:
      Lists of part indices, one per crossing, in order of their first part.
    """
    m = len(parts)
    parent = list(range(m))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    cos_max = math.cos(math.radians(params.crossing_merge_angle_deg))
    centre = [np.asarray(p["points"], np.float64).mean(axis=0) for p in parts]
    axis = [band_axis(p["points"], p["normal"]) for p in parts]
    for i in range(m):
        for j in range(i + 1, m):
            ni, nj = parts[i]["normal"], parts[j]["normal"]
            if abs(float(ni @ nj)) < cos_max:
                continue
            if shapely.distance(parts[i]["polygon"], parts[j]["polygon"]) > params.crossing_merge_gap:
                continue
            # the other part's centre must lie on each part's band axis
            d = centre[j] - centre[i]
            lat_i = abs(float(d @ _bar_direction(axis[i])))
            lat_j = abs(float(d @ _bar_direction(axis[j])))
            if max(lat_i, lat_j) > params.crossing_merge_lateral:
                continue
            parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(m):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


# --------------------------------------------------------------------------------------------
# Dividers
# --------------------------------------------------------------------------------------------


def _axis_angle(direction: np.ndarray) -> float:
    """Undirected angle of a direction, in [0, pi)."""
    return math.atan2(float(direction[1]), float(direction[0])) % math.pi


def _angle_between(a: float, b: float) -> float:
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


def road_directions(elements: list[dict[str, Any]], params: StructureParams) -> list[float]:
    """Undirected road directions (radians in [0, pi)) the map's own elements establish."""
    out = []
    for e in elements:
        cls = e["cls"]
        if cls == MapClass.PED_CROSSING and "bar_normal" in e:
            out.append(_axis_angle(_bar_direction(np.asarray(e["bar_normal"]))))
        elif cls == MapClass.STOP_LINE:
            v = np.asarray(e["points"])
            d = v[-1] - v[0]
            out.append(_axis_angle(np.array([-d[1], d[0]])))
        elif cls == MapClass.LANE_DIVIDER and lines.polyline_length(e["points"]) >= \
                params.direction_min_length:
            v = np.asarray(e["points"])
            out.append(_axis_angle(v[-1] - v[0]))
    return out


def runs_along(points: np.ndarray, directions: list[float], params: StructureParams) -> bool:
    """Whether a polyline's chord runs along one of ``directions`` (True when there are none)."""
    if not directions:
        return True
    v = np.asarray(points, np.float64)
    a = _axis_angle(v[-1] - v[0])
    tol = math.radians(params.direction_tolerance_deg)
    return any(_angle_between(a, d) <= tol for d in directions)


def kerb_step(points: np.ndarray, obs: Observation, params: StructureParams) -> float | None:
    """Median ground step across a polyline, metres (None where its sides were not both
    observed at three or more samples)."""
    v = np.asarray(points, np.float64)
    length = lines.polyline_length(v)
    if length <= 0:
        return None
    line = shapely.LineString(v)
    s = np.arange(0.0, length + 1e-9, obs.grid.cell)
    centre = shapely.get_coordinates(shapely.line_interpolate_point(line, s))
    ahead = shapely.get_coordinates(shapely.line_interpolate_point(line, np.minimum(s + 0.2,
                                                                                     length)))
    behind = shapely.get_coordinates(shapely.line_interpolate_point(line, np.maximum(s - 0.2, 0)))
    tangent = ahead - behind
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.c_[-tangent[:, 1], tangent[:, 0]] / np.maximum(norm, 1e-12)
    h = obs.height.reshape(-1)
    seen = obs.observed.reshape(-1)
    steps = []
    left_c, left_ok = obs.cells(centre + params.kerb_probe_offset * normal)
    right_c, right_ok = obs.cells(centre - params.kerb_probe_offset * normal)
    ok = left_ok & right_ok & seen[left_c] & seen[right_c]
    if ok.sum() < 3:
        return None
    steps = h[left_c[ok]] - h[right_c[ok]]
    return float(abs(np.median(steps)))


def extend_to_stop_lines(divider: np.ndarray, stop_lines: list[np.ndarray],
                         params: StructureParams) -> tuple[np.ndarray, float]:
    """A divider extended at one end to the stop line it heads for (module docstring), and
    the extension's length (0 when none)."""
    v = np.asarray(divider, np.float64)
    if len(v) < 2 or not stop_lines or params.stop_extend_distance <= 0:
        return v, 0.0
    tol = math.cos(math.radians(params.direction_tolerance_deg))
    best = None
    for end in (0, 1):
        tip = v[0] if end == 0 else v[-1]
        ta, tb = lines.end_tangents(v, tangent_length=2.0)
        u = ta if end == 0 else tb  # outward
        for sl in stop_lines:
            a, b = np.asarray(sl[0], np.float64), np.asarray(sl[-1], np.float64)
            d = b - a
            n = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-12)
            if abs(float(u @ n)) < tol:
                continue
            # ray tip + s u meets the stop line's segment at s in (0, stop_extend_distance]
            den = float(u[0] * d[1] - u[1] * d[0])
            if abs(den) < 1e-9:
                continue
            w = a - tip
            s = float(w[0] * d[1] - w[1] * d[0]) / den
            r = float(w[0] * u[1] - w[1] * u[0]) / den
            if not (0.0 < s <= params.stop_extend_distance and 0.0 <= r <= 1.0):
                continue
            if best is None or s < best[0]:
                best = (s, end, tip + s * u)
    if best is None:
        return v, 0.0
    s, end, hit = best
    return (np.vstack([hit, v]) if end == 0 else np.vstack([v, hit])), s


# --------------------------------------------------------------------------------------------
# Stop lines
# --------------------------------------------------------------------------------------------


def _rotated(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _band_peaks(s: np.ndarray, params: StructureParams) -> list[float]:
    """Offsets of the lines in a set of paint cells' offsets ``s`` across a direction: the
    local maxima, with at least ``stop_min_cells`` cells, of the cells per window of
    ``2 stop_half_width`` (an odd number of ``period_bin`` bins, so centred), each refined to
    the mean offset of the cells within ``stop_half_width`` of it."""
    b = params.period_bin
    lo = float(s.min()) - b
    hist = np.bincount(np.floor((s - lo) / b).astype(np.int64))
    w = max(1, 2 * int(round(params.stop_half_width / b)) - 1)
    window = np.convolve(hist, np.ones(w), "same")
    peaks = np.flatnonzero((window >= params.stop_min_cells) & (window >= np.roll(window, 1))
                           & (window >= np.roll(window, -1)))  # fmt: skip
    out = []
    for p in peaks:
        c = lo + (p + 0.5) * b
        out.append(float(np.mean(s[np.abs(s - c) < params.stop_half_width])))
    return out


def _longest_run(t: np.ndarray, max_gap: float) -> np.ndarray:
    """The longest stretch (by extent) of sorted ``t`` with no gap over ``max_gap``."""
    runs = np.split(t, np.flatnonzero(np.diff(t) > max_gap) + 1)
    return max(runs, key=lambda r: r[-1] - r[0])


def stop_line_beside(outline: np.ndarray, bar_normal: np.ndarray, paint_xy: np.ndarray,
                     observed_xy: np.ndarray, params: StructureParams,
                     accept: Callable[[np.ndarray], bool] | None = None,
                     all_paint_xy: np.ndarray | None = None,
                     ) -> list[dict[str, Any]]:  # fmt: skip
    """The best stop line in the paint on each long side of one crossing (module docstring).

    Args:
      outline: (K, 2) the crossing's outline.
      bar_normal: unit normal of its bars (the direction a stop line beside it runs in).
      paint_xy: (M, 2) centres of the paint cells that may form a stop line (away from the
        labels an element accounts for: ``_free_paint``).
      observed_xy: (P, 2) centres of the observed cells.
      accept: a further test of a candidate's (2, 2) end points (``flank_paint``).
      all_paint_xy: (Q, 2) centres of every paint cell (default ``paint_xy``). A line is found
        among ``paint_xy``; its run and fill are measured on all the paint of its band (the
        network may have labelled a stretch of it, and a labelled stretch is no gap), with
        ``stop_min_cells`` of its cells among ``paint_xy``.

    Returns:
      Up to two dicts with ``points`` ((2, 2) end points), ``fill``, ``cells`` and ``offset``
      (metres beyond the outline), the side with the most cells first.
    """
    V = np.asarray(outline, np.float64)
    F = np.asarray(paint_xy, np.float64).reshape(-1, 2)
    O = np.asarray(observed_xy, np.float64).reshape(-1, 2)
    A = F if all_paint_xy is None else np.asarray(all_paint_xy, np.float64).reshape(-1, 2)
    if len(V) < 3 or len(F) < params.stop_min_cells:
        return []
    # beyond the outline means from its nearest point, not from its extreme along the search
    # direction: a lobe of crossing labels grown onto one end of the stop line would otherwise
    # push the whole band out past the line
    crossing = shapely.Polygon(V).buffer(0)
    dist_f = shapely.distance(crossing, shapely.points(F))
    dist_a = shapely.distance(crossing, shapely.points(A))
    b = params.period_bin
    n0 = np.asarray(bar_normal, np.float64) / max(float(np.linalg.norm(bar_normal)), 1e-12)
    k_max = int(math.floor(params.stop_angle_deg))
    best: dict[int, dict[str, Any]] = {}
    for k in range(-k_max, k_max + 1):
        u = _rotated(n0, math.radians(k))  # along the line
        v = np.array([-u[1], u[0]])  # across it
        tv, sv = V @ u, V @ v
        tf, sf = F @ u, F @ v
        ta, sa = A @ u, A @ v
        to, so = O @ u, O @ v
        middle = 0.5 * float(sv.max() + sv.min())
        for side in (-1, 1):

            def region(s_, t_, d_):
                return ((d_ > params.stop_min_offset) & (d_ < params.stop_search_distance)
                        & ((s_ - middle) * side > 0) & (t_ > tv.min()) & (t_ < tv.max()))  # fmt: skip

            m, ma = region(sf, tf, dist_f), region(sa, ta, dist_a)
            if m.sum() < params.stop_min_cells:
                continue
            for s0 in _band_peaks(sf[m], params):
                on = ma & (np.abs(sa - s0) < params.stop_half_width)
                run = _longest_run(np.sort(ta[on]), params.stop_max_gap)
                length = float(run[-1] - run[0])
                free = m & (np.abs(sf - s0) < params.stop_half_width) & (tf >= run[0]) & (
                    tf <= run[-1])
                if length < params.stop_min_length or free.sum() < params.stop_min_cells:
                    continue
                band = (np.abs(so - s0) < params.stop_half_width) & (to >= run[0]) & (to <= run[-1])
                seen = np.unique(np.floor(to[band] / b))
                painted = np.unique(np.floor(run / b))
                fill = min(1.0, len(painted) / max(len(seen), 1))
                if fill < params.stop_min_fill:
                    continue
                if side in best and len(run) <= best[side]["cells"]:
                    continue
                ends = np.stack([s0 * v + run[0] * u, s0 * v + run[-1] * u])
                if accept is not None and not accept(ends):
                    continue
                best[side] = {"points": ends, "fill": fill, "cells": int(len(run)),
                              "offset": float(np.median(dist_a[on]))}  # fmt: skip
    return sorted(best.values(), key=lambda c: -c["cells"])


def flank_paint(ends: np.ndarray, obs: Observation, params: StructureParams) -> float:
    """The paint share of the observed cells beside a line found in the paint: sampled every
    ``period_bin`` along it, 0.1-0.4 m beyond its band (``stop_half_width``) on both sides
    (0 where none was observed)."""
    a, b = (np.asarray(p, np.float64) for p in ends)
    length = float(np.linalg.norm(b - a))
    if length <= 0:
        return 0.0
    u = (b - a) / length
    v = np.array([-u[1], u[0]])
    t = np.arange(0.0, length + 1e-9, params.period_bin)
    off = params.stop_half_width + np.arange(0.1, 0.4 + 1e-9, params.period_bin)
    off = np.concatenate([off, -off])
    xy = (a + t[:, None, None] * u + off[None, :, None] * v).reshape(-1, 2)
    flat, inside = obs.cells(xy)
    seen = inside & np.asarray(obs.observed).reshape(-1)[flat]
    if not seen.any():
        return 0.0
    return float(np.mean(np.asarray(obs.paint).reshape(-1)[flat[seen]]))


def _explained(obs: Observation, elements: list[dict[str, Any]], params: StructureParams,
               min_confidence: float) -> np.ndarray:
    """The labelled cells of ``obs`` that some element of ``elements`` at ``min_confidence``
    or more accounts for: inside a crossing's polygon or within ``label_reach`` of it or of a
    line. A label no element was made of (too few cells, a fragment the network put on a
    stop line's paint) explains no paint."""
    labelled = np.asarray(obs.labelled, bool)
    geoms = []
    for e in elements:
        if e["confidence"] < min_confidence:
            continue
        V = np.asarray(e["points"], np.float64)[:, :2]
        if e["cls"] == MapClass.PED_CROSSING and len(V) >= 3:
            geoms.append(shapely.Polygon(V).buffer(params.label_reach))
        elif len(V) >= 2:
            geoms.append(shapely.LineString(V).buffer(params.label_reach))
    out = np.zeros_like(labelled)
    if not geoms or not labelled.any():
        return out
    region = shapely.union_all(geoms)
    xy = obs.centres(labelled)
    ii, jj = np.nonzero(labelled)
    inside = shapely.contains_xy(region, xy[:, 0], xy[:, 1])
    out[ii[inside], jj[inside]] = True
    return out


def _free_paint(obs: Observation, params: StructureParams, elements: list[dict[str, Any]],
                min_confidence: float) -> np.ndarray:
    """Centres of the paint cells farther than ``stop_clearance`` cells (4-neighbourhood)
    from every labelled cell an element of ``elements`` accounts for (``_explained``)."""
    from scipy import ndimage

    labelled = _explained(obs, elements, params, min_confidence)
    if params.stop_clearance > 0 and labelled.any():
        labelled = ndimage.binary_dilation(labelled, iterations=params.stop_clearance)
    return obs.centres(np.asarray(obs.paint, bool) & ~labelled)


def stop_lines_from_paint(elements: list[dict[str, Any]], obs: Observation | None,
                          params: StructureParams, min_confidence: float = 0.0
                          ) -> list[dict[str, Any]]:  # fmt: skip
    """Stop lines found in the paint beside the kept crossings of ``elements`` (module
    docstring), as raw elements (``cls``, ``points``, ``confidence``, ``attributes``); none
    without ``obs.paint`` or with ``params.stop_from_paint`` off."""
    if obs is None or obs.paint is None or not (params.enabled and params.stop_from_paint):
        return []
    paint_xy = _free_paint(obs, params, elements, min_confidence)
    all_xy = obs.centres(np.asarray(obs.paint, bool))
    observed_xy = obs.centres(np.asarray(obs.observed, bool))
    taken = [shapely.LineString(np.asarray(e["points"])) for e in elements
             if e["cls"] == MapClass.STOP_LINE and len(e["points"]) >= 2
             and e["confidence"] >= min_confidence]  # fmt: skip
    reach = params.stop_search_distance + params.stop_half_width + obs.grid.cell
    out = []
    for e in elements:
        if (e["cls"] != MapClass.PED_CROSSING or "bar_normal" not in e
                or e["confidence"] < min_confidence):  # fmt: skip
            continue
        V = np.asarray(e["points"], np.float64)
        lo, hi = V.min(axis=0) - reach, V.max(axis=0) + reach

        def near(xy):
            return xy[np.all((xy >= lo) & (xy <= hi), axis=1)]

        for c in stop_line_beside(V, e["bar_normal"], near(paint_xy), near(observed_xy), params,
                                  accept=lambda ends: flank_paint(ends, obs, params)
                                  <= params.stop_max_flank,
                                  all_paint_xy=near(all_xy)):  # fmt: skip
            line = shapely.LineString(c["points"])
            if any(line.distance(t) < params.stop_duplicate_distance for t in taken):
                continue
            taken.append(line)
            length = float(line.length)
            pts = c["points"]
            if np.linalg.norm(pts[1]) < np.linalg.norm(pts[0]):
                pts = pts[::-1].copy()  # lines run from the end nearer the sensor
            out.append({
                "cls": MapClass.STOP_LINE, "points": pts,
                "confidence": float(params.stop_confidence * c["fill"]),
                "attributes": {"from_paint": True, "length": length, "fill": round(c["fill"], 4),
                               "num_points": c["cells"],
                               "offset_from_crossing": round(c["offset"], 3)},
            })  # fmt: skip
    return out


def dividers_behind(stop_line: np.ndarray, away: np.ndarray, paint_xy: np.ndarray,
                    params: StructureParams,
                    accept: Callable[[np.ndarray], bool] | None = None
                    ) -> list[dict[str, Any]]:  # fmt: skip
    """Dividers in the paint behind one stop line (module docstring), strongest first.

    Args:
      stop_line: (2, 2) its end points.
      away: a vector pointing away from its crossing (the side its lanes come from).
      paint_xy: (M, 2) centres of the paint cells that may form a divider.
      accept: a further test of a candidate's (2, 2) end points (``flank_paint``).

    Returns:
      Dicts with ``points`` ((2, 2): the end at the stop line first) and ``cells``.
    """
    a, b = (np.asarray(p, np.float64) for p in stop_line)
    F = np.asarray(paint_xy, np.float64).reshape(-1, 2)
    length = float(np.linalg.norm(b - a))
    if length <= 0 or len(F) < params.stop_min_cells:
        return []
    d = (b - a) / length
    n0 = np.array([-d[1], d[0]])
    if float(n0 @ away) < 0:
        n0 = -n0
    mid = 0.5 * (a + b)
    half = 0.5 * length + params.divider_start_within
    k_max = int(math.floor(params.stop_angle_deg))
    rel = F - mid
    behind = rel @ n0  # distance behind the stop line's own line, whatever the divider's angle
    cands = []
    for k in range(-k_max, k_max + 1):
        u = _rotated(n0, math.radians(k))  # along the divider, away from the stop line
        v = np.array([-u[1], u[0]])
        t, s = rel @ u, rel @ v
        m = (behind > -params.stop_half_width) & (t < params.divider_search_length) & (
            np.abs(s) <= half)
        if m.sum() < params.stop_min_cells:
            continue
        for s0 in _band_peaks(s[m], params):
            on = m & (np.abs(s - s0) < params.stop_half_width)
            tt = np.sort(t[on])
            runs = np.split(tt, np.flatnonzero(np.diff(tt) > params.stop_max_gap) + 1)
            first = runs[0]
            start_behind = float(np.min(behind[on][np.isin(t[on], first)]))
            if start_behind > params.divider_start_within:
                continue
            if first[-1] - first[0] < params.divider_run_length or len(first) < params.stop_min_cells:
                continue
            ends = np.stack([mid + s0 * v + first[0] * u, mid + s0 * v + first[-1] * u])
            if accept is not None and not accept(ends):
                continue
            cands.append({"points": ends, "cells": int(len(first))})
    cands.sort(key=lambda c: -c["cells"])
    kept: list[dict[str, Any]] = []
    for c in cands:
        if all(np.linalg.norm(c["points"][0] - o["points"][0]) >= params.divider_separation
               for o in kept):  # fmt: skip
            kept.append(c)
    return kept


def dividers_from_paint(elements: list[dict[str, Any]], obs: Observation | None,
                        params: StructureParams, min_confidence: float = 0.0
                        ) -> list[dict[str, Any]]:  # fmt: skip
    """Dividers found in the paint behind the stop lines of ``elements`` that have a kept
    crossing beside them (module docstring), as raw elements; none without ``obs.paint`` or
    with ``params.divider_from_paint`` off."""
    if obs is None or obs.paint is None or not (params.enabled and params.divider_from_paint):
        return []
    paint_xy = _free_paint(obs, params, elements, min_confidence)
    crossings = [shapely.Polygon(np.asarray(e["points"])) for e in elements
                 if e["cls"] == MapClass.PED_CROSSING and e["confidence"] >= min_confidence
                 and len(e["points"]) >= 3]  # fmt: skip
    known = [shapely.LineString(np.asarray(e["points"])) for e in elements
             if e["cls"] == MapClass.LANE_DIVIDER and len(e["points"]) >= 2
             and e["confidence"] >= min_confidence]  # fmt: skip
    reach = params.divider_search_length + params.divider_start_within
    out = []
    for e in elements:
        if e["cls"] != MapClass.STOP_LINE or e["confidence"] < min_confidence:
            continue
        sl = np.asarray(e["points"], np.float64)[[0, -1]]
        line = shapely.LineString(sl)
        near = [c for c in crossings if line.distance(c) <= params.stop_search_distance
                + params.divider_start_within]  # fmt: skip
        if not near:
            continue
        c = min(near, key=line.distance)
        centre = np.asarray(c.centroid.coords[0])
        away = 0.5 * (sl[0] + sl[1]) - centre
        lo, hi = sl.min(axis=0) - reach, sl.max(axis=0) + reach
        local = paint_xy[np.all((paint_xy >= lo) & (paint_xy <= hi), axis=1)]
        for d in dividers_behind(sl, away, local, params,
                                 accept=lambda ends: flank_paint(ends, obs, params)
                                 <= params.stop_max_flank):  # fmt: skip
            seg = shapely.LineString(d["points"])
            ends = shapely.points(d["points"])
            if any(np.min(shapely.distance(ends, k)) < params.divider_separation for k in known):
                continue
            known.append(seg)
            pts = d["points"]
            if np.linalg.norm(pts[1]) < np.linalg.norm(pts[0]):
                pts = pts[::-1].copy()  # lines run from the end nearer the sensor
            out.append({
                "cls": MapClass.LANE_DIVIDER, "points": pts,
                "confidence": float(params.stop_confidence),
                "attributes": {"from_paint": True, "length": float(seg.length),
                               "num_points": d["cells"], "style": "solid"},
            })  # fmt: skip
    return out
