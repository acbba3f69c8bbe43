"""Frame rendering: camera image + label image + LiDAR cloud of one scene at one instant.

``Renderer(scene)`` does the per-sequence work once, lazily per sensor (static camera render,
auto exposure and a noise tile; static LiDAR hits and their surface samples) and
``renderer.frame(i)`` produces frame ``i``; ``render_frame(scene, i)`` does the same with a
renderer cached per scene. The dense programs are jitted once at module level and take every
array as an argument, so scenes with the same (bucketed) shapes share compiled code.

LiDAR frame: rays from the beam table (re-jittered per frame when the scene asks for it) are
cast against the movers (and, with jitter, the static world again); the nearest hit wins. Per
return: reflectivity (ground: the box-filtered surface over the beam spot; objects: their
material) -> calibrated intensity, detection probability, range noise, random drop, crop to
x >= 0 and the ±50° field of view, quantisation to k/255.

Randomized scenes (``SceneParams.randomize``) add, behind arguments that default to None so
that the default programs trace exactly as before: street lamps and a wet road in the static
camera render, lamps on the movers, motion blur, a burned-in timestamp (host side), and a
LiDAR whose intensity follows its own curve (``lidar_returns_wide``), whose field of view is
its own, and whose rays are padded to ``RAY_BUCKET`` multiples.
"""

import dataclasses
import functools
import math
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from irujax.sim import camera as cam
from irujax.sim import lidar as lidar_mod
from irujax.sim import raycast as rc
from irujax.sim import surface
from irujax.sim import traffic as traffic_mod
from irujax.sim.layout import MATERIAL_COLUMNS
from irujax.sim.scene import Scene


@dataclasses.dataclass(frozen=True, eq=False)
class FrameOutput:
    """One rendered frame.

    Attributes:
      image: (H, W, 3) uint8 RGB.
      label: (H, W) uint8 class ids (``MapClass``), map-class paint only.
      points: (N, 3) float32 LiDAR points in the virtual-LiDAR frame.
      intensity: (N,) float32 in [0, 1], multiples of 1/255 (a randomized LiDAR's may be
        continuous, ``LidarSpec.quantized``).
      point_class: (N,) uint8 map class of the paint under the beam spot (0 elsewhere).
      point_ground: (N,) bool, the return came from the ground surface.
      point_road: (N,) bool, a ground return on the road (kerb to kerb).
      camera_occlusion: fraction of road pixels (static ground view) hidden by movers.
      lidar_occlusion: fraction of road rays 15-65 m whose ground is hidden by movers.
      overflow: tiles whose mover candidate lists overflowed (0 normally).
    """

    image: np.ndarray | None
    label: np.ndarray | None
    points: np.ndarray | None
    intensity: np.ndarray | None
    point_class: np.ndarray | None
    point_ground: np.ndarray | None
    point_road: np.ndarray | None
    camera_occlusion: float
    lidar_occlusion: float
    overflow: int


def mover_arrays(boxes, cyls, cap_b: int, cap_c: int):
    """Device primitives + material rows of one frame's movers, padded to capacities."""
    nb, nc = len(boxes), len(cyls)
    if nb > cap_b or nc > cap_c:
        raise ValueError(f"movers exceed capacity ({nb}/{cap_b} boxes, {nc}/{cap_c} cylinders)")
    prims = rc.Prims(
        rc.make_boxes([b[0] for b in boxes] or np.zeros((0, 3)), [b[1] for b in boxes] or np.zeros((0, 3)),
                      [b[2] for b in boxes] or np.zeros(0), capacity=cap_b),
        rc.make_cylinders([c[0] for c in cyls] or np.zeros((0, 2)), [c[1] for c in cyls] or np.zeros((0, 2)),
                          [c[2] for c in cyls] or np.zeros(0), capacity=cap_c),
        rc.Spheres(jnp.zeros((1, 3)), jnp.ones((1,)), jnp.zeros((1,), bool)),
    )
    bm = np.zeros((cap_b, MATERIAL_COLUMNS), np.float32)
    for i, b in enumerate(boxes):
        bm[i] = b[3].row()
    cm = np.zeros((cap_c, MATERIAL_COLUMNS), np.float32)
    for i, c in enumerate(cyls):
        cm[i] = c[3].row()
    return prims, jnp.asarray(bm), jnp.asarray(cm)


def _interp_plan(plan: traffic_mod.TrafficPlan, f: float) -> traffic_mod.TrafficPlan:
    """The plan's agents at fractional frame ``f`` (linear in arc length)."""
    i0 = int(math.floor(f))
    i1 = min(i0 + 1, plan.num_frames - 1)
    w = f - i0
    agents = []
    for ag in plan.agents:
        s0, s1 = ag.s[i0], ag.s[i1]
        s = s0 if np.isnan(s1) else (s1 if np.isnan(s0) else (1 - w) * s0 + w * s1)
        agents.append(dataclasses.replace(ag, s=np.array([s])))
    return traffic_mod.TrafficPlan(plan.paths, agents, 1, plan.dt, plan.green_main[:1])


# ------------------------------------------------------------------------------------------
# Jitted programs
# ------------------------------------------------------------------------------------------

_render_static = jax.jit(cam.render_static)


_bin_movers = jax.jit(cam.bin_movers, static_argnames=("width", "height", "k_box", "k_cyl"))


@functools.partial(jax.jit, static_argnames=("width", "height", "capacity"))
def _camera_frame(static_img, origin, movers, box_mat, cyl_mat, bins, light, style, exposure,
                  noise_tile, noise_offset, blur_sigma, road, lamps=None, motion=None, *, width,
                  height, capacity):
    img = cam.render_movers(static_img, origin, movers, box_mat, cyl_mat, bins, light, lamps,
                            capacity=capacity)
    rad = cam.haze(img.radiance, jnp.where(img.covered > 0, 100.0, static_img.t), light)
    rad = cam.from_tiles(rad, height, width)
    if motion is not None:
        rad = cam.motion_blur(rad, motion, pad=cam.MOTION_PAD)
    noise = jax.lax.dynamic_slice(noise_tile, (noise_offset[0], noise_offset[1], 0), (height, width, 3))
    out = cam.develop(rad, exposure, style, noise, blur_sigma)
    rgb = jnp.round(out * 255.0).astype(jnp.uint8)
    label = cam.from_tiles(img.label, height, width).astype(jnp.uint8)
    occl = jnp.sum((img.covered > 0) & road) / jnp.maximum(jnp.sum(road), 1)
    return rgb, label, occl, img.overflow


RAY_BUCKET = 65_536
"""Randomized LiDARs pad their rays to a multiple of this (``domain.MAX_LIDAR_RAYS`` = 3x)."""

# LiDAR parameter vector layout
_LP = ("atmosphere", "rho_min", "r_min", "threshold_width", "random_drop", "max_range", "range_sigma0",
       "range_sigma_k", "gain", "gamma", "intensity_noise", "fov", "divergence", "jitter")


def lidar_param_vector(spec) -> np.ndarray:
    d = dict(atmosphere=spec.atmosphere, rho_min=spec.rho_min, r_min=spec.r_min,
             threshold_width=spec.threshold_width, random_drop=spec.random_drop, max_range=spec.max_range,
             range_sigma0=spec.range_sigma0, range_sigma_k=spec.range_sigma_k, gain=spec.gain,
             gamma=spec.gamma, intensity_noise=spec.intensity_noise, fov=spec.fov_deg,
             divergence=math.radians(spec.divergence_deg), jitter=math.radians(spec.jitter_deg))
    return np.array([d[k] for k in _LP], np.float32)


def _lp(p, name):
    return p[_LP.index(name)]


def _spot_jacobian(d, t, normal, divergence):
    """Ground footprint of a beam spot: across-range and along-range vectors (N, 4)."""
    hx, hy = d[:, 0], d[:, 1]
    hn = jnp.maximum(jnp.sqrt(hx * hx + hy * hy), 1e-6)
    hx, hy = hx / hn, hy / hn
    spot = jnp.where(jnp.isfinite(t), t, 0.0) * divergence
    cosi = jnp.maximum(jnp.abs(jnp.sum(d * normal, -1)), 0.03)
    along = spot / cosi
    return jnp.stack([-hy * spot, hx * spot, hx * along, hy * along], -1)


def _object_rho(kind, index, hit_z, prims, box_mat, cyl_mat, sph_mat, normal):
    mat = cam.object_material(kind, index, box_mat, cyl_mat, sph_mat)
    z_rel = hit_z - cam.object_bottom(kind, index, prims)
    _, rho, retro = cam._material_albedo(mat, normal[:, 2], z_rel)
    return rho, retro


def lidar_static(origin, dirs, ground, prims, box_mat, cyl_mat, sph_mat, tables, params):
    """Static-world hits of LiDAR rays with their reflectivity, retro, paint label, road flag."""
    o = jnp.broadcast_to(origin, dirs.shape)
    hit = rc.cast(o, dirs, prims, ground, t_max=1000.0)
    p = o + jnp.where(jnp.isfinite(hit.t), hit.t, 0.0)[:, None] * dirs
    jac = _spot_jacobian(dirs, hit.t, hit.normal, _lp(params, "divergence"))
    surf = surface.evaluate(p[:, :2], jac, tables)
    rho_o, retro_o = _object_rho(hit.kind, hit.index, p[:, 2], prims, box_mat, cyl_mat, sph_mat, hit.normal)
    g = hit.kind == rc.KIND_GROUND
    rho = jnp.where(g, surf.rho, rho_o)
    retro = jnp.where(g, surf.retro, retro_o)
    label = jnp.where(g, surf.label, 0)
    road = g & (surf.region == surface.REGION_ROAD)
    return hit, rho, retro, label, road


_lidar_static = jax.jit(lidar_static)


def lidar_returns(origin, d, t, kind, normal, rho_d, retro, label, key, p):
    """Detection, range noise and calibrated intensity of hits."""
    cos_a = jnp.clip(jnp.abs(jnp.sum(d * normal, -1)), 1e-3, 1.0)
    r = rho_d * cos_a + retro * cos_a**0.3
    finite = jnp.isfinite(t)
    R = jnp.where(finite, t, 1.0)
    power = r / (R * R) * jnp.exp(-2.0 * _lp(p, "atmosphere") * R)
    snr = power / (_lp(p, "rho_min") / (_lp(p, "r_min") ** 2))
    k1, k2, k3 = jax.random.split(key, 3)
    keep_p = jax.nn.sigmoid((snr - 1.0) / _lp(p, "threshold_width")) * (1.0 - _lp(p, "random_drop"))
    keep = finite & (jax.random.uniform(k1, t.shape) < keep_p) & (t < _lp(p, "max_range"))
    sigma = (_lp(p, "range_sigma0") + _lp(p, "range_sigma_k") * R) * (1.0 + 0.3 / jnp.sqrt(jnp.maximum(snr, 0.05)))
    rn = R + sigma * jax.random.normal(k2, t.shape)
    pts = origin[None, :] + rn[:, None] * d
    inten = _lp(p, "gain") * jnp.power(jnp.maximum(r, 1e-6), _lp(p, "gamma"))
    inten = inten * jnp.exp(_lp(p, "intensity_noise") * jax.random.normal(k3, t.shape))
    q = jnp.round(jnp.clip(inten, 0.0, 1.0) * 255.0) / 255.0
    az = jnp.degrees(jnp.arctan2(pts[:, 1], pts[:, 0]))
    keep = keep & (pts[:, 0] >= 0.0) & (jnp.abs(az) <= 0.5 * _lp(p, "fov"))
    ground = kind == rc.KIND_GROUND
    return pts, q, keep, jnp.where(ground, label, 0), ground


def lidar_returns_wide(origin, d, t, kind, normal, rho_d, retro, label, key, p, w):
    """``lidar_returns`` of a randomized LiDAR: the ground's reflectivity scaled by the
    wetness factors ``w[5:7]`` first, the intensity then by ``lidar.curve_intensity`` (curve
    ``w[0]``, parameters ``w[1:4]``) with the same log-normal noise, and not quantised
    (``Renderer.lidar_frame`` rounds to 1/255 on the host, where ``k / 255`` is exactly the
    float32 a PCD reader returns). Detection, range noise and cropping are
    ``lidar_returns``'s."""
    ground = kind == rc.KIND_GROUND
    rho_d = jnp.where(ground, rho_d * w[5], rho_d)
    retro = jnp.where(ground, retro * w[6], retro)
    pts, _, keep, cls, ground = lidar_returns(origin, d, t, kind, normal, rho_d, retro, label,
                                              key, p)
    cos_a = jnp.clip(jnp.abs(jnp.sum(d * normal, -1)), 1e-3, 1.0)
    r = rho_d * cos_a + retro * cos_a**0.3
    R = jnp.where(jnp.isfinite(t), t, 1.0)
    _, _, k3 = jax.random.split(key, 3)  # lidar_returns' intensity-noise key
    inten = lidar_mod.curve_intensity(r, R, jnp.round(w[0]).astype(jnp.int32), w[1], w[2], w[3],
                                      xp=jnp)
    noise = jnp.exp(_lp(p, "intensity_noise") * jax.random.normal(k3, t.shape))
    return pts, jnp.clip(inten * noise, 0.0, 1.0), keep, cls, ground


@functools.partial(jax.jit, static_argnames=("jitter",))
def _lidar_frame(origin, dirs, static_hit, movers, box_mat, cyl_mat, key, params, world,
                 curve=None, *, jitter):
    if jitter:
        kj, key = jax.random.split(key)
        dirs = dirs + _lp(params, "jitter") * jax.random.normal(kj, dirs.shape)
        dirs = dirs / jnp.linalg.norm(dirs, axis=-1, keepdims=True)
        static_hit = lidar_static(origin, dirs, *world, params)
    hit_s, rho_s, retro_s, label_s, road_s = static_hit
    o = jnp.broadcast_to(origin, dirs.shape)
    hm = rc.cast(o, dirs, movers, None, t_max=1000.0)
    mv = hm.t < hit_s.t
    pm = o + jnp.where(mv, hm.t, 0.0)[:, None] * dirs
    rho_m, retro_m = _object_rho(hm.kind, hm.index, pm[:, 2], movers, box_mat, cyl_mat, cyl_mat[:1], hm.normal)
    t = jnp.where(mv, hm.t, hit_s.t)
    kind = jnp.where(mv, hm.kind, hit_s.kind)
    normal = jnp.where(mv[:, None], hm.normal, hit_s.normal)
    rho = jnp.where(mv, rho_m, rho_s)
    retro = jnp.where(mv, retro_m, retro_s)
    label = jnp.where(mv, 0, label_s)
    if curve is None:
        pts, inten, valid, cls, ground = lidar_returns(origin, dirs, t, kind, normal, rho, retro,
                                                       label, key, params)
    else:
        pts, inten, valid, cls, ground = lidar_returns_wide(origin, dirs, t, kind, normal, rho,
                                                            retro, label, key, params, curve)
    road = ground & road_s
    dist = jnp.linalg.norm(jnp.where(jnp.isfinite(hit_s.t), hit_s.t, 0.0)[:, None] * dirs[:, :2], axis=-1)
    band = road_s & (dist >= 15.0) & (dist < 65.0)
    occl = jnp.sum(band & mv) / jnp.maximum(jnp.sum(band), 1)
    return pts, inten, valid, cls, ground, road, occl


# ------------------------------------------------------------------------------------------
# Renderer
# ------------------------------------------------------------------------------------------


class Renderer:
    """Per-sequence state for one scene; camera and LiDAR parts are built on first use."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.width, self.height = scene.camera.image_size
        nb = nc = 1
        for f in range(scene.num_frames):
            # ``movers`` renders fractional frames (LiDAR sweep time, camera offsets); one in
            # [f, f + 1) holds every agent present at frame f or f + 1 (``_interp_plan``),
            # which can be more than either frame holds (one agent leaves as another enters)
            plan = _interp_plan(scene.traffic, f + 0.5)
            b, c = traffic_mod.frame_primitives(plan, 0, scene.ground_z)
            nb, nc = max(nb, len(b)), max(nc, len(c))
        self.cap_b = rc.bucket_capacity(nb, 32)
        self.cap_c = rc.bucket_capacity(nc, 32)
        self._cam = None
        self._lid = None
        self.key = jax.random.key(scene.seed % (2**31))

    # -- static parts -------------------------------------------------------------------

    def camera_state(self) -> dict:
        if self._cam is None:
            sc = self.scene
            W, H = self.width, self.height
            T_cl = sc.camera.T_cam_lidar
            R_lidar_cam = T_cl[:3, :3].T
            K = sc.camera.K
            tile = lambda a: jnp.asarray(cam.to_tiles(a.astype(np.float32)))  # noqa: E731
            origin = jnp.asarray(sc.camera.center, jnp.float32)
            light = jnp.asarray(sc.lighting.vector())
            st = sc.static
            lamps, wet, motion = _look_arrays(sc.look, W)
            si = _render_static(origin, tile(cam.pixel_rays(K, R_lidar_cam, W, H)),
                                tile(cam.pixel_rays(K, R_lidar_cam, W, H, du=0.5)),
                                tile(cam.pixel_rays(K, R_lidar_cam, W, H, dv=0.5)), sc.ground, st.prims,
                                jnp.asarray(st.box_mat), jnp.asarray(st.cyl_mat), jnp.asarray(st.sph_mat),
                                sc.tables, light, lamps, wet)
            sun = cam.from_tiles(np.asarray(si.sun_rad), H, W)
            sky = cam.from_tiles(np.asarray(si.sky_rad), H, W)
            grd = cam.from_tiles(np.asarray(si.is_ground), H, W)
            sd = surface._sdf_lookup(si.point[..., 0].reshape(-1), si.point[..., 1].reshape(-1), sc.tables.sdf,
                                     sc.tables.geometry).reshape(si.t.shape)
            rng = np.random.default_rng(np.random.SeedSequence([sc.seed, 77]))
            if sc.look is not None and sc.look.exposure_cap is not None:
                # night: auto exposure a stop darker than by day (night cameras keep frames
                # dark, against noise), at most the camera's longest exposure
                metered = cam.auto_exposure(sun, sky, grd, sc.style.ev, floor=1e-9)
                exposure = min(cam.NIGHT_KEY * metered, sc.look.exposure_cap * 2.0**sc.style.ev)
            else:
                exposure = cam.auto_exposure(sun, sky, grd, sc.style.ev)
            self._cam = dict(
                lamps=lamps, motion=motion,
                static=si, origin=origin, light=light, style=jnp.asarray(sc.style.vector()),
                exposure=exposure,
                noise=jnp.asarray(rng.standard_normal((H + 32, W + 32, 3), dtype=np.float32)),
                road=(si.is_ground > 0.5) & (sd < 0), P=jnp.asarray((K @ T_cl[:3]).astype(np.float32)),
                blur=jnp.float32(sc.style.blur_sigma * W / 1920.0))
        return self._cam

    def lidar_state(self) -> dict:
        if self._lid is None:
            sc = self.scene
            ls = sc.lidar
            st = sc.static
            params = jnp.asarray(lidar_param_vector(ls))
            dirs = jnp.asarray(ls.directions().astype(np.float32))
            origin = jnp.asarray(ls.origin.astype(np.float32))
            world = (sc.ground, st.prims, jnp.asarray(st.box_mat), jnp.asarray(st.cyl_mat),
                     jnp.asarray(st.sph_mat), sc.tables)
            n_rays = dirs.shape[0]
            curve = None
            if ls.intensity_curve != "default":
                # randomized LiDARs have any number of rays: pad them up to a multiple of
                # RAY_BUCKET (few compiled shapes) with straight-up rays, dropped on the host
                curve = jnp.asarray(lidar_mod.wide_param_vector(ls))
                cap = -(-n_rays // RAY_BUCKET) * RAY_BUCKET
                up = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], jnp.float32), (cap - n_rays, 3))
                dirs = jnp.concatenate([dirs, up])
            static_hit = _lidar_static(origin, dirs, *world, params)
            self._lid = dict(params=params, dirs=dirs, origin=origin, world=world, static=static_hit,
                             jitter=ls.jitter_deg > 0, curve=curve, n_rays=n_rays)
        return self._lid

    # -- frames -------------------------------------------------------------------------

    def movers(self, fractional_frame: float):
        plan = _interp_plan(self.scene.traffic, fractional_frame)
        boxes, cyls = traffic_mod.frame_primitives(plan, 0, self.scene.ground_z)
        return mover_arrays(boxes, cyls, self.cap_b, self.cap_c)

    def camera_frame(self, index: int):
        """(rgb uint8 (H, W, 3), label uint8 (H, W), road occlusion, overflow) of frame ``index``
        (movers at the image timestamp)."""
        sc = self.scene
        c = self.camera_state()
        frng = np.random.default_rng(np.random.SeedSequence([sc.seed, 1, index]))
        offset = sc.style.image_offset_us / 100_000.0
        mv = self.movers(float(min(index + offset, sc.num_frames - 1)))
        noise_offset = jnp.asarray(frng.integers(0, 32, 2), jnp.int32)
        exposure = jnp.float32(c["exposure"] * (1.0 + 0.02 * frng.standard_normal()))
        bins = _bin_movers(mv[0], sc.ground, c["P"], c["light"], width=self.width, height=self.height)
        T = c["static"].t.shape[0]
        cap = cam.tile_capacity(int(jnp.sum(bins.active)), T)
        if sc.look is None:
            rgb, label, occ, overflow = _camera_frame(
                c["static"], c["origin"], *mv, bins, c["light"], c["style"], exposure, c["noise"],
                noise_offset, c["blur"], c["road"], width=self.width, height=self.height,
                capacity=cap)
            return np.asarray(rgb), np.asarray(label), float(occ), int(overflow)
        rgb, label, occ, overflow = _camera_frame(
            c["static"], c["origin"], *mv, bins, c["light"], c["style"], exposure, c["noise"],
            noise_offset, c["blur"], c["road"], c["lamps"], c["motion"], width=self.width,
            height=self.height, capacity=cap)
        rgb, label = np.array(rgb), np.array(label)
        if sc.look.timestamp is not None:
            corner, frac, colour = sc.look.timestamp
            text = timestamp_text(sc.frame_timestamps_us(index)[0], sc.seed)
            burn_timestamp(rgb, label, text, corner=corner, height_frac=frac, colour=colour)
        return rgb, label, float(occ), int(overflow)

    def lidar_frame(self, index: int):
        """(points, intensity, point_class, point_ground, point_road, road occlusion) of frame
        ``index``."""
        s = self.lidar_state()
        mv = self.movers(float(index))
        key = jax.random.fold_in(self.key, index)
        if s["curve"] is None:
            pts, inten, valid, cls, ground, road, occ = _lidar_frame(
                s["origin"], s["dirs"], s["static"], *mv, key, s["params"], s["world"],
                jitter=s["jitter"])
        else:
            pts, inten, valid, cls, ground, road, occ = _lidar_frame(
                s["origin"], s["dirs"], s["static"], *mv, key, s["params"], s["world"], s["curve"],
                jitter=s["jitter"])
        valid = np.asarray(valid).copy()
        valid[s["n_rays"]:] = False  # padding rays
        inten = np.asarray(inten)[valid].astype(np.float32)
        if s["curve"] is not None and self.scene.lidar.quantized:
            inten = (np.round(inten.astype(np.float64) * 255.0) / 255.0).astype(np.float32)
        return (np.asarray(pts)[valid].astype(np.float32), inten,
                np.asarray(cls)[valid].astype(np.uint8), np.asarray(ground)[valid], np.asarray(road)[valid],
                float(occ))

    def frame(self, index: int, *, camera: bool = True, lidar: bool = True) -> FrameOutput:
        """Renders frame ``index`` (0-based)."""
        if not 0 <= index < self.scene.num_frames:
            raise ValueError(f"frame index {index} outside [0, {self.scene.num_frames})")
        img = lab = pts = inten = cls = grd = road = None
        occ_c = occ_l = 0.0
        overflow = 0
        if camera:
            img, lab, occ_c, overflow = self.camera_frame(index)
        if lidar:
            pts, inten, cls, grd, road, occ_l = self.lidar_frame(index)
        return FrameOutput(img, lab, pts, inten, cls, grd, road, occ_c, occ_l, overflow)


def _look_arrays(look, width: int):
    """Device inputs of a randomized scene's ``WideLook``: lamps (padded to a multiple of 16
    rows of zero intensity, few compiled shapes), wetness and the motion-blur shifts (None
    where the scene has none; all None for a default scene)."""
    if look is None:
        return None, None, None
    lamps = wet = motion = None
    if look.lamps is not None and len(look.lamps):
        k = len(look.lamps)
        pad = np.zeros((-(-k // 16) * 16, 6), np.float32)
        pad[:k] = look.lamps
        lamps = jnp.asarray(pad)
    if look.wetness > 0:
        wet = jnp.asarray([look.wetness, look.wet_seed], jnp.float32)
    px = look.motion_blur_px * width / 1920.0
    if px >= 0.5:
        motion = jnp.asarray(cam.motion_offsets(px, look.motion_blur_angle))
    return lamps, wet, motion


TIMESTAMP_FORMATS = ("%Y-%m-%d %H:%M:%S", "%Y/%m/%d %H:%M:%S.{ms}", "%d-%m-%Y %a %H:%M:%S")


def timestamp_text(t_us: int, seed: int) -> str:
    """The burned-in text of an image taken at ``t_us`` (Beijing time; one of
    ``TIMESTAMP_FORMATS``, by scene seed)."""
    import datetime

    tz = datetime.timezone(datetime.timedelta(hours=8))
    t = datetime.datetime.fromtimestamp(t_us / 1e6, tz)
    fmt = TIMESTAMP_FORMATS[seed % len(TIMESTAMP_FORMATS)]
    return t.strftime(fmt).replace("{ms}", f"{t.microsecond // 1000:03d}")


_TEXT_COLOURS = {"white": ((255, 255, 255), (20, 20, 20)), "yellow": ((250, 230, 40), (20, 20, 20)),
                 "black": ((10, 10, 10), (235, 235, 235))}


def burn_timestamp(rgb: np.ndarray, label: np.ndarray, text: str, *, corner: str,
                   height_frac: float, colour: str) -> None:
    """Draws ``text`` into ``rgb`` (H, W, 3) uint8 in place, in a corner, ``height_frac`` of
    the image height tall, with an outline; the covered pixels of ``label`` become background
    (the text hides whatever the road shows there)."""
    from PIL import Image, ImageDraw, ImageFont

    H, W = rgb.shape[:2]
    size = max(6, int(round(height_frac * H)))
    font = ImageFont.load_default(size=size)
    stroke = max(1, size // 12)
    x0, y0, x1, y1 = ImageDraw.Draw(Image.new("L", (1, 1))).textbbox((0, 0), text, font=font,
                                                                   stroke_width=stroke)
    margin = max(2, int(round(0.012 * W)))
    x = margin - x0 if corner.endswith("left") else W - margin - x1
    y = margin - y0 if corner.startswith("top") else H - margin - y1
    fill, outline = _TEXT_COLOURS[colour]
    img = Image.fromarray(rgb)
    ImageDraw.Draw(img).text((x, y), text, font=font, fill=fill, stroke_width=stroke,
                             stroke_fill=outline)
    mask = Image.new("L", (W, H), 0)
    ImageDraw.Draw(mask).text((x, y), text, font=font, fill=255, stroke_width=stroke,
                              stroke_fill=255)
    rgb[...] = np.asarray(img)
    label[np.asarray(mask) > 0] = 0


_RENDERERS: "weakref.WeakKeyDictionary[Scene, Renderer]" = weakref.WeakKeyDictionary()


def renderer_for(scene: Scene) -> Renderer:
    """The scene's cached ``Renderer`` (built on first use)."""
    r = _RENDERERS.get(scene)
    if r is None:
        r = Renderer(scene)
        _RENDERERS[scene] = r
    return r


def render_frame(scene: Scene, index: int, *, camera: bool = True, lidar: bool = True) -> FrameOutput:
    """Camera image, label image and LiDAR cloud of frame ``index`` of ``scene``."""
    return renderer_for(scene).frame(index, camera=camera, lidar=lidar)
