"""Traffic: vehicles along lane centre lines, queues at red lights, pedestrians on crossings.

Host-side NumPy, simulated once per sequence at 10 Hz after a warm-up, deterministic from the
scene's generator. A fixed-time signal plan gives each arm's entry movements green / red
(main road and cross road alternate; pedestrians cross an arm while its traffic is red).
Vehicles spawn at the far end of entry lanes (Poisson arrivals), follow the lane with the
intelligent driver model (IDM) behind their leader and in front of a red stop line, then take
a Bézier curve through the junction to an exit lane of the arm their turn leads to. So at any
moment some vehicles move (they un-occlude the road from frame to frame) and some stand in
queues (they hide the stop line and the lanes behind it for many frames).

``frame_primitives(i)`` gives frame ``i``'s boxes (vehicle bodies and cabins) and cylinders
(pedestrians, riders) with materials, placed on the ground surface.
"""

import dataclasses
import math

import numpy as np

from irujax.sim.layout import PATTERN_GLASS, PATTERN_VEHICLE, Layout, Material, turn_target

# (length, width, height) ranges and cabin layout per class
VEHICLE_CLASSES = {
    "car": dict(l=(3.9, 4.9), w=(1.7, 1.9), h=(1.4, 1.55), p=0.5, cabin=True),
    "suv": dict(l=(4.5, 5.0), w=(1.8, 2.0), h=(1.65, 1.85), p=0.2, cabin=True),
    "van": dict(l=(4.8, 5.4), w=(1.8, 2.0), h=(1.9, 2.2), p=0.08, cabin=False),
    "bus": dict(l=(10.0, 12.0), w=(2.45, 2.55), h=(3.0, 3.3), p=0.06, cabin=False),
    "truck": dict(l=(6.0, 9.0), w=(2.3, 2.5), h=(2.8, 3.5), p=0.06, cabin=False),
    "tricycle": dict(l=(2.6, 3.0), w=(1.1, 1.3), h=(1.5, 1.7), p=0.04, cabin=False),
    "scooter": dict(l=(1.6, 1.9), w=(0.55, 0.7), h=(1.0, 1.2), p=0.06, cabin=False),
}

_BODY_COLOURS = [
    ((0.75, 0.75, 0.75), 0.28),  # white
    ((0.03, 0.03, 0.03), 0.22),  # black
    ((0.4, 0.41, 0.43), 0.2),  # silver / grey
    ((0.2, 0.2, 0.21), 0.08),  # dark grey
    ((0.45, 0.05, 0.04), 0.06),  # red
    ((0.05, 0.12, 0.35), 0.06),  # blue
    ((0.7, 0.55, 0.1), 0.05),  # taxi yellow
    ((0.1, 0.25, 0.12), 0.05),  # green
]
_GLASS = (0.02, 0.025, 0.03)


@dataclasses.dataclass
class Path:
    """A polyline with arc-length parametrisation (sensor frame, xy)."""

    points: np.ndarray  # (P, 2)
    s_stop: float  # arc length of the stop line (entry paths), else -inf

    def __post_init__(self):
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.cum = np.r_[0.0, np.cumsum(seg)]

    @property
    def length(self) -> float:
        return float(self.cum[-1])

    def at(self, s: np.ndarray):
        """Positions (n, 2) and headings (n,) at arc lengths ``s`` (clamped)."""
        s = np.clip(np.asarray(s, float), 0.0, self.length)
        i = np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.points) - 2)
        t = (s - self.cum[i]) / np.maximum(self.cum[i + 1] - self.cum[i], 1e-9)
        p = self.points[i] + t[:, None] * (self.points[i + 1] - self.points[i])
        d = self.points[i + 1] - self.points[i]
        return p, np.arctan2(d[:, 1], d[:, 0])


@dataclasses.dataclass
class Agent:
    kind: str
    dims: tuple[float, float, float]  # l, w, h
    material: Material
    cabin_material: Material | None
    path_id: int
    lane_key: tuple[int, int]  # (arm, lane index) of the entry lane; (-1, k) for pedestrians
    s: np.ndarray  # (F,) arc length per output frame, NaN when absent
    lateral: float = 0.0


@dataclasses.dataclass
class TrafficPlan:
    """Agents with per-frame positions along their paths."""

    paths: list[Path]
    agents: list[Agent]
    num_frames: int
    dt: float
    green_main: np.ndarray  # (F,) bool: main-road phase green at each frame


def _bezier(p0, t0, p3, t3, n=16):
    L = np.linalg.norm(p3 - p0)
    p1 = p0 + t0 * L * 0.45
    p2 = p3 - t3 * L * 0.45
    u = np.linspace(0, 1, n)[:, None]
    return ((1 - u) ** 3) * p0 + 3 * ((1 - u) ** 2) * u * p1 + 3 * (1 - u) * u * u * p2 + u**3 * p3


def _turn_target(layout: Layout, arm: int, turn: str) -> int | None:
    """The exit arm a movement leads to (None if the junction has no such arm)."""
    return turn_target(layout.arms, arm, turn)


def _route(layout: Layout, lane_in, lane_out) -> Path:
    a = layout.arms[lane_in.arm]
    b = layout.arms[lane_out.arm]
    far = layout.to_xy(a.index, a.length, lane_in.v)
    p0 = layout.to_xy(a.index, a.s_cross0 - 0.5, lane_in.v)
    s_stop_pt = layout.to_xy(a.index, a.s_stop + a.stop_width / 2 + 0.3, lane_in.v)
    p3 = layout.to_xy(b.index, b.s_cross0 - 0.5, lane_out.v)
    end = layout.to_xy(b.index, b.length, lane_out.v)
    curve = _bezier(p0, -a.u, p3, b.u)
    pts = np.vstack([far, s_stop_pt, curve, end])
    path = Path(pts, 0.0)
    path.s_stop = float(np.linalg.norm(s_stop_pt - far))
    return path


def _material_for(rng, kind: str) -> tuple[Material, Material | None]:
    cols, ps = zip(*_BODY_COLOURS)
    body = np.array(cols[int(rng.choice(len(cols), p=np.array(ps) / sum(ps)))]) * rng.uniform(0.85, 1.15)
    body = tuple(float(c) for c in np.clip(body, 0, 0.9))
    rho = float(np.clip(np.mean(body) * 0.8 + rng.uniform(0.03, 0.15), 0.04, 0.6))
    V = PATTERN_VEHICLE
    if kind in ("car", "suv"):
        low = Material(top=body, side=body, rho=rho, pattern=V)
        cabin = Material(top=body, side=_GLASS, rho=0.05, retro=0.0, pattern=PATTERN_GLASS)
        return low, cabin
    if kind == "bus":
        side = tuple(float(c) for c in np.clip(np.array(body) + 0.2, 0, 0.9))
        return Material(top=(0.6, 0.6, 0.6), side=side, upper=_GLASS, z_split=1.1, rho=rho,
                        rho_upper=0.05, pattern=V), None
    if kind == "truck":
        return Material(top=body, side=body, upper=body, rho=rho, pattern=V), None
    if kind in ("van", "tricycle"):
        return Material(top=body, side=body, upper=_GLASS, z_split=1.1 if kind == "van" else 0.9,
                        rho=rho, rho_upper=0.05, pattern=V), None
    return Material(top=body, side=body, rho=rho, pattern=V), None  # scooter


def _ped_material(rng) -> Material:
    c = tuple(float(x) for x in rng.uniform(0.03, 0.5, 3))
    return Material(top=(0.05, 0.04, 0.03), side=c, upper=tuple(float(x) for x in rng.uniform(0.03, 0.6, 3)),
                    z_split=0.85, rho=float(rng.uniform(0.1, 0.5)))


def simulate_traffic(rng: np.random.Generator, layout: Layout, num_frames: int, *,
                     dt: float = 0.1, busy: float | None = None, warmup: float = 90.0) -> TrafficPlan:
    """Traffic for ``num_frames`` frames at ``dt`` seconds (after ``warmup`` seconds).

    ``busy`` in [0, 1] scales arrival rates (drawn when None: most scenes are busy).
    """
    if busy is None:
        busy = float(rng.choice([0.2, 0.5, 0.8, 1.0], p=[0.15, 0.3, 0.35, 0.2]))
    cycle_main = float(rng.uniform(25, 50))
    cycle_cross = float(rng.uniform(20, 40))
    cycle = cycle_main + cycle_cross + 6.0
    phase0 = float(rng.uniform(0, cycle))

    def green(arm_idx: int, t: np.ndarray) -> np.ndarray:
        main = arm_idx in _main_arms(layout)
        tau = (t + phase0) % cycle
        g_main = tau < cycle_main
        g_cross = (tau >= cycle_main + 3.0) & (tau < cycle_main + 3.0 + cycle_cross)
        return g_main if main else g_cross

    lanes_in = [(k, ln) for k, ln in enumerate(layout.lanes) if ln.entry]
    exits: dict[int, list] = {}
    for ln in layout.lanes:
        if not ln.entry:
            exits.setdefault(ln.arm, []).append(ln)
    paths: list[Path] = []
    lane_routes: dict[int, list[int]] = {}
    for k, ln in lanes_in:
        routes = []
        for turn in ln.turns or ("through",):
            b = _turn_target(layout, ln.arm, turn)
            if b is None or b not in exits:
                continue
            outs = [e for e in exits[b] if e.bike == ln.bike]
            if not outs:
                continue
            # left turns take the innermost exit lane, right turns the outermost
            out = outs[0] if turn == "left" else outs[-1] if turn == "right" else outs[int(rng.integers(0, len(outs)))]
            paths.append(_route(layout, ln, out))
            routes.append(len(paths) - 1)
        if routes:
            lane_routes[k] = routes

    n_steps = int(round(warmup / dt)) + num_frames
    t_abs = (np.arange(n_steps) - int(round(warmup / dt))) * dt
    agents: list[Agent] = []
    vmax = float(rng.uniform(9.0, 14.0))
    for k, ln in lanes_in:
        if k not in lane_routes:
            continue
        rate = busy * (0.04 if ln.bike else 0.085) * float(rng.uniform(0.5, 1.3))  # veh/s
        arrivals = []
        t = float(rng.exponential(1 / max(rate, 1e-6)))
        while t < n_steps * dt:
            arrivals.append(t)
            t += float(rng.exponential(1 / max(rate, 1e-6))) + 1.0
        pos = []  # (agent, s array over all steps)
        lane_agents: list[dict] = []
        for ta in arrivals:
            if ln.bike:
                kind = "scooter" if rng.random() < 0.7 else "tricycle"
            else:
                names = [c for c in VEHICLE_CLASSES if c not in ("scooter",)]
                ps = np.array([VEHICLE_CLASSES[c]["p"] for c in names])
                kind = names[int(rng.choice(len(names), p=ps / ps.sum()))]
            spec = VEHICLE_CLASSES[kind]
            dims = (float(rng.uniform(*spec["l"])), float(rng.uniform(*spec["w"])), float(rng.uniform(*spec["h"])))
            mat, cab = _material_for(rng, kind)
            route = lane_routes[k][int(rng.integers(0, len(lane_routes[k])))]
            lane_agents.append(dict(t0=ta, kind=kind, dims=dims, mat=mat, cab=cab, route=route,
                                    v0=vmax * float(rng.uniform(0.8, 1.1)) * (0.5 if ln.bike else 1.0)))
        # IDM along the lane (shared entry geometry: arc length along the entry is the same
        # for every route of the lane up to the stop line)
        n = len(lane_agents)
        lengths = np.array([paths[ag["route"]].length for ag in lane_agents])
        s = np.full(n, np.nan)
        v = np.zeros(n)
        S = np.full((n, n_steps), np.nan)
        a_max, b_comf, T_head, s0 = 1.5, 2.0, 1.4, 2.0
        for step in range(n_steps):
            tt = t_abs[step] + warmup
            g = bool(green(ln.arm, np.array([t_abs[step]]))[0])
            for i, ag in enumerate(lane_agents):
                if ag["t0"] > tt:
                    break  # later arrivals have not come yet
                if np.isnan(s[i]):
                    if tt >= ag["t0"] and (i == 0 or not np.isnan(s[i - 1])):
                        # enter if there is room behind the previous vehicle
                        if i == 0 or s[i - 1] - lane_agents[i - 1]["dims"][0] > 6.0:
                            s[i] = 0.0
                            v[i] = ag["v0"] * 0.8
                    continue
                path = paths[ag["route"]]
                if s[i] > path.length:
                    continue
                gap, v_lead = 1e9, v[i]
                # leader: the nearest earlier vehicle still on its path (no overtaking in a
                # lane); past the stop line only one on the same route
                for j in range(i - 1, max(-1, i - 6), -1):
                    if np.isnan(s[j]) or s[j] > lengths[j]:
                        continue
                    if s[j] > s[i] and (s[i] < path.s_stop + 5 or lane_agents[j]["route"] == ag["route"]):
                        gap = s[j] - s[i] - 0.5 * (lane_agents[j]["dims"][0] + ag["dims"][0])
                        v_lead = v[j]
                    break
                if not g and s[i] < path.s_stop - 0.5 * ag["dims"][0]:
                    stop_gap = path.s_stop - s[i] - 0.5 * ag["dims"][0]
                    # stop if it can still stop comfortably
                    if v[i] ** 2 / (2 * b_comf * 1.5) < stop_gap + 1.0:
                        if stop_gap < gap:
                            gap, v_lead = stop_gap, 0.0
                v0 = ag["v0"]
                ds = s0 + max(0.0, v[i] * T_head + v[i] * (v[i] - v_lead) / (2 * math.sqrt(a_max * b_comf)))
                acc = a_max * (1 - (v[i] / v0) ** 4 - (ds / max(gap, 0.1)) ** 2)
                acc = max(acc, -6.0)
                v[i] = max(0.0, v[i] + acc * dt)
                s[i] = s[i] + v[i] * dt
            S[:, step] = s
        for i, ag in enumerate(lane_agents):
            track = S[i, -num_frames:].copy()
            track[track > paths[ag["route"]].length] = np.nan
            if np.all(np.isnan(track)):
                continue
            agents.append(Agent(ag["kind"], ag["dims"], ag["mat"], ag["cab"], ag["route"], (ln.arm, k),
                                track))
        del pos
    # pedestrians: cross an arm while its traffic is red; a few wait at the kerb
    for ci, cr in enumerate(layout.crossings):
        arm = layout.arms[cr.arm]
        rate = busy * 0.12 * float(rng.uniform(0.3, 1.5))
        t = float(rng.exponential(1 / max(rate, 1e-6)))
        while t < n_steps * dt:
            speed = float(rng.uniform(1.1, 1.6))
            sgn = 1 if rng.random() < 0.5 else -1
            s_off = float(rng.uniform(cr.s0 + 0.4, cr.s1 - 0.4))
            v_a, v_b = (cr.v0 - 1.0, cr.v1 + 1.0) if sgn > 0 else (cr.v1 + 1.0, cr.v0 - 1.0)
            pts = np.array([layout.to_xy(arm.index, s_off, v_a), layout.to_xy(arm.index, s_off, v_b)])
            path = Path(pts, -math.inf)
            paths.append(path)
            steps = np.arange(n_steps)
            start = int(t / dt)
            # wait at the kerb until the arm's traffic is red
            red = ~green(arm.index, t_abs)
            go = start + int(np.argmax(red[start:])) if np.any(red[start:]) else n_steps
            s_track = np.full(n_steps, np.nan)
            s_track[start:go] = 0.0
            walk = steps[go:]
            s_track[go:] = (walk - go) * dt * speed
            s_track[s_track > path.length] = np.nan
            track = s_track[-num_frames:]
            if not np.all(np.isnan(track)):
                h = float(rng.uniform(1.5, 1.85))
                agents.append(Agent("pedestrian", (0.5, 0.5, h), _ped_material(rng), None, len(paths) - 1,
                                    (-1, ci), track, lateral=float(rng.normal(0, 0.3))))
            t += float(rng.exponential(1 / max(rate, 1e-6))) + 0.5
    green_main = green(_main_arms(layout)[0], t_abs[-num_frames:])
    return TrafficPlan(paths, agents, num_frames, dt, green_main)


def _main_arms(layout: Layout) -> list[int]:
    a0 = layout.arms[0]
    out = [0]
    for b in layout.arms[1:]:
        if abs(((b.heading - a0.heading) % (2 * math.pi)) - math.pi) < math.radians(30):
            out.append(b.index)
    return out


def frame_primitives(plan: TrafficPlan, frame: int, ground_z):
    """Boxes ``(centre, half, yaw, material)`` and cylinders ``(xy, (z0, z1), r, material)`` of
    the agents present at ``frame`` (``ground_z(x, y)`` places them on the ground)."""
    boxes, cyls = [], []
    for ag in plan.agents:
        s = ag.s[frame]
        if np.isnan(s):
            continue
        path = plan.paths[ag.path_id]
        p, yaw = path.at(np.array([s]))
        p, yaw = p[0], float(yaw[0])
        if ag.kind == "pedestrian":
            nrm = np.array([-math.sin(yaw), math.cos(yaw)])
            xy = p + ag.lateral * nrm
            z = float(ground_z(np.array([xy[0]]), np.array([xy[1]]))[0])
            h = ag.dims[2]
            cyls.append((xy, (z, z + 0.86 * h), 0.22, ag.material))
            cyls.append((xy, (z + 0.86 * h, z + h), 0.11, ag.material))
            continue
        l, w, h = ag.dims
        z = float(ground_z(np.array([p[0]]), np.array([p[1]]))[0])
        if ag.kind in ("scooter",):
            boxes.append((np.r_[p, z + 0.45], np.array([l / 2, w / 2, 0.45]), yaw, ag.material))
            cyls.append((p, (z + 0.9, z + 1.65), 0.22, Material(top=(0.05,) * 3, side=(0.2, 0.2, 0.25), rho=0.3)))
            continue
        if ag.cabin_material is not None:
            hb = 0.55 * h
            boxes.append((np.r_[p, z + 0.12 + hb / 2], np.array([l / 2, w / 2, hb / 2]), yaw, ag.material))
            hc = h - 0.12 - hb
            fwd = np.array([math.cos(yaw), math.sin(yaw)])
            cc = p - 0.08 * l * fwd
            boxes.append((np.r_[cc, z + 0.12 + hb + hc / 2], np.array([0.27 * l, 0.45 * w, hc / 2]), yaw,
                          ag.cabin_material))
        elif ag.kind == "truck":
            fwd = np.array([math.cos(yaw), math.sin(yaw)])
            cab_l = 1.8
            cab = p + fwd * (l / 2 - cab_l / 2)
            boxes.append((np.r_[cab, z + 0.2 + (h * 0.8) / 2], np.array([cab_l / 2, w / 2, h * 0.4]), yaw,
                          Material(top=ag.material.top, side=ag.material.side, upper=_GLASS, z_split=1.5,
                                   rho=ag.material.rho, rho_upper=0.05, pattern=PATTERN_VEHICLE)))
            box_c = p - fwd * (cab_l / 2 + 0.1)
            boxes.append((np.r_[box_c, z + 0.5 + (h - 0.5) / 2], np.array([(l - cab_l - 0.2) / 2, w / 2, (h - 0.5) / 2]),
                          yaw, Material(top=(0.7, 0.7, 0.7), side=(0.65, 0.65, 0.62), rho=0.45)))
        else:
            boxes.append((np.r_[p, z + 0.1 + (h - 0.1) / 2], np.array([l / 2, w / 2, (h - 0.1) / 2]), yaw, ag.material))
    return boxes, cyls
