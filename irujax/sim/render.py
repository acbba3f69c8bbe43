"""Frame rendering: camera image + label image + LiDAR cloud of one scene at one instant.

``Renderer(scene)`` does the per-sequence work once (static camera render, static LiDAR hits
and their surface samples, auto exposure, a noise tile, the jitted per-frame programs) and
``renderer.frame(i)`` produces frame ``i``; ``render_frame(scene, i)`` does the same with a
renderer cached per scene.

LiDAR frame: rays from the beam table (re-jittered per frame when the scene asks for it) are
cast against the movers (and, with jitter, the static world again); the nearest hit wins. Per
return: reflectivity (paint: the box-filtered surface over the beam spot on the ground;
objects: their material) -> calibrated intensity, detection probability, range noise, random
drop, crop to x >= 0 and the ±50° field of view, quantisation to k/255.
"""

import dataclasses
import math
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from irujax.sim import camera as cam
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
      intensity: (N,) float32 in [0, 1], multiples of 1/255.
      point_class: (N,) uint8 map class of the paint under the beam spot (0 elsewhere).
      point_ground: (N,) bool, the return came from the ground surface.
      camera_occlusion: fraction of road pixels (static ground view) hidden by movers.
      lidar_occlusion: fraction of road returns 15-65 m hidden by movers.
      overflow: tiles whose mover candidate lists overflowed (0 normally).
    """

    image: np.ndarray
    label: np.ndarray
    points: np.ndarray
    intensity: np.ndarray
    point_class: np.ndarray
    point_ground: np.ndarray
    camera_occlusion: float
    lidar_occlusion: float
    overflow: int


def _mover_arrays(boxes, cyls, cap_b, cap_c):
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
# LiDAR programs (jitted once per renderer)
# ------------------------------------------------------------------------------------------


def _spot_jacobian(d, t, normal, divergence):
    """Ground footprint of a beam spot: across-range and along-range vectors (N, 4)."""
    hx, hy = d[:, 0], d[:, 1]
    hn = jnp.maximum(jnp.sqrt(hx * hx + hy * hy), 1e-6)
    hx, hy = hx / hn, hy / hn
    spot = jnp.where(jnp.isfinite(t), t, 0.0) * divergence
    cosi = jnp.maximum(jnp.abs(jnp.sum(d * normal, -1)), 0.03)
    along = spot / cosi
    return jnp.stack([-hy * spot, hx * spot, hx * along, hy * along], -1)


def _lidar_returns(origin, d, t, kind, index, normal, rho_d, retro, label, prims_mat, key, p):
    """Intensity, detection, noise for hits; returns points, intensity, valid, class, ground."""
    # object materials (static or mover) for object hits
    cos_a = jnp.clip(jnp.abs(jnp.sum(d * normal, -1)), 1e-3, 1.0)
    r = rho_d * cos_a + retro * cos_a**0.3
    finite = jnp.isfinite(t)
    R = jnp.where(finite, t, 1.0)
    power = r / (R * R) * jnp.exp(-2.0 * p["atmosphere"] * R)
    thresh = p["rho_min"] / (p["r_min"] ** 2)
    snr = power / thresh
    k1, k2, k3, k4 = jax.random.split(key, 4)
    keep_p = jax.nn.sigmoid((snr - 1.0) / p["threshold_width"]) * (1.0 - p["random_drop"])
    keep = finite & (jax.random.uniform(k1, t.shape) < keep_p) & (t < p["max_range"])
    sigma = (p["range_sigma0"] + p["range_sigma_k"] * R) * (1.0 + 0.3 / jnp.sqrt(jnp.maximum(snr, 0.05)))
    rn = R + sigma * jax.random.normal(k2, t.shape)
    pts = origin + rn[:, None] * d
    inten = p["gain"] * jnp.power(jnp.maximum(r, 1e-6), p["gamma"])
    inten = inten * jnp.exp(p["intensity_noise"] * jax.random.normal(k3, t.shape))
    q = jnp.clip(jnp.round(jnp.clip(inten, 0.0, 1.0) * 255.0), 0.0, 255.0) / 255.0
    # crop like the real clouds: x >= 0 and within the horizontal field of view
    az = jnp.degrees(jnp.arctan2(pts[:, 1], pts[:, 0]))
    keep = keep & (pts[:, 0] >= 0.0) & (jnp.abs(az) <= 0.5 * p["fov"])
    del k4, prims_mat, index
    return pts, q, keep, jnp.where(kind == rc.KIND_GROUND, label, 0), kind == rc.KIND_GROUND


def _object_rho(kind, index, hit_z, prims, box_mat, cyl_mat, sph_mat, normal):
    mat = cam.object_material(kind, index, box_mat, cyl_mat, sph_mat)
    z_rel = hit_z - cam.object_bottom(kind, index, prims)
    _, rho, retro = cam._material_albedo(mat, normal[:, 2], z_rel)
    return rho, retro


class Renderer:
    """Per-sequence state and jitted per-frame programs for one scene."""

    def __init__(self, scene: Scene):
        self.scene = scene
        W, H = scene.camera.image_size
        self.width, self.height = W, H
        T_cl = scene.camera.T_cam_lidar
        R_lidar_cam = T_cl[:3, :3].T
        self.cam_origin = jnp.asarray(scene.camera.center, jnp.float32)
        K = scene.camera.K
        dirs = cam.pixel_rays(K, R_lidar_cam, W, H)
        du = cam.pixel_rays(K, R_lidar_cam, W, H, du=0.5)
        dv = cam.pixel_rays(K, R_lidar_cam, W, H, dv=0.5)
        tile = lambda a: jnp.asarray(cam.to_tiles(a.astype(np.float32)))  # noqa: E731
        self.light = jnp.asarray(scene.lighting.vector())
        self.style_vec = jnp.asarray(scene.style.vector())
        st = scene.static
        self.static_img = jax.jit(cam.render_static)(
            self.cam_origin, tile(dirs), tile(du), tile(dv), scene.ground, st.prims,
            jnp.asarray(st.box_mat), jnp.asarray(st.cyl_mat), jnp.asarray(st.sph_mat), scene.tables,
            self.light)
        si = self.static_img
        sun = np.asarray(cam.from_tiles(np.asarray(si.sun_rad), H, W))
        sky = np.asarray(cam.from_tiles(np.asarray(si.sky_rad), H, W))
        grd = np.asarray(cam.from_tiles(np.asarray(si.is_ground), H, W))
        self.exposure = cam.auto_exposure(sun, sky, grd, scene.style.ev)
        rng = np.random.default_rng(np.random.SeedSequence([scene.seed, 77]))
        self.noise_tile = jnp.asarray(rng.standard_normal((H + 32, W + 32, 3), dtype=np.float32))
        self.road_pixels = np.asarray(si.is_ground > 0.5) & self._road_mask_tiles()
        self.P = jnp.asarray((K @ T_cl[:3]).astype(np.float32))
        # mover capacities: the most any frame needs (bucketed)
        nb = nc = 1
        for f in range(scene.num_frames):
            b, c = traffic_mod.frame_primitives(scene.traffic, f, scene.ground_z)
            nb, nc = max(nb, len(b)), max(nc, len(c))
        self.cap_b = int(math.ceil(nb / 32) * 32)
        self.cap_c = int(math.ceil(nc / 32) * 32)
        blur_sigma = scene.style.blur_sigma * W / 1920.0
        self._camera_frame = jax.jit(self._camera_program, static_argnames=("blur_sigma",))
        self._blur_sigma = float(round(blur_sigma, 2))
        # LiDAR
        ls = scene.lidar
        self.lidar_params = dict(
            atmosphere=ls.atmosphere, rho_min=ls.rho_min, r_min=ls.r_min,
            threshold_width=ls.threshold_width, random_drop=ls.random_drop, max_range=ls.max_range,
            range_sigma0=ls.range_sigma0, range_sigma_k=ls.range_sigma_k, gain=ls.gain,
            gamma=ls.gamma, intensity_noise=ls.intensity_noise, fov=ls.fov_deg)
        self.lidar_dirs = jnp.asarray(ls.directions().astype(np.float32))
        self.lidar_origin = jnp.asarray(ls.origin.astype(np.float32))
        self.divergence = math.radians(ls.divergence_deg)
        self.jitter = math.radians(ls.jitter_deg)
        self._lidar_static = None
        if self.jitter == 0.0:
            self._lidar_static = jax.jit(self._lidar_static_program)(self.lidar_dirs)
        self._lidar_frame = jax.jit(self._lidar_program)
        self.key = jax.random.key(scene.seed % (2**31))

    def _road_mask_tiles(self):
        """Static ground pixels on the road (for the occlusion statistic)."""
        si = self.static_img
        sd = surface._sdf_lookup(si.point[..., 0].reshape(-1), si.point[..., 1].reshape(-1),
                                 self.scene.tables.sdf, self.scene.tables.geometry)
        return np.asarray(sd < 0).reshape(si.t.shape)

    # -- camera -------------------------------------------------------------------------

    def _camera_program(self, movers, box_mat, cyl_mat, noise_offset, flicker, *, blur_sigma):
        sc = self.scene
        img = cam.render_movers(self.static_img, self.cam_origin, movers, box_mat, cyl_mat, sc.ground,
                                self.P, self.light, width=self.width, height=self.height)
        rad = cam.haze(img.radiance, jnp.where(img.covered > 0, 100.0, self.static_img.t), self.light)
        rad = cam.from_tiles(rad, self.height, self.width)
        noise = jax.lax.dynamic_slice(self.noise_tile, (noise_offset[0], noise_offset[1], 0),
                                      (self.height, self.width, 3))
        out = cam.develop(rad, self.exposure * flicker, self.style_vec, noise, blur_sigma=blur_sigma)
        rgb = jnp.round(out * 255.0).astype(jnp.uint8)
        label = cam.from_tiles(img.label, self.height, self.width).astype(jnp.uint8)
        road = jnp.asarray(self.road_pixels)
        occl = jnp.sum((img.covered > 0) & road) / jnp.maximum(jnp.sum(road), 1)
        return rgb, label, occl, img.overflow

    # -- LiDAR --------------------------------------------------------------------------

    def _lidar_static_program(self, dirs):
        sc = self.scene
        st = sc.static
        o = jnp.broadcast_to(self.lidar_origin, dirs.shape)
        hit = rc.cast(o, dirs, st.prims, sc.ground, t_max=1000.0)
        p = o + jnp.where(jnp.isfinite(hit.t), hit.t, 0.0)[:, None] * dirs
        jac = _spot_jacobian(dirs, hit.t, hit.normal, self.divergence)
        surf = surface.evaluate(p[:, :2], jac, sc.tables)
        rho_o, retro_o = _object_rho(hit.kind, hit.index, p[:, 2], st.prims, jnp.asarray(st.box_mat),
                                     jnp.asarray(st.cyl_mat), jnp.asarray(st.sph_mat), hit.normal)
        g = hit.kind == rc.KIND_GROUND
        rho = jnp.where(g, surf.rho, rho_o)
        retro = jnp.where(g, surf.retro, retro_o)
        label = jnp.where(g, surf.label, 0)
        road = g & (surf.region == surface.REGION_ROAD)
        return hit, rho, retro, label, road

    def _lidar_program(self, movers, box_mat, cyl_mat, key, static_hit):
        sc = self.scene
        p = self.lidar_params
        dirs = self.lidar_dirs
        if self.jitter > 0:
            kj, key = jax.random.split(key)
            dirs = dirs + self.jitter * jax.random.normal(kj, dirs.shape)
            dirs = dirs / jnp.linalg.norm(dirs, axis=-1, keepdims=True)
            hit_s, rho_s, retro_s, label_s, road_s = self._lidar_static_program(dirs)
        else:
            hit_s, rho_s, retro_s, label_s, road_s = static_hit
        o = jnp.broadcast_to(self.lidar_origin, dirs.shape)
        hm = rc.cast(o, dirs, movers, None, t_max=1000.0)
        mv = hm.t < hit_s.t
        pm = o + jnp.where(mv, hm.t, 0.0)[:, None] * dirs
        rho_m, retro_m = _object_rho(hm.kind, hm.index, pm[:, 2], movers, box_mat, cyl_mat, cyl_mat[:1],
                                     hm.normal)
        t = jnp.where(mv, hm.t, hit_s.t)
        kind = jnp.where(mv, hm.kind, hit_s.kind)
        normal = jnp.where(mv[:, None], hm.normal, hit_s.normal)
        rho = jnp.where(mv, rho_m, rho_s)
        retro = jnp.where(mv, retro_m, retro_s)
        label = jnp.where(mv, 0, label_s)
        pts, inten, valid, cls, ground = _lidar_returns(self.lidar_origin, dirs, t, kind, None, normal, rho,
                                                        retro, label, None, key, p)
        dist = jnp.linalg.norm(hit_s.t[:, None] * dirs[:, :2], axis=-1)
        band = road_s & (dist >= 15.0) & (dist < 65.0)
        occl = jnp.sum(band & mv) / jnp.maximum(jnp.sum(band), 1)
        return pts, inten, valid, cls, ground, occl

    # -- frames -------------------------------------------------------------------------

    def movers(self, fractional_frame: float):
        plan = _interp_plan(self.scene.traffic, fractional_frame)
        boxes, cyls = traffic_mod.frame_primitives(plan, 0, self.scene.ground_z)
        return _mover_arrays(boxes, cyls, self.cap_b, self.cap_c)

    def frame(self, index: int) -> FrameOutput:
        """Renders frame ``index`` (0-based)."""
        sc = self.scene
        if not 0 <= index < sc.num_frames:
            raise ValueError(f"frame index {index} outside [0, {sc.num_frames})")
        frng = np.random.default_rng(np.random.SeedSequence([sc.seed, 1, index]))
        offset = sc.style.image_offset_us / 100_000.0
        mv_cam = self.movers(min(index + offset, sc.num_frames - 1))
        noise_offset = jnp.asarray(frng.integers(0, 32, 2), jnp.int32)
        flicker = jnp.float32(1.0 + 0.02 * frng.standard_normal())
        rgb, label, occ_c, overflow = self._camera_frame(*mv_cam, noise_offset, flicker,
                                                         blur_sigma=self._blur_sigma)
        mv_l = self.movers(float(index))
        key = jax.random.fold_in(self.key, index)
        pts, inten, valid, cls, ground, occ_l = self._lidar_frame(*mv_l, key, self._lidar_static)
        valid = np.asarray(valid)
        return FrameOutput(
            image=np.asarray(rgb), label=np.asarray(label),
            points=np.asarray(pts)[valid].astype(np.float32), intensity=np.asarray(inten)[valid].astype(np.float32),
            point_class=np.asarray(cls)[valid].astype(np.uint8), point_ground=np.asarray(ground)[valid],
            camera_occlusion=float(occ_c), lidar_occlusion=float(occ_l), overflow=int(overflow))


_RENDERERS: "weakref.WeakKeyDictionary[Scene, Renderer]" = weakref.WeakKeyDictionary()


def renderer_for(scene: Scene) -> Renderer:
    """The scene's cached ``Renderer`` (built on first use)."""
    r = _RENDERERS.get(scene)
    if r is None:
        r = Renderer(scene)
        _RENDERERS[scene] = r
    return r


def render_frame(scene: Scene, index: int) -> FrameOutput:
    """Camera image, label image and LiDAR cloud of frame ``index`` of ``scene``."""
    return renderer_for(scene).frame(index)
