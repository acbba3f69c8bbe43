"""Intersection layouts: road geometry, painted markings, ground-truth vector map, street furniture.

Host-side NumPy + shapely, run once per scene. Everything is built directly in the sensor
(virtual-LiDAR) frame's ground plane: an intersection centre ``c`` and, per approach ("arm"), an
outward unit vector ``u`` and its left normal ``n``; arm-local coordinates ``(s, v)`` map to
``c + s*u + v*n``. Traffic drives on the right (China), so on an arm the entry lanes (towards the
centre) lie at ``v > 0`` and the exit lanes at ``v < 0``.

Markings follow GB 51038 / Beijing practice: dashed dividers 2 m / 4 m
(sometimes 4/6 or 6/9), 10-15 cm wide, turning solid 30-50 m before the stop line; stop lines
0.2-0.4 m wide, 1-3 m behind the crossing; zebra bars 0.40/0.45 m with 0.6-0.8 m gaps, 3-8 m
long; double yellow centre lines (15 cm, 10-30 cm apart), painted or raised medians; turn arrows,
bicycle symbols, glyph blocks, hatched medians, ghost (removed) lines, repair patches, tyre
marks, oil stains and manhole covers as distractors (label background).

The paint is a list of *decals*: convex polygons (<= 4 edges) or annuli with an optional
periodic pattern along one direction (a dashed line is one decal; a zebra crossing is one
decal), evaluated analytically where a ray hits the ground (``irujax.sim.paint``).

The randomized distribution (``build_layout(sampler=...)``, ranges in
``irujax.sim.domain.WIDE``) adds Y, offset and 5-arm junctions (``KINDS``), wider lane widths
(2.8-4.0 m), kerb radii, line widths (0.10-0.25 m), all four dash patterns, white or yellow
centre lines, zebra bars 0.4-0.6 / 0.4-0.8 m, stop lines 0.2-0.5 m, refuge islands and kerbed
islands in painted medians, repaint ghosts (removed lines and dashes, moved stop lines and
bars), more road text, painted or bright kerbs; the ground truth is built from the same
numbers as the paint, as in the default distribution.

Ground truth (``VectorMap``, sensor frame, 3-D vertices on the ground surface):
- lane dividers: polylines along the painted line centre; a dashed divider is one polyline from
  the start of its first dash to the end of its last (``style="dashed"``), the solid run before
  the stop line is its own element (``style="solid"``); each line of a double yellow centre
  line is an element; painted edge lines and bike-lane lines are dividers too;
- stop lines: the centre line of the bar across the entry lanes;
- crossings: the outline of the zebra area (4 vertices, not closed).
"""

import dataclasses
import math
from typing import Any

import numpy as np

from irujax.sim import domain as dom
from irujax.types import MapClass, MapElement, VectorMap

# ------------------------------------------------------------------------------------------
# Decals
# ------------------------------------------------------------------------------------------

DECAL_PAINT = 0  # paint: replaces albedo, adds retro-reflection; may carry a map class
DECAL_MULTIPLY = 1  # repair patch, tyre mark, stain: multiplies albedo and reflectivity
DECAL_REPLACE = 2  # manhole cover: replaces albedo and reflectivity

SHAPE_POLY = 0
SHAPE_RING = 1


@dataclasses.dataclass
class Decal:
    """One ground decal in the sensor frame (see module docstring)."""

    kind: int
    shape: int
    verts: np.ndarray | None = None  # (k<=4, 2) convex polygon, counter-clockwise
    ring: tuple[float, float, float, float] | None = None  # cx, cy, r_in, r_out
    pattern: tuple[float, float, float, float, float] | None = None  # dx, dy, offset, period, on
    label: int = 0
    albedo: tuple[float, float, float] = (1.0, 1.0, 1.0)
    rho: float = 1.0  # LiDAR diffuse reflectivity (paint/replace) or multiplier (multiply)
    retro: float = 0.0  # retro-reflective amplitude (paint)
    wear: float = 0.0  # fraction of paint worn away (0-0.6)
    wheel: tuple[float, float, float, float] | None = None  # dx, dy, offset, lane period
    soft: float = 0.0  # soft edge width, metres (multiply decals)
    seed: float = 0.0


def _ccw(verts: np.ndarray) -> np.ndarray:
    v = np.asarray(verts, float)
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    return v if area > 0 else v[::-1].copy()


# ------------------------------------------------------------------------------------------
# Street furniture (static primitives with materials)
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Material:
    """Camera albedo per face group and LiDAR reflectivity.

    ``top`` is the albedo of up-facing faces, ``side`` of side faces below ``z_split`` metres
    above the object's bottom, ``upper`` of side faces above it (windows of vehicles); the LiDAR
    sees ``rho`` below the split and ``rho_upper`` above; ``retro`` adds a retro-reflective
    lobe (cone bands, signs).
    """

    top: tuple[float, float, float]
    side: tuple[float, float, float]
    upper: tuple[float, float, float] | None = None
    z_split: float = 1e6
    rho: float = 0.3
    rho_upper: float | None = None
    retro: float = 0.0
    pattern: int = 0  # PATTERN_* (procedural detail of the camera albedo)
    p1: float = 0.0  # pattern parameters (windows: floor height, column pitch)
    p2: float = 0.0

    def row(self) -> list[float]:
        up = self.upper if self.upper is not None else self.side
        ru = self.rho_upper if self.rho_upper is not None else self.rho
        return [*self.top, *self.side, *up, self.z_split, self.rho, ru, self.retro, float(self.pattern),
                self.p1, self.p2]


MATERIAL_COLUMNS = 16
PATTERN_PLAIN = 0
PATTERN_WINDOWS = 1  # building facades: a grid of dark windows
PATTERN_VEHICLE = 2  # vehicle body: tyres, lights, a dark sill
PATTERN_FOLIAGE = 3  # leaf clumps
PATTERN_GLASS = 4  # vehicle cabin: glass with pillars


@dataclasses.dataclass
class StaticObjects:
    """Lists of primitives (sensor frame) with one ``Material`` each."""

    boxes: list[tuple[np.ndarray, np.ndarray, float, Material]] = dataclasses.field(
        default_factory=list)  # centre (3,), half (3,), yaw
    cylinders: list[tuple[np.ndarray, tuple[float, float], float, Material]] = dataclasses.field(
        default_factory=list)  # centre xy (2,), (z0, z1), radius
    spheres: list[tuple[np.ndarray, float, Material]] = dataclasses.field(default_factory=list)


# ------------------------------------------------------------------------------------------
# Arms, lanes, routes
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Lane:
    """A driving lane on an arm (sensor frame): centre offset ``v``, width, turn movements."""

    arm: int
    entry: bool
    v: float
    width: float
    turns: tuple[str, ...]  # subset of ("left", "through", "right"); exit lanes: ()
    bike: bool = False


@dataclasses.dataclass
class Arm:
    index: int
    heading: float  # outward direction angle in the sensor frame
    length: float  # from the centre outwards, metres
    entry_widths: list[float]
    entry_turns: list[tuple[str, ...]]  # from the centre line outwards
    exit_widths: list[float]
    median: str  # "double_yellow" | "single_yellow" | "painted" | "raised"
    median_width: float
    bike_width: float  # 0 when no bike lane (each side)
    edge_line: bool
    s_cross0: float = 0.0  # inner edge of the crossing (arm-local s)
    cross_width: float = 5.0
    s_stop: float = 0.0  # centre of the stop line
    stop_width: float = 0.3
    solid_length: float = 40.0
    has_crossing: bool = True
    lateral: float = 0.0  # the arm's axis shifted by this along n (offset junctions)
    refuge: bool = False  # a raised median runs on through the crossing (refuge island)
    median_island: bool = False  # a kerbed island inside a painted median

    @property
    def u(self) -> np.ndarray:
        return np.array([math.cos(self.heading), math.sin(self.heading)])

    @property
    def n(self) -> np.ndarray:
        return np.array([-math.sin(self.heading), math.cos(self.heading)])

    @property
    def half_median(self) -> float:
        return 0.5 * self.median_width

    @property
    def v_left(self) -> float:
        """Kerb on the entry side (arm-local ``v``, i.e. before the ``lateral`` shift)."""
        return self.half_median + sum(self.entry_widths) + self.bike_width

    @property
    def v_right(self) -> float:
        """Kerb on the exit side (negative)."""
        return -(self.half_median + sum(self.exit_widths) + self.bike_width)

    @property
    def s_cross1(self) -> float:
        return self.s_cross0 + self.cross_width


@dataclasses.dataclass
class Crossing:
    """A zebra crossing: its arm and its extent in arm-local coordinates."""

    arm: int
    s0: float
    s1: float
    v0: float
    v1: float


@dataclasses.dataclass
class Layout:
    """Everything static about one intersection (sensor frame)."""

    kind: str  # one of KINDS
    center: np.ndarray  # (2,)
    arms: list[Arm]
    lanes: list[Lane]
    crossings: list[Crossing]
    road_polygon: Any  # shapely Polygon (road surface, kerb to kerb)
    sidewalk_width: float
    decals: list[Decal]
    gt_elements: list[tuple[int, np.ndarray, dict]]  # (class, (P, 2) polyline/ring, attrs)
    objects: StaticObjects
    style: dict
    lamps: list[np.ndarray] = dataclasses.field(default_factory=list)  # street-lamp heads
    # (x, y, z above the ground), sensor frame

    def to_xy(self, arm: int, s: Any, v: Any) -> np.ndarray:
        return _arm_xy(self.center, self.arms[arm], s, v)


def _arm_xy(center, arm: Arm, s, v) -> np.ndarray:
    """Sensor-frame point of arm-local ``(s, v)``: ``c + s u + (v + lateral) n``."""
    s = np.asarray(s, float)[..., None]
    v = np.asarray(v, float)[..., None] + arm.lateral
    return center + s * arm.u + v * arm.n


def _line_intersection(p1, d1, p2, d2):
    """Point where p1 + a d1 meets p2 + b d2 (None if parallel)."""
    M = np.array([[d1[0], -d2[0]], [d1[1], -d2[1]]])
    if abs(np.linalg.det(M)) < 1e-6:
        return None
    a, _ = np.linalg.solve(M, np.asarray(p2, float) - np.asarray(p1, float))
    return np.asarray(p1, float) + a * np.asarray(d1, float)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


# ------------------------------------------------------------------------------------------
# Random layout parameters
# ------------------------------------------------------------------------------------------


KINDS = ("cross", "T", "Y", "offset", "5arm")
"""Junction shapes: 4-way cross, T, Y fork, offset (staggered) cross, 5 arms."""


@dataclasses.dataclass(frozen=True)
class LayoutParams:
    """What to generate; ``None`` fields are drawn at random from the scene's generator.

    Attributes:
      kind: one of ``KINDS``: ``"cross"`` (4 arms), ``"T"`` (3 arms), ``"Y"`` (a stem and two
        branches 25-60° off straight on), ``"offset"`` (a cross whose side roads meet the
        main road 12-30 m apart), ``"5arm"`` (a cross plus a diagonal arm on the far side).
        The default distribution draws cross or T; the randomized one all five.
      crossing_angle_deg: angle between the two roads (60-90 degrees).
      through_lanes: through lanes per entry on the main road (1-4).
      center_distance: distance from the pole to the intersection centre along the near arm.
    """

    kind: str | None = None
    crossing_angle_deg: float | None = None
    through_lanes: int | None = None
    center_distance: float | None = None

    def __post_init__(self):
        if self.kind is not None and self.kind not in KINDS:
            raise ValueError(f"LayoutParams.kind must be one of {KINDS}, got {self.kind!r}")
        if self.crossing_angle_deg is not None and not 55 <= self.crossing_angle_deg <= 90:
            raise ValueError("LayoutParams.crossing_angle_deg must be in [55, 90]")
        if self.through_lanes is not None and not 1 <= self.through_lanes <= 4:
            raise ValueError("LayoutParams.through_lanes must be in 1..4")


def _choice(rng, options, p=None):
    i = rng.choice(len(options), p=p)
    return options[int(i)]


def _draw_style(rng) -> dict:
    white = float(rng.uniform(0.55, 0.85))
    return {
        "divider_width": float(_choice(rng, [0.10, 0.12, 0.15], p=[0.35, 0.2, 0.45])),
        "edge_width": float(_choice(rng, [0.15, 0.20])),
        "dash": _choice(rng, [(2.0, 4.0), (4.0, 6.0), (6.0, 9.0), (3.0, 6.0)],
                        p=[0.7, 0.12, 0.08, 0.1]),
        "bar_width": float(_choice(rng, [0.45, 0.40], p=[0.7, 0.3])),
        "bar_gap": float(_choice(rng, [0.60, 0.60, 0.70, 0.80])),
        "double_gap": float(rng.uniform(0.10, 0.30)),
        "white": (white, white * rng.uniform(0.97, 1.0), white * rng.uniform(0.93, 1.0)),
        "yellow": (float(rng.uniform(0.55, 0.8)), float(rng.uniform(0.38, 0.55)),
                   float(rng.uniform(0.05, 0.15))),
        "paint_rho": float(rng.uniform(0.4, 0.7)),
        "paint_retro": float(rng.uniform(0.4, 1.4)),
        "wear": float(rng.uniform(0.0, 0.45)),
        "lane_width": float(rng.uniform(3.1, 3.75)),
        "turn_lane_width": float(rng.uniform(2.9, 3.25)),
        "curb_radius": float(rng.uniform(8.0, 18.0)),
        "sidewalk_width": float(rng.uniform(2.5, 6.0)),
    }


def _draw_wide_style(S) -> dict:
    """The randomized counterpart of ``_draw_style`` (``irujax.sim.domain.WIDE``), with the
    extra keys the randomized builder reads (centre-line width and colour, probabilities of
    ghosts and text, kerb materials)."""
    rng = S.rng
    white = S.uniform("white_albedo")
    return {
        "divider_width": S.uniform("divider_width"),
        "edge_width": S.uniform("edge_width"),
        "centre_width": S.uniform("centre_width"),
        "centre_colour": S.choice("centre_colour"),
        "dash": tuple(S.choice("dash")),
        "bar_width": S.uniform("bar_width"),
        "bar_gap": S.uniform("bar_gap"),
        "double_gap": S.uniform("double_gap"),
        "white": (white, white * float(rng.uniform(0.97, 1.0)),
                  white * float(rng.uniform(0.93, 1.0))),
        "yellow": (float(rng.uniform(0.5, 0.85)), float(rng.uniform(0.35, 0.6)),
                   float(rng.uniform(0.03, 0.2))),
        "paint_rho": S.uniform("paint_rho"),
        "paint_retro": S.uniform("paint_retro"),
        "wear": S.uniform("wear"),
        "lane_width": S.uniform("lane_width"),
        "turn_lane_width": S.uniform("turn_lane_width"),
        "sidewalk_width": S.uniform("sidewalk_width"),
        "kerb_albedo": S.uniform("kerb_albedo"),
        "kerb_rho": S.uniform("kerb_rho"),
        "kerb_retro": S.uniform("kerb_retro") if S.chance("kerb_painted") else 0.0,
        "wide": True,
    }


# ------------------------------------------------------------------------------------------
# Builder
# ------------------------------------------------------------------------------------------


class _Builder:
    def __init__(self, rng: np.random.Generator, style: dict, sampler=None):
        self.rng = rng
        self.style = style
        self.sampler = sampler  # a domain.Sampler when randomizing
        self.decals: list[Decal] = []
        self.gt: list[tuple[int, np.ndarray, dict]] = []

    # --- paint helpers ----------------------------------------------------------------

    def paint_quad(self, verts, *, label=0, color="white", pattern=None, wear=None,
                   wheel=None, retro_scale=1.0):
        st = self.style
        alb = st["white"] if color == "white" else st["yellow"]
        scale = float(self.rng.uniform(0.75, 1.0))  # dirt / age per marking
        w = st["wear"] * float(self.rng.uniform(0.5, 1.3)) if wear is None else wear
        self.decals.append(Decal(
            kind=DECAL_PAINT, shape=SHAPE_POLY, verts=_ccw(verts), pattern=pattern, label=label,
            albedo=tuple(float(a * scale) for a in alb),
            rho=st["paint_rho"] * scale * (0.85 if color == "yellow" else 1.0),
            retro=st["paint_retro"] * retro_scale * float(self.rng.uniform(0.6, 1.1)),
            wear=float(min(w, 0.6)), wheel=wheel, seed=float(self.rng.uniform(0, 1000))))

    def line(self, center, arm, s0, s1, v, width, *, label, color="white", dashed=None,
             attrs=None, gt=True):
        """A straight painted line along an arm from s0 to s1 at offset v.

        ``dashed``: (dash, gap, anchor_s, direction) — dashes laid from ``anchor_s`` towards
        increasing s (direction +1) or decreasing s (-1). Returns the GT extent (s_a, s_b).
        """
        if s1 - s0 < 0.5:
            return None
        hw = 0.5 * width
        pattern = None
        sa, sb = s0, s1
        if dashed is not None:
            dash, gap, anchor, direction = dashed
            period = dash + gap
            u = arm.u
            # pattern coordinate q = direction * (s - anchor); on for q mod period < dash
            p_anchor = _arm_xy(center, arm, anchor, 0.0)
            dvec = u * direction
            pattern = (float(dvec[0]), float(dvec[1]), float(dvec @ p_anchor), period, dash)
            # GT spans first dash start .. last dash end inside [s0, s1]
            qs = np.sort(direction * (np.array([s0, s1]) - anchor))
            k0 = math.ceil(qs[0] / period - 1e-9)
            k1 = math.floor(qs[1] / period + 1e-9)
            starts = [k * period for k in range(k0, k1 + 1)]
            ends = [min(q + dash, qs[1]) for q in starts]
            # a dash that started before qs[0] still shows its tail
            if (k0 - 1) * period + dash > qs[0]:
                starts.insert(0, qs[0])
                ends.insert(0, (k0 - 1) * period + dash)
            if not starts:
                return None
            q_first, q_last = starts[0], ends[-1]
            cand = sorted([anchor + direction * q_first, anchor + direction * q_last])
            sa, sb = max(cand[0], s0), min(cand[1], s1)
            if sb - sa < 0.3:
                return None
        verts = np.array([_arm_xy(center, arm, s0, v - hw), _arm_xy(center, arm, s1, v - hw),
                          _arm_xy(center, arm, s1, v + hw), _arm_xy(center, arm, s0, v + hw)])
        self.paint_quad(verts, label=label, color=color, pattern=pattern)
        if gt and label:
            pts = np.array([_arm_xy(center, arm, sa, v), _arm_xy(center, arm, sb, v)])
            a = {"style": "dashed" if dashed else "solid", "color": color,
                 "width": round(float(width), 3)}
            if dashed:
                a["dash"] = [float(dashed[0]), float(dashed[1])]
            a.update(attrs or {})
            self.gt.append((label, pts, a))
        return sa, sb

    def multiply(self, verts, factor, rho_factor, soft=0.0, pattern=None):
        f = np.broadcast_to(np.asarray(factor, float), (3,))
        self.decals.append(Decal(kind=DECAL_MULTIPLY, shape=SHAPE_POLY, verts=_ccw(verts),
                                 albedo=tuple(float(x) for x in f), rho=float(rho_factor),
                                 soft=float(soft), seed=float(self.rng.uniform(0, 1000)),
                                 pattern=pattern))

    def ring(self, c, r_in, r_out, *, kind=DECAL_PAINT, albedo=None, rho=None, retro=None,
             soft=0.0, color="white"):
        st = self.style
        if albedo is None:
            albedo = st["white"] if color == "white" else st["yellow"]
        self.decals.append(Decal(
            kind=kind, shape=SHAPE_RING, ring=(float(c[0]), float(c[1]), float(r_in), float(r_out)),
            albedo=tuple(float(a) for a in albedo),
            rho=st["paint_rho"] if rho is None else float(rho),
            retro=(st["paint_retro"] if kind == DECAL_PAINT else 0.0) if retro is None else retro,
            wear=st["wear"] if kind == DECAL_PAINT else 0.0, soft=float(soft),
            seed=float(self.rng.uniform(0, 1000))))


def _local_quad(center, arm, s, v, along, across, pts):
    """Quad from glyph-local points (a, b): a along the travel direction, b to the left."""
    out = []
    for a, b in pts:
        out.append(_arm_xy(center, arm, s + along * a, v + across * b))
    return np.array(out)


def _arrow_pieces(turns: tuple[str, ...], length: float):
    """Convex pieces of a guide arrow in glyph coordinates (a forward, b left), metres."""
    L = length
    shaft_w = 0.15 + 0.03 * (L - 3.0) / 3.0
    head_len = 0.3 * L
    head_w = 0.55 + 0.1 * (L - 3.0) / 3.0
    pieces = []
    straight = "through" in turns
    if straight or len(turns) > 1:
        pieces.append([(0, -shaft_w / 2), (L - head_len, -shaft_w / 2), (L - head_len, shaft_w / 2),
                       (0, shaft_w / 2)])
    if straight:
        pieces.append([(L - head_len, -head_w / 2), (L, 0.0), (L - head_len, head_w / 2)])
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        if side not in turns:
            continue
        if not straight and len(turns) == 1:
            pieces.append([(0, -shaft_w / 2), (0.55 * L, -shaft_w / 2), (0.55 * L, shaft_w / 2),
                           (0, shaft_w / 2)])
        a0 = 0.45 * L
        bend = [(a0, 0.0), (a0 + 0.25 * L, sgn * 0.45), (a0 + 0.25 * L - 0.12, sgn * 0.45 +
                sgn * 0.12), (a0 - 0.1, sgn * 0.12)]
        pieces.append(bend)
        tip_a, tip_b = a0 + 0.25 * L + 0.05, sgn * (0.45 + 0.55)
        pieces.append([(a0 + 0.25 * L + 0.25, sgn * 0.35), (tip_a, tip_b),
                       (a0 + 0.25 * L - 0.35, sgn * 0.45)])
    return pieces


def _bike_symbol(b: _Builder, center, arm, s, v, direction):
    """Bicycle symbol (two rings + frame bars), label background."""
    rng = b.rng
    r = float(rng.uniform(0.28, 0.35))
    wheel_gap = 2.6 * r
    for k in (-1, 1):
        c = _arm_xy(center, arm, s + direction * k * wheel_gap / 2, v)
        b.ring(c, r - 0.06, r)
    bars = [((-wheel_gap / 2, 0.0), (0.0, 0.0)), ((0.0, 0.0), (wheel_gap / 2, 0.0)),
            ((-0.3 * r, 0.0), (0.2 * r, 0.9 * r)), ((0.0, 0.0), (0.35 * r, 0.9 * r))]
    for (a0, b0), (a1, b1) in bars:
        d = np.array([a1 - a0, b1 - b0])
        nrm = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-6) * 0.03
        pts = [(a0 - nrm[0], b0 - nrm[1]), (a1 - nrm[0], b1 - nrm[1]), (a1 + nrm[0], b1 + nrm[1]),
               (a0 + nrm[0], b0 + nrm[1])]
        b.paint_quad(_local_quad(center, arm, s, v, direction, direction, pts), label=0)


def _glyph_block(b: _Builder, center, arm, s, v, direction, color="white"):
    """A block of painted glyph strokes (road text such as 慢 / 公交), label background."""
    rng = b.rng
    h, w = float(rng.uniform(2.0, 4.0)), float(rng.uniform(1.0, 1.8))
    for _ in range(int(rng.integers(4, 9))):
        a0 = float(rng.uniform(0, h))
        b0 = float(rng.uniform(-w / 2, w / 2))
        if rng.random() < 0.5:
            pts = [(a0, b0), (a0 + 0.15, b0), (a0 + 0.15, b0 + float(rng.uniform(0.3, w))),
                   (a0, b0 + 0.3)]
        else:
            L = float(rng.uniform(0.4, h - a0 + 0.4))
            pts = [(a0, b0), (a0 + L, b0), (a0 + L, b0 + 0.15), (a0, b0 + 0.15)]
        b.paint_quad(_local_quad(center, arm, s, v, direction, direction, pts), label=0,
                     color=color)


def _u(S, rng, name: str) -> float:
    """A draw of ``name`` from its ``domain.WIDE`` range: recorded through the sampler ``S``
    when randomizing, else straight from ``rng`` (a shape asked for by ``LayoutParams``)."""
    if S is not None:
        return S.uniform(name)
    spec = dom.WIDE[name]
    return float(rng.uniform(spec.lo, spec.hi))


def build_layout(rng: np.random.Generator, params: LayoutParams, *, pole_xy=(0.0, 0.0),
                 sampler: "dom.Sampler | None" = None) -> Layout:
    """Draws an intersection in front of a pole at the sensor origin looking along +x.

    The near arm runs under the pole; the pole stands beside it (off the road).

    Args:
      rng: the layout's generator.
      params: what is fixed (``None`` fields are drawn).
      pole_xy: unused (the pole is at the origin).
      sampler: draw from the randomized distribution (``irujax.sim.domain.WIDE``) through
        this sampler (it shares ``rng``); None draws the default distribution, exactly as
        the benchmark scenes were drawn.
    """
    del pole_xy
    S = sampler
    wide = S is not None
    style = _draw_wide_style(S) if wide else _draw_style(rng)
    kind = params.kind or (S.choice("junction") if wide else
                           _choice(rng, ["cross", "T"], p=[0.7, 0.3]))
    angle = params.crossing_angle_deg
    if angle is None:
        if wide:
            angle = 90.0 if rng.random() < 0.3 else S.uniform("crossing_angle")
        else:
            angle = 90.0 if rng.random() < 0.45 else float(rng.uniform(60.0, 90.0))
    if params.through_lanes:
        n_through_main = params.through_lanes
    elif wide:
        n_through_main = int(S.uniform("through_lanes"))
    else:
        n_through_main = int(_choice(rng, [1, 2, 3, 4], p=[0.1, 0.35, 0.35, 0.2]))
    n_through_cross = int(np.clip(n_through_main + rng.integers(-2, 1), 1, 4))

    # headings in an intersection frame (near arm at pi), then rotated into the sensor frame
    skew = math.radians(angle) * (1 if rng.random() < 0.5 else -1)
    headings_i = {0: math.pi, 2: float(rng.uniform(-0.06, 0.06)), 1: skew, 3: skew + math.pi}
    if kind == "T":
        drop = int(_choice(rng, [1, 2, 3], p=[0.35, 0.3, 0.35]))
        headings_i.pop(drop)
    elif kind == "Y":
        # a stem (the near arm) and two branches a and b off straight on, to either side
        sgn = math.copysign(1.0, skew)
        # (at least 70° between the branches, or their crossings move out of view)
        a_deg = _u(S, rng, "y_branch_angle")
        spec = dom.WIDE["y_branch_angle"]
        lo = max(spec.lo, 70.0 - a_deg)
        b_deg = (S.uniform("y_branch_angle", lo=lo) if S is not None
                 else float(rng.uniform(lo, spec.hi)))
        a_y, b_y = math.radians(a_deg), math.radians(b_deg)
        headings_i = {0: math.pi, 2: -sgn * b_y, 1: sgn * a_y}
    elif kind == "5arm":
        # a diagonal fifth arm in the wider of the two far-side gaps, near its bisector
        gaps = {k: abs(_wrap(headings_i[k] - headings_i[2])) for k in (1, 3)}
        side = max(gaps, key=lambda k: (gaps[k], rng.random()))
        bis = headings_i[2] + 0.5 * _wrap(headings_i[side] - headings_i[2])
        headings_i[4] = bis + math.radians(float(rng.uniform(-8.0, 8.0)))
    if wide:
        # kerb radius, capped so that no corner's curb return is longer than 25 m (R / tan of
        # half the corner angle): a tight corner with a wide radius would push its crossings
        # out of the sensors' view
        hs = sorted(headings_i.values())
        gaps = [(b - a) % (2 * math.pi) for a, b in zip(hs, hs[1:] + hs[:1])]
        corners = [g for g in gaps if g < math.radians(150)]  # not the straight side of a T
        tight = min(corners) if corners else math.pi / 2
        style["curb_radius"] = S.uniform("curb_radius", hi=25.0 * math.tan(tight / 2))
    offset = 0.0
    if kind == "offset":
        offset = _u(S, rng, "offset_distance") * (1 if rng.random() < 0.5 else -1)

    def arm_spec(idx: int, n_through: int) -> Arm:
        lw, tw = style["lane_width"], style["turn_lane_width"]
        n_left = int(_choice(rng, [0, 1, 2], p=[0.3, 0.55, 0.15])) if n_through > 1 else int(rng.random() < 0.3)
        n_right = int(rng.random() < (0.45 if n_through > 1 else 0.2))
        turns = [("left",)] * n_left + [("through",)] * n_through + [("right",)] * n_right
        if n_left == 0:
            turns[0] = ("left", "through") if turns[0] == ("through",) else turns[0]
        if n_right == 0:
            turns[-1] = tuple(sorted(set(turns[-1]) | {"right"}, key=["left", "through", "right"].index))
        widths = [tw if t in (("left",), ("right",)) else lw for t in turns]
        widths = [w * float(rng.uniform(0.97, 1.03)) for w in widths]
        n_exit = max(1, n_through + int(rng.integers(-1, 1)))
        if wide:
            lo, hi = dom.WIDE["lane_width"].lo, dom.WIDE["lane_width"].hi
            widths = [float(np.clip(w, lo, hi)) for w in widths]
            median = S.choice("median")
            mw = {"double": 0.0, "single": 0.0, "none": 0.0}.get(median)
            if mw is None:
                mw = S.uniform("painted_median_width" if median == "painted"
                               else "raised_median_width")
            exit_widths = [float(np.clip(lw * float(rng.uniform(0.97, 1.03)), lo, hi))
                           for _ in range(n_exit)]
            return Arm(index=idx, heading=0.0, length=0.0, entry_widths=widths, entry_turns=turns,
                       exit_widths=exit_widths, median=median, median_width=mw,
                       bike_width=float(rng.uniform(1.5, 3.0)) if rng.random() < 0.3 else 0.0,
                       edge_line=bool(rng.random() < 0.55), cross_width=S.uniform("crossing_width"),
                       stop_width=S.uniform("stop_width"), solid_length=S.uniform("solid_length"),
                       has_crossing=bool(rng.random() < 0.92))
        median = _choice(rng, ["double_yellow", "single_yellow", "painted", "raised"],
                         p=[0.5, 0.1, 0.15, 0.25] if n_through > 1 else [0.6, 0.3, 0.05, 0.05])
        mw = {"double_yellow": 0.0, "single_yellow": 0.0}.get(median)
        if mw is None:
            mw = float(rng.uniform(1.0, 3.0)) if median == "painted" else float(rng.uniform(1.2, 6.0))
        return Arm(index=idx, heading=0.0, length=0.0, entry_widths=widths, entry_turns=turns,
                   exit_widths=[lw * float(rng.uniform(0.97, 1.03)) for _ in range(n_exit)],
                   median=median, median_width=mw,
                   bike_width=float(rng.uniform(1.5, 3.0)) if rng.random() < 0.3 else 0.0,
                   edge_line=bool(rng.random() < 0.55),
                   cross_width=float(_choice(rng, [3.0, 4.0, 5.0, 6.0, 7.0, 8.0],
                                             p=[0.1, 0.2, 0.25, 0.2, 0.15, 0.1])),
                   stop_width=float(_choice(rng, [0.2, 0.3, 0.4], p=[0.2, 0.3, 0.5])),
                   solid_length=float(rng.uniform(30.0, 50.0)),
                   has_crossing=bool(rng.random() < 0.92))

    arms_i: dict[int, Arm] = {}
    for idx in sorted(headings_i):
        arms_i[idx] = arm_spec(idx, n_through_main if idx in (0, 2) else n_through_cross)
        arms_i[idx].heading = headings_i[idx]
    # opposite arms of one road share the median
    for a, b in ((0, 2), (1, 3)):
        if a in arms_i and b in arms_i:
            arms_i[b].median, arms_i[b].median_width = arms_i[a].median, arms_i[a].median_width
    arms_i[0].has_crossing = True
    if wide:
        for k in sorted(arms_i):
            a = arms_i[k]
            a.refuge = a.median == "raised" and S.chance("refuge_island")
            a.median_island = (a.median == "painted" and a.median_width >= 1.5
                               and S.chance("median_island"))
    if offset:
        # the side roads' axes cross the main road's axis offset/2 either side of the centre:
        # an axis c + s u + L n meets the main axis t m where t (m . n) = L
        m = np.array([math.cos(headings_i[2]), math.sin(headings_i[2])])
        for k, x_k in ((1, 0.5 * offset), (3, -0.5 * offset)):
            a = arms_i[k]
            a.lateral = float(x_k * (m @ np.array([-math.sin(a.heading), math.cos(a.heading)])))

    # crossings and stop lines (arm-local, so before the pole pose is known)
    _place_crossings([arms_i[k] for k in sorted(arms_i)], np.zeros(2), style, rng)
    # pole placement: beside the near arm, D metres from the centre, looking at the junction,
    # with the near crossing's inner edge 20-32 m ahead: the camera (bottom edge at ~15 m) and
    # the LiDAR (first ground ring at 13-15 m) see the near stop line, the near crossing and the
    # junction, and a compact junction fills the evaluation patch
    # (randomized scenes: or at the junction corner, just behind the near arm's crossing and
    # stop line, as many real roadside units stand; the near arm's own markings are then below
    # or behind the sensors, the side arms' crossings close and oblique in view)
    near = arms_i[0]
    corner = wide and S.choice("pole_site") == "corner"
    if corner:
        D = float(max(near.s_cross1 if near.has_crossing else near.s_cross0,
                      near.s_stop + near.stop_width / 2) + S.uniform("corner_setback"))
    else:
        ahead = S.uniform("center_distance_ahead") if wide else float(rng.uniform(20.0, 32.0))
        D = float(near.s_cross0 + ahead)
    D = params.center_distance or D
    # mostly on the exit side of the near arm, so the queue at its stop line is across the road
    side = 1.0 if rng.random() < 0.3 else -1.0
    kerb = near.v_left if side > 0 else -near.v_right
    v_pole = side * (kerb + float(rng.uniform(0.8, 3.5)))
    u0 = np.array([math.cos(near.heading), math.sin(near.heading)])
    n0 = np.array([-math.sin(near.heading), math.cos(near.heading)])
    pole_i = D * u0 + v_pole * n0
    look = math.atan2(-pole_i[1], -pole_i[0]) + math.radians(float(rng.uniform(-8.0, 8.0)))
    if corner:  # aimed across the junction: the ±8° above plus the corner's own offset
        look += math.radians(S.uniform("corner_look"))
    c, s_ = math.cos(-look), math.sin(-look)
    R = np.array([[c, -s_], [s_, c]])
    center = R @ (-pole_i)
    arms: list[Arm] = []
    for idx in sorted(arms_i):
        a = arms_i[idx]
        a.heading = _wrap(a.heading - look)
        arms.append(a)
    for k, a in enumerate(arms):
        a.index = k
    near = arms[0]
    near.length = D + 30.0
    # movements that lead nowhere (through at the stem of a T, ...) become the ones that exist
    order = ["left", "through", "right"]
    for a in arms:
        avail = [t for t in order if turn_target(arms, a.index, t) is not None]
        fixed = []
        for i, turns in enumerate(a.entry_turns):
            keep = tuple(t for t in turns if t in avail)
            if not keep:
                # the inner lanes turn to the first available side, the outer ones to the last
                keep = (avail[0],) if i < len(a.entry_turns) / 2 else (avail[-1],)
            fixed.append(keep)
        a.entry_turns = fixed
    for a in arms[1:]:
        a.length = float(rng.uniform(75.0, 120.0))
        if wide:  # wide corners (skew, large kerb radii) push crossings out: keep 50 m beyond
            a.length = max(a.length, a.s_stop + 50.0)

    b = _Builder(rng, style, S)
    lanes: list[Lane] = []
    crossings: list[Crossing] = []
    for a in arms:
        lanes += _arm_markings(b, center, a, crossings)
    road = _road_polygon(arms, center, style["curb_radius"])
    _distractors(b, center, arms, road)
    lamps: list[np.ndarray] = []
    objects = _street_furniture(rng, center, arms, road, style, kind, lamps=lamps, sampler=S)
    return Layout(kind=kind, center=center, arms=arms, lanes=lanes, crossings=crossings,
                  road_polygon=road, sidewalk_width=style["sidewalk_width"], decals=b.decals,
                  gt_elements=b.gt, objects=objects, style=style, lamps=lamps)


def turn_target(arms: list[Arm], arm: int, turn: str) -> int | None:
    """The arm a movement from ``arm`` leads to (None if the junction has no such arm)."""
    a = arms[arm]
    travel = math.atan2(-a.u[1], -a.u[0])
    want = travel + {"through": 0.0, "left": math.pi / 2, "right": -math.pi / 2}[turn]
    best, best_err = None, math.radians(50)
    for b in arms:
        if b.index == arm:
            continue
        err = abs((b.heading - want + math.pi) % (2 * math.pi) - math.pi)
        if err < best_err:
            best, best_err = b.index, err
    return best


def _place_crossings(arms: list[Arm], center: np.ndarray, style: dict, rng) -> None:
    """Crossing and stop-line positions per arm: just outside the curb returns."""
    order = sorted(range(len(arms)), key=lambda k: arms[k].heading)
    R = style["curb_radius"]
    s_min = {k: 0.0 for k in range(len(arms))}
    for i, k in enumerate(order):
        j = order[(i + 1) % len(order)]  # next arm counter-clockwise
        a, b = arms[k], arms[j]
        dang = (b.heading - a.heading) % (2 * math.pi)
        if dang > math.radians(150):
            continue  # a straight kerb through a T, no corner
        # corner: a's left kerb (v = v_left) with b's right kerb (v = v_right)
        p = _line_intersection(center + (a.v_left + a.lateral) * a.n, a.u,
                               center + (b.v_right + b.lateral) * b.n, b.u)
        if p is None:
            continue
        tangent = R / math.tan(dang / 2)
        s_min[k] = max(s_min[k], float((p - center) @ a.u) + tangent)
        s_min[j] = max(s_min[j], float((p - center) @ b.u) + tangent)
    for k, a in enumerate(arms):
        hw = max(a.v_left, -a.v_right)
        base = max(s_min[k], hw * 0.6)
        a.s_cross0 = base + float(rng.uniform(0.0, 1.5))
        setback = float(rng.uniform(1.0, 3.0))
        if a.has_crossing:
            a.s_stop = a.s_cross1 + setback + a.stop_width / 2
        else:
            a.s_stop = a.s_cross0 + setback + a.stop_width / 2


def _arm_markings(b: _Builder, center, a: Arm, crossings: list[Crossing]) -> list[Lane]:
    st = b.style
    rng = b.rng
    dw = st["divider_width"]
    dash, gap = st["dash"]
    lanes: list[Lane] = []
    s_entry0 = a.s_stop + a.stop_width / 2
    s_exit0 = (a.s_cross1 if a.has_crossing else a.s_cross0) + float(rng.uniform(0.5, 2.0))
    L = a.length
    hm = a.half_median

    # --- centre line / median ---
    # (the default distribution paints 15 cm yellow centre lines; a randomized style gives
    # their width and colour)
    cc = st.get("centre_colour", "yellow")
    cw = st.get("centre_width", 0.15)
    ch = cw / 2 if "centre_width" in st else 0.075
    off = 0.0
    if a.median in ("double_yellow", "double"):
        g = st["double_gap"]
        off = g / 2 + ch
        for sgn, name in ((1, "left"), (-1, "right")):
            b.line(center, a, min(s_entry0, s_exit0), L, sgn * off, cw, label=MapClass.LANE_DIVIDER,
                   color=cc, attrs={"double": True, "pair_side": name})
    elif a.median in ("single_yellow", "single"):
        if rng.random() < 0.5:
            b.line(center, a, min(s_entry0, s_exit0), L, 0.0, cw, label=MapClass.LANE_DIVIDER,
                   color=cc)
        else:
            b.line(center, a, min(s_entry0, s_exit0), L, 0.0, cw, label=MapClass.LANE_DIVIDER,
                   color=cc, dashed=(dash, gap, s_entry0 + 0.5, 1))
    elif a.median == "painted":
        s0 = min(s_entry0, s_exit0)
        for sgn in (1, -1):
            b.line(center, a, s0, L, sgn * (hm - ch), cw, label=MapClass.LANE_DIVIDER,
                   color=cc)
        # chevron hatch inside the painted median: distractor paint
        spacing = float(rng.uniform(3.0, 6.0))
        for s in np.arange(s0 + 2.0, L - 2.0, spacing):
            w = 2 * hm - 0.3
            pts = np.array([_arm_xy(center, a, s, -hm + 0.15), _arm_xy(center, a, s + 0.45 * w, hm - 0.15),
                            _arm_xy(center, a, s + 0.45 * w + 0.3, hm - 0.15),
                            _arm_xy(center, a, s + 0.3, -hm + 0.15)])
            b.paint_quad(pts, label=0, color=cc)
    elif a.median == "none":
        pass  # no centre marking (narrow roads)
    else:  # raised median: optional yellow edge lines next to it
        if rng.random() < 0.5:
            for sgn in (1, -1):
                b.line(center, a, max(s_entry0, s_exit0) + 1.0, L, sgn * (hm + 0.25), cw,
                       label=MapClass.LANE_DIVIDER, color=cc)

    # --- entry lanes ---
    v = hm
    edges = [hm]
    for w in a.entry_widths:
        v += w
        edges.append(v)
    for i, (w, turns) in enumerate(zip(a.entry_widths, a.entry_turns)):
        lanes.append(Lane(a.index, True, edges[i] + w / 2, w, turns))
    s_solid_end = s_entry0 + a.solid_length
    for i in range(1, len(a.entry_widths)):
        vi = edges[i]
        b.line(center, a, s_entry0, min(s_solid_end, L), vi, dw, label=MapClass.LANE_DIVIDER)
        if s_solid_end < L - 2:
            # the dashed run's polygon starts mid-gap (see the zebra note)
            b.line(center, a, s_solid_end + gap / 2, L, vi, dw, label=MapClass.LANE_DIVIDER,
                   dashed=(dash, gap, s_solid_end + gap, 1))
    # --- exit lanes ---
    v = -hm
    xedges = [-hm]
    for w in a.exit_widths:
        v -= w
        xedges.append(v)
    for i, w in enumerate(a.exit_widths):
        lanes.append(Lane(a.index, False, xedges[i] - w / 2, w, ()))
    phase = float(rng.uniform(0, dash + gap))
    for i in range(1, len(a.exit_widths)):
        b.line(center, a, s_exit0, L, xedges[i], dw, label=MapClass.LANE_DIVIDER,
               dashed=(dash, gap, s_exit0 + phase, 1))
    # --- bike lanes and edge lines ---
    v_in_edge, v_out_edge = edges[-1], xedges[-1]
    for sgn, v_edge in ((1, v_in_edge), (-1, v_out_edge)):
        s0 = s_entry0 if sgn > 0 else s_exit0
        if a.bike_width > 0:
            b.line(center, a, s0, L, v_edge + sgn * 0.1, 0.15, label=MapClass.LANE_DIVIDER,
                   attrs={"bike_lane": True})
            lanes.append(Lane(a.index, sgn > 0, v_edge + sgn * a.bike_width / 2, a.bike_width, (),
                              bike=True))
            for s in np.arange(s0 + float(rng.uniform(4, 10)), min(L, 70.0), float(rng.uniform(18, 30))):
                _bike_symbol(b, center, a, float(s), v_edge + sgn * a.bike_width / 2,
                             -1.0 if sgn > 0 else 1.0)
        elif a.edge_line:
            b.line(center, a, s0, L, v_edge - sgn * 0.25, st["edge_width"],
                   label=MapClass.LANE_DIVIDER, attrs={"edge_line": True})
    # --- stop line ---
    if b.sampler is not None:  # clear of the centre line, whatever its width
        v0 = hm + ({"double": off + ch, "single": ch}.get(a.median, 0.0) + 0.05
                   if a.median in ("double", "single") else 0.0)
    else:
        v0 = hm + (0.25 if a.median in ("double_yellow",)
                   else 0.1 if a.median == "single_yellow" else 0.0)
    v1 = v_in_edge
    stop_pts = np.array([_arm_xy(center, a, a.s_stop, v0), _arm_xy(center, a, a.s_stop, v1)])
    sw = a.stop_width
    verts = np.array([_arm_xy(center, a, a.s_stop - sw / 2, v0), _arm_xy(center, a, a.s_stop + sw / 2, v0),
                      _arm_xy(center, a, a.s_stop + sw / 2, v1), _arm_xy(center, a, a.s_stop - sw / 2, v1)])
    lw = float(np.mean(a.entry_widths))
    wheel = (float(a.n[0]), float(a.n[1]), float(a.n @ _arm_xy(center, a, 0.0, hm)), lw)
    b.paint_quad(verts, label=MapClass.STOP_LINE, wheel=wheel)
    b.gt.append((MapClass.STOP_LINE, stop_pts, {"width": round(sw, 3)}))
    # --- zebra crossing ---
    if a.has_crossing:
        bw, bg = st["bar_width"], st["bar_gap"]
        vr, vl = a.v_right + 0.3, a.v_left - 0.3
        period = bw + bg
        n_bars = int(math.floor((vl - vr - bw) / period)) + 1
        span = (n_bars - 1) * period + bw
        v_start = 0.5 * (vr + vl) - span / 2
        s0, s1 = a.s_cross0, a.s_cross1
        verts = np.array([_arm_xy(center, a, s0, v_start), _arm_xy(center, a, s1, v_start),
                          _arm_xy(center, a, s1, v_start + span), _arm_xy(center, a, s0, v_start + span)])
        # the painted decal reaches half a gap past the outer bars, so that its outline never
        # coincides with a bar edge (the box filter multiplies outline and bar coverage)
        m = 0.5 * bg
        paint = np.array([_arm_xy(center, a, s0, v_start - m), _arm_xy(center, a, s1, v_start - m),
                          _arm_xy(center, a, s1, v_start + span + m), _arm_xy(center, a, s0, v_start + span + m)])
        p_anchor = _arm_xy(center, a, 0.0, v_start)
        pattern = (float(a.n[0]), float(a.n[1]), float(a.n @ p_anchor), period, bw)
        wheel = (float(a.n[0]), float(a.n[1]), float(a.n @ _arm_xy(center, a, 0.0, hm)), lw)
        b.paint_quad(paint, label=MapClass.PED_CROSSING, pattern=pattern, wheel=wheel)
        b.gt.append((MapClass.PED_CROSSING, verts.copy(),
                     {"bar_width": bw, "bar_gap": bg, "bars": n_bars}))
        crossings.append(Crossing(a.index, s0, s1, v_start, v_start + span))
    # --- guide arrows in the entry lanes ---
    L_arrow = float(_choice(rng, [3.0, 4.5, 6.0], p=[0.3, 0.5, 0.2]))
    arrow_s = [s_entry0 + float(rng.uniform(3.0, 8.0))]
    min_solid = max(25.0, 22.0 + L_arrow if b.sampler is not None else 0.0)  # room for 2 arrows
    if a.solid_length > min_solid and rng.random() < 0.7:
        arrow_s.append(s_entry0 + float(rng.uniform(22.0, a.solid_length - L_arrow)))
    for s_a in arrow_s:
        for i, turns in enumerate(a.entry_turns):
            if rng.random() < 0.08:
                continue
            vc = edges[i] + a.entry_widths[i] / 2
            for piece in _arrow_pieces(turns, L_arrow):
                # glyph forward = towards the centre (decreasing s); glyph left = travel left
                pts = [(s_a + L_arrow - pa, -pb) for pa, pb in piece]
                verts = np.array([_arm_xy(center, a, ps, vc + pv) for ps, pv in pts])
                b.paint_quad(verts, label=0)
    if b.sampler.chance("road_text") if b.sampler is not None else rng.random() < 0.25:
        i = int(rng.integers(0, len(a.entry_turns)))
        vc = edges[i] + a.entry_widths[i] / 2
        _glyph_block(b, center, a, s_entry0 + float(rng.uniform(10, 20)), vc - 0.6, -1.0)
    if b.sampler is not None and b.sampler.chance("road_text"):
        # a second block in an exit lane, white or in the centre-line colour
        i = int(rng.integers(0, len(a.exit_widths)))
        vc = xedges[i] - a.exit_widths[i] / 2
        _glyph_block(b, center, a, s_exit0 + float(rng.uniform(8, 25)), vc - 0.6, 1.0,
                     color="white" if rng.random() < 0.7 else cc)
    return lanes


def _road_polygon(arms: list[Arm], center: np.ndarray, radius: float):
    """Road surface (kerb to kerb) with rounded curb returns (a morphological closing)."""
    import shapely

    strips = []
    for a in arms:
        L = a.length + radius + 5
        quad = np.array([_arm_xy(center, a, 0.0, a.v_right), _arm_xy(center, a, L, a.v_right),
                         _arm_xy(center, a, L, a.v_left), _arm_xy(center, a, 0.0, a.v_left)])
        strips.append(shapely.Polygon(quad))
    core = shapely.convex_hull(shapely.MultiPoint(
        np.concatenate([np.asarray(s.exterior.coords)[[0, 3]] for s in strips])))
    road = shapely.union_all(strips + [core])
    road = road.buffer(radius, quad_segs=8).buffer(-radius, quad_segs=8)
    # cut the strips' far ends back to the arm lengths (the closing rounded them)
    clip = shapely.union_all([shapely.Polygon(np.array([
        _arm_xy(center, a, -5.0, a.v_right - radius), _arm_xy(center, a, a.length, a.v_right - radius),
        _arm_xy(center, a, a.length, a.v_left + radius), _arm_xy(center, a, -5.0, a.v_left + radius)]))
        for a in arms] + [core.buffer(radius)])
    road = shapely.intersection(road, clip)
    if road.geom_type != "Polygon":
        road = max(road.geoms, key=lambda g: g.area)
    return road


def _distractors(b: _Builder, center, arms: list[Arm], road) -> None:
    """Patches, tyre marks, stains, manholes, ghost lines: ground texture that is not a class."""
    import shapely

    rng = b.rng
    minx, miny, maxx, maxy = road.bounds

    def random_road_point():
        for _ in range(50):
            p = np.array([rng.uniform(minx, maxx), rng.uniform(miny, maxy)])
            if road.contains(shapely.Point(p)) and abs(p[1]) < 4 * max(60.0, p[0]):
                return p
        return None

    # repair patches (darker or lighter asphalt)
    for _ in range(int(rng.integers(2, 9))):
        p = random_road_point()
        if p is None:
            continue
        w, h = rng.uniform(0.8, 5.0, 2)
        ang = rng.uniform(0, math.pi)
        R = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        verts = p + (np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2) @ R.T
        f = float(rng.uniform(0.6, 1.35))
        b.multiply(verts, f * rng.uniform(0.95, 1.05, 3), f * float(rng.uniform(0.8, 1.2)),
                   soft=float(rng.uniform(0.0, 0.08)))
    for a in arms:
        hm = a.half_median
        # tyre marks in the wheel paths before the stop line
        for lane_i, w in enumerate(a.entry_widths):
            if rng.random() < 0.5:
                continue
            vc = hm + sum(a.entry_widths[:lane_i]) + w / 2
            s0 = a.s_stop + float(rng.uniform(0.5, 3.0))
            s1 = s0 + float(rng.uniform(8.0, 35.0))
            f = float(rng.uniform(0.7, 0.92))
            for off in (-0.8, 0.8):
                ww = float(rng.uniform(0.25, 0.5))
                verts = np.array([_arm_xy(center, a, s0, vc + off - ww / 2), _arm_xy(center, a, s1, vc + off - ww / 2),
                                  _arm_xy(center, a, s1, vc + off + ww / 2), _arm_xy(center, a, s0, vc + off + ww / 2)])
                b.multiply(verts, f, float(rng.uniform(0.85, 1.0)), soft=ww / 2)
            # oil stain in the lane centre
            if rng.random() < 0.6:
                c = _arm_xy(center, a, a.s_stop + float(rng.uniform(1.0, 6.0)), vc)
                b.ring(c, 0.0, float(rng.uniform(0.3, 0.9)), kind=DECAL_MULTIPLY,
                       albedo=(rng.uniform(0.55, 0.85),) * 3, rho=float(rng.uniform(0.7, 0.95)),
                       soft=0.3)
        # manhole covers
        for _ in range(int(rng.integers(0, 4))):
            lane_w = a.entry_widths + a.exit_widths
            s = float(rng.uniform(a.s_cross1 + 2, max(min(a.length, 80.0), a.s_cross1 + 2)))
            v = float(rng.uniform(a.v_right + 0.5, a.v_left - 0.5))
            c = _arm_xy(center, a, s, v)
            r = float(rng.uniform(0.32, 0.42))
            g = float(rng.uniform(0.06, 0.2))
            b.ring(c, 0.0, r, kind=DECAL_REPLACE, albedo=(g, g * 0.98, g * 0.95),
                   rho=float(rng.uniform(0.08, 0.3)), retro=0.0)
            b.ring(c, r, r + 0.05, kind=DECAL_REPLACE, albedo=(g * 1.4,) * 3, rho=0.25, retro=0.0)
            del lane_w
        # ghost of a removed line (slightly different shade, not paint)
        if b.sampler is not None:
            if b.sampler.chance("ghost_lines"):
                _repaint_ghosts(b, center, a)
        elif rng.random() < 0.3:
            v = float(rng.uniform(a.v_right + 1.0, a.v_left - 1.0))
            s0 = a.s_stop + float(rng.uniform(2, 20))
            s1 = s0 + float(rng.uniform(10, 40))
            w = 0.2
            verts = np.array([_arm_xy(center, a, s0, v - w), _arm_xy(center, a, s1, v - w),
                              _arm_xy(center, a, s1, v + w), _arm_xy(center, a, s0, v + w)])
            b.multiply(verts, float(rng.uniform(0.75, 1.25)), float(rng.uniform(0.9, 1.2)), soft=0.05)
        # long cracks (thin dark lines), a few per arm
        for _ in range(int(rng.integers(0, 4))):
            s = float(rng.uniform(a.s_cross1, max(min(a.length, 90), a.s_cross1)))
            v = float(rng.uniform(a.v_right, a.v_left))
            ang = float(rng.uniform(0, math.pi))
            L = float(rng.uniform(1.0, 6.0))
            p = _arm_xy(center, a, s, v)
            d = np.array([math.cos(ang), math.sin(ang)])
            nrm = np.array([-d[1], d[0]]) * 0.015
            verts = np.array([p - nrm, p + L * d - nrm, p + L * d + nrm, p + nrm])
            b.multiply(verts, float(rng.uniform(0.4, 0.7)), 1.0)


def _repaint_ghosts(b: _Builder, center, a: Arm) -> None:
    """Traces of removed or moved markings on one arm (randomized scenes): one to three of a
    removed solid line, removed dashes, a moved stop line and moved zebra bars, each a
    multiply decal (a shade darker or lighter in the camera, a little brighter or darker in the
    LiDAR; never a map class)."""
    rng = b.rng
    st = b.style

    def shade():
        return float(rng.uniform(0.75, 1.3)), float(rng.uniform(0.85, 1.4))

    kinds = rng.permutation(4)[: int(rng.integers(1, 4))]
    for k in kinds:
        if k == 0 or k == 1:  # a removed solid line / removed dashes
            v = float(rng.uniform(a.v_right + 1.0, a.v_left - 1.0))
            s0 = a.s_stop + float(rng.uniform(2, 20))
            s1 = s0 + float(rng.uniform(10, 40))
            w = float(rng.uniform(0.1, 0.25))
            verts = np.array([_arm_xy(center, a, s0, v - w), _arm_xy(center, a, s1, v - w),
                              _arm_xy(center, a, s1, v + w), _arm_xy(center, a, s0, v + w)])
            pattern = None
            if k == 1:
                dash, gap = st["dash"]
                p0 = _arm_xy(center, a, s0, 0.0)
                pattern = (float(a.u[0]), float(a.u[1]), float(a.u @ p0), dash + gap, dash)
            f, r = shade()
            b.multiply(verts, f, r, soft=0.05, pattern=pattern)
        elif k == 2:  # the stop line's old position
            s = a.s_stop + a.stop_width + float(rng.uniform(1.0, 6.0))
            w = float(rng.uniform(0.2, 0.5)) / 2
            v0, v1 = a.half_median, a.v_left
            verts = np.array([_arm_xy(center, a, s - w, v0), _arm_xy(center, a, s + w, v0),
                              _arm_xy(center, a, s + w, v1), _arm_xy(center, a, s - w, v1)])
            f, r = shade()
            b.multiply(verts, f, r, soft=0.03)
        elif a.has_crossing:  # zebra bars of an older, shifted crossing
            shift = float(rng.uniform(1.5, 5.0))
            s0, s1 = a.s_cross1 + shift, a.s_cross1 + shift + float(rng.uniform(2.0, 4.0))
            vr, vl = a.v_right + 0.3, a.v_left - 0.3
            verts = np.array([_arm_xy(center, a, s0, vr), _arm_xy(center, a, s1, vr),
                              _arm_xy(center, a, s1, vl), _arm_xy(center, a, s0, vl)])
            bw, bg = float(rng.uniform(0.4, 0.6)), float(rng.uniform(0.4, 0.8))
            p0 = _arm_xy(center, a, 0.0, vr)
            pattern = (float(a.n[0]), float(a.n[1]), float(a.n @ p0), bw + bg, bw)
            f, r = shade()
            b.multiply(verts, f, r, soft=0.03, pattern=pattern)


def _street_furniture(rng, center, arms: list[Arm], road, style: dict, kind: str, *,
                      lamps: list | None = None, sampler=None) -> StaticObjects:
    """Kerbs, medians with green belts, trees, street lights, signal poles, cones, buildings."""
    import shapely

    obj = StaticObjects()
    wide = sampler is not None
    concrete = float(rng.uniform(0.3, 0.5))
    kerb_mat = Material(top=(concrete,) * 3, side=(concrete * 0.9,) * 3, rho=0.35)
    if wide:  # randomized kerbs: any stone tone, bright or dark for the LiDAR, maybe painted
        ka = style["kerb_albedo"]
        top = (ka,) * 3
        if style["kerb_retro"] > 0:  # painted: white or yellow paint
            top = style["white"] if rng.random() < 0.6 else style["yellow"]
        kerb_mat = Material(top=tuple(float(t) for t in top),
                            side=tuple(float(0.9 * t) for t in top),
                            rho=style["kerb_rho"], retro=style["kerb_retro"])
    kerb_h = float(rng.uniform(0.12, 0.2))
    kerb_w = float(rng.uniform(0.15, 0.3))
    # kerbs along the road boundary (simplified: straight runs become one box)
    ring = shapely.LineString(road.exterior.coords).simplify(0.05)
    coords = np.asarray(ring.coords)
    for p, q in zip(coords[:-1], coords[1:]):
        d = q - p
        L = float(np.linalg.norm(d))
        if L < 0.05:
            continue
        if min(np.hypot(*p), np.hypot(*q)) > 260:
            continue
        mid = (p + q) / 2
        nrm = np.array([-d[1], d[0]]) / L
        # outward normal: the side not in the road
        if road.contains(shapely.Point(mid + 0.3 * nrm)):
            nrm = -nrm
        cxy = mid + nrm * kerb_w / 2
        obj.boxes.append((np.r_[cxy, kerb_h / 2], np.array([L / 2 + 0.02, kerb_w / 2, kerb_h / 2]),
                          math.atan2(d[1], d[0]), kerb_mat))
    green = (float(rng.uniform(0.04, 0.09)), float(rng.uniform(0.1, 0.18)), float(rng.uniform(0.03, 0.07)))
    hedge = Material(top=green, side=tuple(g * 0.8 for g in green), rho=float(rng.uniform(0.25, 0.45)),
                     pattern=PATTERN_FOLIAGE)
    trunk = Material(top=(0.12, 0.1, 0.08), side=(0.13, 0.11, 0.09), rho=0.3)
    canopy = Material(top=green, side=tuple(g * 0.9 for g in green), rho=float(rng.uniform(0.2, 0.4)),
                      pattern=PATTERN_FOLIAGE)
    pole_g = float(rng.uniform(0.2, 0.5))
    pole_mat = Material(top=(pole_g,) * 3, side=(pole_g,) * 3, rho=0.4)
    for a in arms:
        # raised median: kerb + green belt from past the stop line to the arm end
        if a.median == "raised":
            s0 = max(a.s_stop, a.s_cross1) + 1.0
            if a.refuge and a.has_crossing:  # on through the crossing: a refuge island
                s0 = a.s_cross0 - float(rng.uniform(0.5, 2.0))
            s1 = a.length
            mid = _arm_xy(center, a, (s0 + s1) / 2, 0.0)
            h = float(rng.uniform(0.25, 1.1))
            obj.boxes.append((np.r_[mid, h / 2], np.array([(s1 - s0) / 2, a.half_median - 0.05, h / 2]),
                              a.heading, hedge if rng.random() < 0.8 else kerb_mat))
        if a.median_island:  # a kerbed island inside the painted median
            s0 = a.s_stop + float(rng.uniform(3.0, 10.0))
            s1 = min(s0 + float(rng.uniform(5.0, 20.0)), a.length)
            h = float(rng.uniform(0.15, 0.25))
            mid = _arm_xy(center, a, (s0 + s1) / 2, 0.0)
            half = np.array([(s1 - s0) / 2, a.half_median - 0.3, h / 2])
            obj.boxes.append((np.r_[mid, h / 2], half, a.heading, kerb_mat))
        if a.bike_width > 0 and rng.random() < 0.5:
            pass  # bike lanes painted only (no separators)
        # trees along the sidewalk on both sides
        sw = style["sidewalk_width"]
        spacing = float(rng.uniform(8.0, 16.0))
        if rng.random() < 0.8:
            for sgn, v_k in ((1, a.v_left), (-1, a.v_right)):
                v = v_k + sgn * (sw * float(rng.uniform(0.4, 0.8)))
                for s in np.arange(a.s_cross1 + float(rng.uniform(2, 8)), a.length, spacing):
                    p = _arm_xy(center, a, float(s), v)
                    if road.distance(shapely.Point(p)) < 0.5:
                        continue
                    h = float(rng.uniform(2.0, 3.5))
                    r = float(rng.uniform(0.1, 0.2))
                    obj.cylinders.append((p, (0.0, h), r, trunk))
                    rc_ = float(rng.uniform(1.3, 3.0))
                    obj.spheres.append((np.r_[p + rng.normal(0, 0.2, 2), h + rc_ * 0.7], rc_, canopy))
        # street lights (randomized scenes light almost every arm: night scenes need lamps)
        if rng.random() < (0.9 if wide else 0.7):
            for s in np.arange(a.s_cross1 + float(rng.uniform(5, 15)), a.length, float(rng.uniform(25, 40))):
                sgn = 1 if rng.random() < 0.5 else -1
                v_k = a.v_left if sgn > 0 else a.v_right
                p = _arm_xy(center, a, float(s), v_k + sgn * 0.6)
                h = float(rng.uniform(8.0, 11.0))
                obj.cylinders.append((p, (0.0, h), 0.09, pole_mat))
                arm_len = float(rng.uniform(1.5, 3.0))
                q = p - sgn * a.n * arm_len / 2
                obj.boxes.append((np.r_[q, h - 0.1], np.array([0.06, arm_len / 2, 0.06]), a.heading, pole_mat))
                if lamps is not None:  # the lamp head under the end of the arm
                    head = p - sgn * a.n * arm_len * 0.95
                    lamps.append(np.array([head[0], head[1], h - 0.25]))
        # signal pole with a mast arm over the entry lanes at the stop line
        if rng.random() < 0.85:
            p = _arm_xy(center, a, a.s_stop + float(rng.uniform(-1.0, 2.0)), a.v_left + 0.8)
            h = float(rng.uniform(5.8, 7.0))
            obj.cylinders.append((p, (0.0, h + 0.5), 0.15, pole_mat))
            arm_len = float(min(sum(a.entry_widths) + 1.0, rng.uniform(5.0, 11.0)))
            q = p - a.n * arm_len / 2
            obj.boxes.append((np.r_[q, h], np.array([0.1, arm_len / 2, 0.1]), a.heading, pole_mat))
            if lamps is not None:  # a luminaire on top of the signal pole, over the kerb
                lamps.append(np.array([p[0], p[1], h + 0.7]))
            dark = Material(top=(0.03, 0.03, 0.03), side=(0.04, 0.04, 0.04), rho=0.1, retro=0.2)
            for k in range(min(3, len(a.entry_widths))):
                hp = p - a.n * (arm_len * (0.4 + 0.25 * k))
                obj.boxes.append((np.r_[hp, h - 0.5], np.array([0.2, 0.6, 0.35]), a.heading, dark))
    # behind the sidewalks: hedge rows and bushes, so the verge is not an empty plain
    for a in arms:
        sw = style["sidewalk_width"]
        for sgn, v_k in ((1, a.v_left), (-1, a.v_right)):
            if rng.random() < 0.55:
                h = float(rng.uniform(0.5, 1.3))
                w = float(rng.uniform(0.6, 1.5))
                v = v_k + sgn * (sw + 0.3 + w / 2)
                s0 = a.s_cross1 + float(rng.uniform(3.0, 10.0))
                while s0 < a.length - 5:
                    L_seg = float(rng.uniform(8.0, 25.0))
                    s1 = min(s0 + L_seg, a.length)
                    mid = _arm_xy(center, a, (s0 + s1) / 2, v)
                    obj.boxes.append((np.r_[mid, h / 2], np.array([(s1 - s0) / 2, w / 2, h / 2]), a.heading, hedge))
                    s0 = s1 + float(rng.uniform(2.0, 8.0))
            for _ in range(int(rng.integers(0, 5))):
                s_b = float(rng.uniform(a.s_cross1 + 3.0, a.length))
                v_b = v_k + sgn * (sw + float(rng.uniform(2.0, 12.0)))
                p = _arm_xy(center, a, s_b, v_b)
                if road.distance(shapely.Point(p)) < 2.0:
                    continue
                r = float(rng.uniform(0.6, 1.6))
                obj.spheres.append((np.r_[p, 0.6 * r], r, canopy))
    # traffic cones near the kerbs
    cone = Material(top=(0.8, 0.25, 0.05), side=(0.75, 0.22, 0.04), upper=(0.85, 0.85, 0.85),
                    z_split=0.45, rho=0.35, retro=1.2)
    for _ in range(int(rng.integers(0, 7))):
        a = arms[int(rng.integers(0, len(arms)))]
        if min(a.length, 60) <= a.s_cross1 + 2:
            continue  # an arm too short to hold a cone beyond its crossing
        s = float(rng.uniform(a.s_cross1 + 2, min(a.length, 60)))
        v = a.v_left - float(rng.uniform(0.4, 1.5)) if rng.random() < 0.5 else a.v_right + float(rng.uniform(0.4, 1.5))
        p = _arm_xy(center, a, s, v)
        obj.cylinders.append((p, (0.0, 0.7), 0.14, cone))
        obj.cylinders.append((p, (0.0, 0.06), 0.22, cone))
    # buildings beyond the sidewalks (not on the road, not near the sensor)
    bmat_g = rng.uniform(0.15, 0.5)
    for _ in range(int(rng.integers(2, 7))):
        for _try in range(20):
            dist = float(rng.uniform(90, 240))
            az = float(rng.uniform(-1.0, 1.0))
            p = np.array([dist * math.cos(az), dist * math.sin(az)])
            w, d = rng.uniform(8, 40, 2)
            yaw = float(rng.uniform(0, math.pi))
            poly = shapely.Polygon(p + (np.array([[-w, -d], [w, -d], [w, d], [-w, d]]) / 2) @ np.array(
                [[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]]))
            if poly.distance(road) > style["sidewalk_width"] + 3.0:
                h = float(np.exp(rng.uniform(math.log(6.0), math.log(35.0))))
                g = float(np.clip(bmat_g * rng.uniform(0.7, 1.3), 0.08, 0.6))
                tint = rng.uniform(0.9, 1.1, 3)
                glass = tuple(float(v) for v in rng.uniform(0.03, 0.12, 3) * np.array([0.9, 1.0, 1.15]))
                mat = Material(top=tuple(g * 0.8 * tint), side=tuple(g * tint), upper=glass,
                               rho=float(rng.uniform(0.2, 0.5)), pattern=PATTERN_WINDOWS,
                               p1=float(rng.uniform(2.9, 3.6)), p2=float(rng.uniform(1.5, 4.0)))
                obj.boxes.append((np.r_[p, h / 2], np.array([w / 2, d / 2, h / 2]), yaw, mat))
                break
    del kind
    return obj


MAP_REGION = (5.0, -35.0, 75.0, 35.0)
"""The annotated region of the ground-truth map, sensor frame (x_min, y_min, x_max, y_max): the
evaluation patch (x 10-70, |y| < 30) with a margin. Paint continues beyond it (so images look
right) and is labelled in label images, but the vector map, like an annotation of the
intersection, stops here."""


def _clip_polyline(pts: np.ndarray, region) -> list[np.ndarray]:
    import shapely

    if len(pts) < 2:
        return []
    g = shapely.LineString(pts).intersection(shapely.box(*region))
    parts = [g] if g.geom_type == "LineString" else list(getattr(g, "geoms", []))
    return [np.asarray(p.coords) for p in parts if p.geom_type == "LineString" and p.length > 0.5]


def layout_vector_map(layout: Layout, ground_z, *, spacing: float = 2.0, region=MAP_REGION) -> VectorMap:
    """The ground-truth map in the sensor frame: polylines clipped to ``region`` (crossings kept
    when their centroid is in it), vertices densified to ``spacing`` metres and lifted onto the
    ground surface (``ground_z(x, y) -> z``)."""
    items = []
    for cls, pts, attrs in layout.gt_elements:
        pts = np.asarray(pts, float)
        if cls == MapClass.PED_CROSSING:
            c = pts.mean(axis=0)
            if region[0] <= c[0] <= region[2] and region[1] <= c[1] <= region[3]:
                items.append((cls, pts, attrs))
        else:
            items += [(cls, part, attrs) for part in _clip_polyline(pts, region)]
    elements = []
    counters: dict[int, int] = {}
    for cls, pts, attrs in items:
        if cls == MapClass.PED_CROSSING:
            dense = pts
        else:
            segs = [pts[:1]]
            for p, q in zip(pts[:-1], pts[1:]):
                n = max(1, int(math.ceil(np.linalg.norm(q - p) / spacing)))
                t = np.linspace(0, 1, n + 1)[1:, None]
                segs.append(p + t * (q - p))
            dense = np.concatenate(segs)
        z = ground_z(dense[:, 0], dense[:, 1])
        k = counters.get(int(cls), 0)
        counters[int(cls)] = k + 1
        name = {1: "div", 2: "stop", 3: "cw"}[int(cls)]
        elements.append(MapElement(int(cls), np.c_[dense, z], element_id=f"{name}_{k:03d}",
                                   attributes=attrs))
    return VectorMap(tuple(elements), frame="virtual_lidar",
                     meta={"source": "irujax.sim", "kind": layout.kind})
