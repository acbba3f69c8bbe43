"""Known changes to a simulated intersection: before / after scenes with the truth of the change.

Map maintenance is tested against real changes: ``change_scene(scene, kind, rng)`` repaints
one marking of a built scene and returns the after scene (the same rig, ground, materials and
traffic model; traffic redrawn, as on another day) with a ``SceneChange`` that says what
changed. The kinds (``CHANGES``) and the map change each makes (``MAP_CHANGE``):

- ``repaint``: a zebra crossing is burnt off and a stop line painted across its entry half,
  at its centre line: ``changed_class`` (ped_crossing -> stop_line);
- ``remove-crossing``: a zebra crossing is burnt off: ``removed`` (ped_crossing);
- ``move-stop-line``: a stop line is moved ``MOVE_STOP_LINE_M`` (1.5 m) back, away from the
  junction: ``moved`` (stop_line);
- ``add-lane``: the widest entry lane of an approach is split by a new solid divider along
  its centre, from the stop line back for up to ``ADD_LANE_LENGTH_M`` (30 m) while it stays
  observable (at least ``MIN_LANE_LENGTH_M``, 6 m): ``added`` (lane_divider).

The marking is drawn at random (``rng``) among the candidates of its class whose centre is
observable (``_in_view``: on the default BEV grid, within ``MAX_RANGE_M`` (60 m) of the pole,
and inside the camera image or within ``LIDAR_NEAR_M`` (30 m) of the pole): a change nobody
looked at cannot be found by any map. (The default rig looks at the near approach; the far
approaches of most junctions lie beyond the grid.) The
truth lists the changed element's geometry before and after (sensor frame) and its ids in
the two ground-truth maps (``Scene.gt_map``, whose ids are renumbered per class).
"""

import copy
import dataclasses
import math

import numpy as np

from irujax.sim import layout as L
from irujax.sim import surface, traffic
from irujax.types import CLASS_NAMES, MapClass, VectorMap

CHANGES: tuple[str, ...] = ("repaint", "remove-crossing", "move-stop-line", "add-lane")
"""The kinds of simulated change."""

MAP_CHANGE = {"repaint": "changed_class", "remove-crossing": "removed",
              "move-stop-line": "moved", "add-lane": "added"}  # fmt: skip
"""The map change (``irujax.changes.CHANGE_KINDS``) each simulated change makes."""

MOVE_STOP_LINE_M = 1.5
ADD_LANE_LENGTH_M = 30.0
MAX_RANGE_M = 60.0
LIDAR_NEAR_M = 30.0
MIN_LANE_LENGTH_M = 6.0


@dataclasses.dataclass(frozen=True)
class SceneChange:
    """The truth of a simulated change.

    Attributes:
      kind: one of ``CHANGES``.
      map_change: the map change it makes (``MAP_CHANGE[kind]``).
      description: one sentence saying what was repainted.
      before, after: the changed marking in the before / after ground truth: ``{"class",
        "element_id", "points"}`` ((P, 2) sensor-frame metres), None where that side has
        none (``add-lane`` has no before, ``remove-crossing`` no after).
    """

    kind: str
    map_change: str
    description: str
    before: dict | None
    after: dict | None

    def to_dict(self) -> dict:
        def side(d):
            if d is None:
                return None
            return {"class": d["class"], "element_id": d["element_id"],
                    "points": np.round(np.asarray(d["points"], float), 4).tolist()}  # fmt: skip

        return {"kind": self.kind, "map_change": self.map_change,
                "description": self.description, "frame": "virtual_lidar",
                "before": side(self.before), "after": side(self.after)}  # fmt: skip


def _in_view(scene, xy: np.ndarray) -> bool:
    """Whether the ground point ``xy`` (sensor frame) is observable: on the default BEV grid
    (``irujax.types.GridSpec()``), within ``MAX_RANGE_M`` of the pole, and seen by the camera
    or within ``LIDAR_NEAR_M`` of the pole (where the LiDAR's ground rings are dense)."""
    from irujax.types import GridSpec

    g = GridSpec()
    x, y = float(xy[0]), float(xy[1])
    if not (g.x_min + 1 <= x <= g.x_max - 1 and g.y_min + 1 <= y <= g.y_max - 1):
        return False
    if math.hypot(x, y) > MAX_RANGE_M:
        return False
    if math.hypot(x, y) <= LIDAR_NEAR_M:
        return True
    p = np.array([x, y, float(scene.ground_z(x, y)), 1.0])
    c = scene.camera.T_cam_lidar @ p
    if c[2] <= 0.5:
        return False
    u, v, w = scene.camera.K @ c[:3]
    W, H = scene.camera.image_size
    return 0.02 * W <= u / w <= 0.98 * W and 0.02 * H <= v / w <= 0.98 * H


def _decal_of(layout: L.Layout, cls: int, pts: np.ndarray) -> int:
    """Index of the paint decal of class ``cls`` whose polygon holds the centre of ``pts``."""
    from matplotlib.path import Path as MplPath

    c = np.asarray(pts, float).mean(axis=0)
    for k, d in enumerate(layout.decals):
        if d.kind == L.DECAL_PAINT and d.label == cls and d.verts is not None:
            if MplPath(d.verts).contains_point(c):
                return k
    raise ValueError(f"no {CLASS_NAMES[cls]} decal holds {c}")


def _copy_layout(layout: L.Layout) -> L.Layout:
    return dataclasses.replace(layout, decals=list(layout.decals),
                               gt_elements=list(layout.gt_elements),
                               arms=[copy.copy(a) for a in layout.arms])  # fmt: skip


def _arm_of(layout: L.Layout, xy: np.ndarray) -> L.Arm:
    """The arm whose axis direction points closest to ``xy`` from the centre."""
    d = np.asarray(xy, float) - layout.center
    return max(layout.arms, key=lambda a: float(a.u @ d) / (np.linalg.norm(d) + 1e-9))


def _element_id(gt: VectorMap, cls: int, pts: np.ndarray) -> str | None:
    """The id of the ground-truth element of class ``cls`` nearest to ``pts``'s centre."""
    c = np.asarray(pts, float).mean(axis=0)
    best = None
    for e in gt.elements:
        if int(e.cls) == cls:
            d = float(np.linalg.norm(e.xy.mean(axis=0) - c))
            if best is None or d < best[0]:
                best = (d, e.element_id)
    return None if best is None else best[1]


def candidates(scene, kind: str) -> list[int]:
    """Indices into ``scene.layout.gt_elements`` of the markings ``kind`` may change."""
    cls = {"repaint": MapClass.PED_CROSSING, "remove-crossing": MapClass.PED_CROSSING,
           "move-stop-line": MapClass.STOP_LINE, "add-lane": MapClass.STOP_LINE}[kind]  # fmt: skip
    out = []
    for k, (c, pts, _) in enumerate(scene.layout.gt_elements):
        if int(c) != int(cls) or not _in_view(scene, np.asarray(pts, float).mean(axis=0)):
            continue
        if kind == "add-lane":  # at least half of the new divider must be in view too
            a = _arm_of(scene.layout, np.asarray(pts, float).mean(axis=0))
            lane = _widest_entry_lane(scene.layout, a)
            if lane is None:
                continue
            if _lane_run(scene, a, lane)[1] - _lane_run(scene, a, lane)[0] < MIN_LANE_LENGTH_M:
                continue
        out.append(k)
    return out


def _lane_run(scene, arm: L.Arm, lane) -> tuple[float, float]:
    """``(s0, s1)`` of a new divider along ``lane``: from behind the stop line outwards for at
    most ``ADD_LANE_LENGTH_M``, as far as it stays observable (1 m steps)."""
    s0 = arm.s_stop + arm.stop_width / 2
    s1 = s0
    for s in np.arange(s0 + 1.0, min(s0 + ADD_LANE_LENGTH_M, arm.length) + 1e-9, 1.0):
        if not _in_view(scene, scene.layout.to_xy(arm.index, s, lane.v)):
            break
        s1 = float(s)
    return s0, s1


def _widest_entry_lane(layout: L.Layout, arm: L.Arm):
    lanes = [ln for ln in layout.lanes if ln.arm == arm.index and ln.entry and not ln.bike]
    return max(lanes, key=lambda ln: ln.width) if lanes else None


def change_scene(scene, kind: str, rng: np.random.Generator, *, frames: int | None = None,
                 busy: float | None = None) -> tuple:  # fmt: skip
    """``(after_scene, SceneChange)``: ``scene`` with one marking changed (module docstring).

    The after scene has ``frames`` frames (default the before scene's) of traffic redrawn from
    ``rng`` with ``busy`` (default the before scene's parameter).

    Raises:
      ValueError: an unknown kind, or the scene has no marking of the needed class in view.
    """
    if kind not in CHANGES:
        raise ValueError(f"unknown change {kind!r}; known: {', '.join(CHANGES)}")
    cands = candidates(scene, kind)
    if not cands:
        raise ValueError(f"scene {scene.name} has no marking in view that {kind!r} can change")
    target = int(cands[int(rng.integers(0, len(cands)))])
    lay = _copy_layout(scene.layout)
    cls, pts, attrs = lay.gt_elements[target]
    pts = np.asarray(pts, float)
    before = {"class": CLASS_NAMES[int(cls)], "points": pts.copy(),
              "element_id": _element_id(scene.gt_map, int(cls), pts)}  # fmt: skip
    after = None
    b = L._Builder(rng, lay.style)
    arm = _arm_of(lay, pts.mean(axis=0))
    if kind in ("remove-crossing", "repaint"):
        del lay.decals[_decal_of(lay, int(cls), pts)]
        del lay.gt_elements[target]
        description = f"crossing on approach {arm.index} burnt off"
        if kind == "repaint":
            s_c = 0.5 * (arm.s_cross0 + arm.s_cross1)
            hw = arm.stop_width / 2
            v0, v1 = arm.half_median, arm.v_left
            verts = np.array([lay.to_xy(arm.index, s_c - hw, v0), lay.to_xy(arm.index, s_c + hw, v0),
                              lay.to_xy(arm.index, s_c + hw, v1), lay.to_xy(arm.index, s_c - hw, v1)])
            b.paint_quad(verts, label=MapClass.STOP_LINE)
            line = np.array([lay.to_xy(arm.index, s_c, v0), lay.to_xy(arm.index, s_c, v1)])
            b.gt.append((MapClass.STOP_LINE, line, {"width": round(arm.stop_width, 3)}))
            description += ", a stop line painted across its entry half"
            after = {"class": CLASS_NAMES[int(MapClass.STOP_LINE)], "points": line}
    elif kind == "move-stop-line":
        k = _decal_of(lay, int(cls), pts)
        shift = MOVE_STOP_LINE_M * arm.u
        lay.decals[k] = dataclasses.replace(lay.decals[k], verts=lay.decals[k].verts + shift)
        lay.gt_elements[target] = (cls, pts + shift, attrs)
        description = f"stop line on approach {arm.index} moved {MOVE_STOP_LINE_M:g} m back"
        after = {"class": before["class"], "points": pts + shift}
    else:  # add-lane
        lane = _widest_entry_lane(lay, arm)
        s0, s1 = _lane_run(scene, arm, lane)
        b.line(lay.center, arm, s0, s1, lane.v, lay.style["divider_width"],
               label=MapClass.LANE_DIVIDER)
        description = (f"entry lane of approach {arm.index} ({lane.width:.2f} m) split by a new "
                       f"solid divider over {s1 - s0:.0f} m")  # fmt: skip
        after = {"class": CLASS_NAMES[int(MapClass.LANE_DIVIDER)], "points": b.gt[-1][1]}
        before = None
    lay.decals.extend(b.decals)
    lay.gt_elements.extend(b.gt)
    after_scene = rebuild(scene, lay, rng, frames=frames, busy=busy)
    if after is not None:
        code = {"lane_divider": MapClass.LANE_DIVIDER, "stop_line": MapClass.STOP_LINE,
                "ped_crossing": MapClass.PED_CROSSING}[after["class"]]  # fmt: skip
        after["element_id"] = _element_id(after_scene.gt_map, int(code), after["points"])
    return after_scene, SceneChange(kind, MAP_CHANGE[kind], description, before, after)


def rebuild(scene, layout: L.Layout, rng: np.random.Generator, *, frames: int | None = None,
            busy: float | None = None):  # fmt: skip
    """``scene`` with ``layout``'s paint and ground truth and traffic redrawn from ``rng``."""
    frames = frames or scene.num_frames
    tables = surface.build_tables(layout.decals, layout.road_polygon, scene.materials)
    gt = L.layout_vector_map(layout, scene.ground_z)
    gt = VectorMap(gt.elements, frame=gt.frame, meta={**dict(scene.gt_map.meta), **dict(gt.meta)})
    plan = traffic.simulate_traffic(rng, layout, frames,
                                    busy=scene.params.busy if busy is None else busy)  # fmt: skip
    return dataclasses.replace(scene, layout=layout, tables=tables, gt_map=gt, traffic=plan,
                               num_frames=frames)  # fmt: skip


def retraffic(scene, rng: np.random.Generator, *, frames: int | None = None,
              busy: float | None = None):  # fmt: skip
    """The unchanged scene on another day: traffic redrawn (``frames``, ``busy``)."""
    return rebuild(scene, scene.layout, rng, frames=frames, busy=busy)


def bad_weather(scene, rng: np.random.Generator):
    """``scene`` under an overcast sky with haze (visibility 150-400 m) and a wet road (the
    LiDAR's ground returns weakened by a water film of wetness 0.5-0.9)."""
    lt = scene.lighting
    sky = float(rng.uniform(0.5, 0.8))
    lighting = dataclasses.replace(
        lt, sun_rgb=np.zeros(3), sky_rgb=sky * np.array([0.97, 1.0, 1.03]),
        zenith_rgb=sky * np.array([0.9, 0.92, 0.95]), horizon_rgb=sky * np.array([1.1, 1.1, 1.12]),
        haze_distance=float(rng.uniform(150.0, 400.0)) / 3.0, cloudiness=1.0, weather="overcast")
    lidar = dataclasses.replace(scene.lidar, wetness=float(rng.uniform(0.5, 0.9)))
    return dataclasses.replace(scene, lighting=lighting, lidar=lidar)
