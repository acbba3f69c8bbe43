"""A simulated roadside scene: intersection, sensors, lighting, camera look, traffic.

``make_scene(seed)`` draws everything from one seed (independent sub-streams per
part, so e.g. the traffic does not change when the layout code draws one more number), builds
the static device tables once (ground surface, street furniture) and runs the traffic
simulation for the requested number of frames.

Frames: the virtual-LiDAR frame, x forward into the
intersection, y left, z up; the ground is at about z = -1.7 m (randomised ±0.12 m, with a slight
slope and a crown across the main road); the physical LiDAR sits on the pole 5-7.5 m above the
ground at (0, 0), the camera 0.2-1 m above it, pitched 8-16° down. The map lies mostly in
x in [15, 65] m, |y| < 30 m.

Those are the default distribution's numbers (the benchmark scenes'). ``SceneParams(randomize=
True)`` draws each group from the wide ranges of ``irujax.sim.domain.WIDE`` instead, through
recording samplers on the same per-group streams (``_wide_rig``, ``_wide_lighting``,
``_wide_style``, ``layout.build_layout(sampler=...)``, ``surface.draw_wide_materials``,
``lidar.draw_wide_lidar``); the draws are ``Scene.domain``, the render inputs only randomized
scenes have (night lamps, wetness, motion blur, timestamps) ``Scene.look``.
"""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from irujax import geometry
from irujax.sim import domain as dom
from irujax.sim import layout as L
from irujax.sim import lidar as lidar_mod
from irujax.sim import raycast as rc
from irujax.sim import surface
from irujax.sim import traffic as traffic_mod
from irujax.types import Calibration, VectorMap

DAIR_FX = 2186.36
DAIR_FY = 2332.16
BASE_TIMESTAMP_US = 1_626_155_124_000_000


@dataclasses.dataclass(frozen=True)
class SceneParams:
    """What to simulate; ``None`` draws from the scene's generator.

    Attributes:
      layout: intersection parameters.
      busy: traffic density in [0, 1].
      lidar_jitter: per-frame angular jitter of the LiDAR beams (non-repeating pattern).
      lidar_lines: number of beams (300 as DAIR's).
      lidar_azimuth_step: degrees between columns.
      lidar_profile: the beam table's target density: ``"paper"`` (Table 5, scaled to fit the
        point budget) or ``"dair_c"`` (as measured on a real DAIR-V2X-C scan, far sparser).
      lidar_density_scale: scale of that profile (None: the profile's default).
      randomize: draw the scene from the wide domain-randomization distribution
        (``irujax.sim.domain.WIDE``: rig, junction shape, markings, rendering, LiDAR) instead
        of the default DAIR-like one; the drawn values are ``Scene.domain``. The LiDAR fields
        above (lines, azimuth step, profile, density scale, jitter) are then drawn too;
        ``layout`` and ``busy`` still fix what they fix. The benchmark scenes keep False.
    """

    layout: L.LayoutParams = L.LayoutParams()
    busy: float | None = None
    lidar_jitter: bool = False
    lidar_lines: int = 300
    lidar_azimuth_step: float = 0.2
    lidar_profile: str = "paper"
    lidar_density_scale: float | None = None
    randomize: bool = False

    def __post_init__(self):
        if self.busy is not None and not 0.0 <= self.busy <= 1.0:
            raise ValueError(f"SceneParams.busy must be in [0, 1], got {self.busy}")
        if self.lidar_lines < 50:
            raise ValueError("SceneParams.lidar_lines must be >= 50")
        from irujax.sim.lidar import DENSITY_PROFILES

        if self.lidar_profile not in DENSITY_PROFILES:
            raise ValueError(f"SceneParams.lidar_profile must be one of {sorted(DENSITY_PROFILES)}")
        if not 0.02 <= self.lidar_azimuth_step <= 2.0:
            raise ValueError("SceneParams.lidar_azimuth_step must be in [0.02, 2] degrees")


@dataclasses.dataclass(frozen=True, eq=False)
class Lighting:
    """Sun and sky (linear RGB irradiance units; 1 = clear-sky direct sun)."""

    sun_dir: np.ndarray  # (3,) unit, towards the sun
    sun_rgb: np.ndarray  # (3,)
    sky_rgb: np.ndarray  # (3,) diffuse irradiance on an up-facing surface
    zenith_rgb: np.ndarray  # sky radiance colours for the background
    horizon_rgb: np.ndarray
    haze_distance: float  # metres (visibility / 3)
    cloudiness: float  # 0 clear .. 1 overcast
    weather: str  # clear | partly | overcast (| night: randomized scenes)
    wetness: float = 0.0  # water film on the road (randomized scenes), 0 dry .. 1

    def vector(self) -> np.ndarray:
        v = np.zeros(20, np.float32)
        v[0:3], v[3:6], v[6:9] = self.sun_dir, self.sun_rgb, self.sky_rgb
        v[9:12], v[12:15] = self.zenith_rgb, self.horizon_rgb
        v[15], v[16] = self.haze_distance, self.cloudiness
        return v


@dataclasses.dataclass(frozen=True, eq=False)
class CameraStyle:
    """How the camera turns radiance into JPEG pixels (randomised per scene)."""

    ev: float  # exposure offset in stops from auto exposure
    wb: np.ndarray  # (3,) white-balance gains
    saturation: float
    contrast: float
    black: float
    noise_a: float  # Poisson-Gaussian: var = a*y + b (y in [0, 1])
    noise_b: float
    blur_sigma: float  # optics blur in 1920-wide pixels
    vignette: float
    jpeg_quality: int
    image_offset_us: int  # image time minus LiDAR time

    def vector(self) -> np.ndarray:
        v = np.zeros(16, np.float32)
        v[0], v[1:4], v[4], v[5], v[6] = self.ev, self.wb, self.saturation, self.contrast, self.black
        v[7], v[8], v[9], v[10] = self.noise_a, self.noise_b, self.blur_sigma, self.vignette
        return v


@dataclasses.dataclass(frozen=True, eq=False)
class WideLook:
    """Render inputs that only randomized scenes have (``SceneParams.randomize``).

    Attributes:
      lamps: (K, 6) street lamps at night: position (sensor frame) and RGB intensity
        (irradiance at 1 m in units of clear-sky direct sun); None by day.
      wetness: water film on the road, 0 (dry) to 1.
      wet_seed: seed of the puddle pattern.
      exposure_cap: the camera's longest exposure (night; None: auto exposure as by day).
      motion_blur_px: linear blur length in 1920-wide pixels (0: none).
      motion_blur_angle: its direction in the image, radians.
      timestamp: burned-in timestamp ``(corner, height / image height, colour)`` or None.
    """

    lamps: np.ndarray | None = None
    wetness: float = 0.0
    wet_seed: float = 0.0
    exposure_cap: float | None = None
    motion_blur_px: float = 0.0
    motion_blur_angle: float = 0.0
    timestamp: tuple | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class CameraSpec:
    K: np.ndarray  # (3, 3)
    image_size: tuple[int, int]  # (width, height)
    T_cam_lidar: np.ndarray  # (4, 4) rigid

    @property
    def center(self) -> np.ndarray:
        return geometry.invert(self.T_cam_lidar)[:3, 3]


@dataclasses.dataclass(frozen=True, eq=False)
class StaticWorld:
    """Street furniture as device primitives plus per-primitive materials (13 columns)."""

    prims: rc.Prims
    box_mat: np.ndarray
    cyl_mat: np.ndarray
    sph_mat: np.ndarray


@dataclasses.dataclass(eq=False)
class Scene:
    """Everything a frame needs. ``gt_map`` is in the sensor frame; ``T_world_lidar`` maps it
    into the SPD world frame."""

    name: str
    seed: int
    intersection: str
    params: SceneParams
    layout: L.Layout
    ground: rc.Ground
    ground_coef: np.ndarray
    tables: surface.SurfaceTables
    materials: surface.BaseMaterials
    static: StaticWorld
    camera: CameraSpec
    lidar: lidar_mod.LidarSpec
    lighting: Lighting
    style: CameraStyle
    traffic: traffic_mod.TrafficPlan
    gt_map: VectorMap
    T_world_lidar: np.ndarray
    start_time_us: int
    num_frames: int
    look: WideLook | None = None  # randomized scenes only
    domain: dict | None = None  # randomized scenes: every drawn value by name (domain.WIDE)

    @property
    def calibration(self) -> Calibration:
        """The written calibration (``P = [K | 0]``, zero distortion, world pose)."""
        K = self.camera.K
        return Calibration(K=K, image_size=self.camera.image_size, T_cam_lidar=self.camera.T_cam_lidar,
                           T_world_lidar=self.T_world_lidar, P=np.c_[K, np.zeros(3)])

    def ground_z(self, x, y):
        """Ground height at planar points (NumPy, float64)."""
        z0, sx, sy, k, ax, ay, c = self.ground_coef
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        return z0 + sx * x + sy * y + k * (ax * x + ay * y - c) ** 2

    def frame_timestamps_us(self, index: int) -> tuple[int, int]:
        """(image, point cloud) timestamps of frame ``index`` (10 Hz, microseconds)."""
        t = self.start_time_us + 100_000 * index
        return t + self.style.image_offset_us, t


def static_world(objects: L.StaticObjects, *, box_multiple=64, cyl_multiple=64, sph_multiple=32) -> StaticWorld:
    """Device primitives of the street furniture, padded to bucketed capacities (few compiles
    across scenes)."""
    b, c, s = objects.boxes, objects.cylinders, objects.spheres
    prims = rc.Prims(
        rc.make_boxes([x[0] for x in b] or np.zeros((0, 3)), [x[1] for x in b] or np.zeros((0, 3)),
                      [x[2] for x in b] or np.zeros(0), capacity=rc.bucket_capacity(len(b), box_multiple)),
        rc.make_cylinders([x[0] for x in c] or np.zeros((0, 2)), [x[1] for x in c] or np.zeros((0, 2)),
                          [x[2] for x in c] or np.zeros(0), capacity=rc.bucket_capacity(len(c), cyl_multiple)),
        rc.make_spheres([x[0] for x in s] or np.zeros((0, 3)), [x[1] for x in s] or np.zeros(0),
                        capacity=rc.bucket_capacity(len(s), sph_multiple)),
    )

    def mats(items, idx, cap):
        m = np.zeros((cap, L.MATERIAL_COLUMNS), np.float32)
        for i, it in enumerate(items):
            m[i] = it[idx].row()
        return m

    return StaticWorld(prims, mats(b, 3, prims.boxes.center.shape[0]), mats(c, 3, prims.cylinders.center.shape[0]),
                       mats(s, 2, prims.spheres.center.shape[0]))


def _clear_view(objects: L.StaticObjects, clearance: float = 22.0) -> L.StaticObjects:
    """Drops tall furniture (trees, poles) within ``clearance`` metres in front of the pole:
    installers keep the sensors' view free (kerbs and low hedges stay)."""

    def blocks(xy, top):
        r = math.hypot(xy[0], xy[1])
        return top > 1.5 and r < clearance and xy[0] > -2.0

    out = L.StaticObjects()
    out.boxes = [b for b in objects.boxes if not blocks(b[0][:2], b[0][2] + b[1][2])]
    out.cylinders = [c for c in objects.cylinders if not blocks(c[0], c[1][1])]
    out.spheres = [s for s in objects.spheres if not blocks(s[0][:2], s[0][2] + s[1])]
    return out


def _lift_objects(objects: L.StaticObjects, ground_z) -> L.StaticObjects:
    """Places furniture on the ground surface (object z given relative to the ground)."""
    out = L.StaticObjects()
    for c, h, yaw, m in objects.boxes:
        z = float(ground_z(c[0], c[1]))
        out.boxes.append((np.r_[c[:2], c[2] + z], h, yaw, m))
    for xy, (z0, z1), r, m in objects.cylinders:
        z = float(ground_z(xy[0], xy[1]))
        out.cylinders.append((xy, (z0 + z - 0.05, z1 + z), r, m))
    for c, r, m in objects.spheres:
        z = float(ground_z(c[0], c[1]))
        out.spheres.append((np.r_[c[:2], c[2] + z], r, m))
    return out


def _draw_lighting(rng) -> Lighting:
    weather = str(rng.choice(["clear", "partly", "overcast"], p=[0.55, 0.25, 0.2]))
    elev = math.radians(float(rng.uniform(10.0, 70.0)))
    az = float(rng.uniform(0, 2 * math.pi))
    sun_dir = np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)])
    e = math.sin(elev)
    sun_col = np.array([1.0, 0.9 + 0.08 * e, 0.75 + 0.2 * e])
    if weather == "clear":
        sun, sky, cloud = 1.0, float(rng.uniform(0.12, 0.3)), float(rng.uniform(0.0, 0.2))
        sky_col = np.array([0.8, 0.9, 1.12])
    elif weather == "partly":
        sun, sky, cloud = float(rng.uniform(0.4, 0.8)), float(rng.uniform(0.25, 0.45)), float(rng.uniform(0.3, 0.7))
        sky_col = np.array([0.9, 0.95, 1.05])
    else:
        sun, sky, cloud = 0.0, float(rng.uniform(0.5, 0.9)), 1.0
        sky_col = np.array([0.97, 1.0, 1.03])
    # sky radiance in the ground's units (a white Lambertian surface under the sky alone has
    # radiance = sky irradiance): a uniform sky has radiance ~ its irradiance; clear skies are
    # darker and bluer at the zenith and brighter at the horizon
    clear_z = np.array([0.35, 0.55, 1.0]) * 0.7
    clear_h = np.array([0.85, 0.92, 1.05]) * 1.5
    zenith = sky * (clear_z * (1 - cloud) + np.array([0.9, 0.92, 0.95]) * cloud)
    horizon = sky * (clear_h * (1 - cloud) + np.array([1.1, 1.1, 1.12]) * cloud)
    haze = float(np.exp(rng.uniform(math.log(400.0), math.log(4000.0))))
    return Lighting(sun_dir, sun * sun_col, sky * sky_col, zenith * float(rng.uniform(0.8, 1.2)),
                    horizon * float(rng.uniform(0.85, 1.15)), haze, cloud, weather)


def _draw_style(rng) -> CameraStyle:
    return CameraStyle(
        ev=float(rng.normal(0.0, 0.35)), wb=np.array([rng.uniform(0.88, 1.12), 1.0, rng.uniform(0.88, 1.12)]),
        saturation=float(rng.uniform(0.7, 1.2)), contrast=float(rng.uniform(0.85, 1.3)),
        black=float(rng.uniform(0.0, 0.04)), noise_a=float(np.exp(rng.uniform(math.log(1e-4), math.log(1.5e-3)))),
        noise_b=float(np.exp(rng.uniform(math.log(1e-6), math.log(2e-5)))),
        blur_sigma=float(rng.uniform(0.3, 1.2)), vignette=float(rng.uniform(0.0, 0.3)),
        jpeg_quality=int(rng.integers(70, 96)), image_offset_us=int(rng.integers(2000, 20000)))


def _draw_camera(rng, image_size, lidar_origin, cam_height_above_lidar) -> CameraSpec:
    W, H = image_size
    fx = DAIR_FX * W / 1920.0 * float(rng.uniform(0.99, 1.01))
    fy = fx / 0.9375 * (H / 1080.0) / (W / 1920.0)
    cx = W / 2 + float(rng.uniform(-15, 15)) * W / 1920.0
    cy = H / 2 + float(rng.uniform(-15, 15)) * H / 1080.0
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    yaw = math.radians(float(rng.uniform(-3.0, 3.0)))
    pitch = math.radians(float(rng.uniform(8.0, 16.0)))
    roll = math.radians(float(rng.uniform(-1.0, 1.0)))
    R_lidar_cam = _camera_axes(yaw, pitch, roll)
    C = np.asarray(lidar_origin, float) + np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3),
                                                     cam_height_above_lidar])
    R = R_lidar_cam.T
    return CameraSpec(K, (int(W), int(H)), geometry.make_transform(R, -R @ C))


def _camera_axes(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """(3, 3) camera axes (right, down, forward as columns) in the sensor frame: the optical
    axis ``yaw`` left of +x and ``pitch`` below horizontal, rolled by ``roll`` (radians)."""
    fwd = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    down = np.cross(fwd, right)
    # roll about the optical axis
    cr, sr = math.cos(roll), math.sin(roll)
    right, down = cr * right + sr * down, -sr * right + cr * down
    return np.stack([right, down, fwd], axis=1)


# ------------------------------------------------------------------------------------------
# The randomized distribution (SceneParams.randomize; ranges in irujax.sim.domain.WIDE)
# ------------------------------------------------------------------------------------------

E_SUNLIT = 1.5
"""Auto exposure of a typical sunlit frame (clear sky, mid-grey asphalt): the reference of the
night camera's longest exposure (``night_exposure_stops`` above it)."""

LAMP_INTENSITY = 0.06
"""A reference street lamp: irradiance at 1 m straight below it, in units of clear-sky direct
sun (about 50 lux on the road under a 9 m lamp)."""


def _wide_camera(S: dom.Sampler, image_size, center, height: float) -> CameraSpec:
    """A randomized camera at ``center`` (sensor frame), ``height`` metres above the ground:
    field of view, pixel aspect, principal point, yaw, pitch (capped so that the top image
    row still reaches the ground 30 m out), roll."""
    W, H = image_size
    fx = 0.5 * W / math.tan(0.5 * math.radians(S.uniform("camera_hfov")))
    fy = fx * S.uniform("camera_aspect")
    cx = W / 2 + S.uniform("camera_principal_offset") * W
    cy = H / 2 + S.uniform("camera_principal_offset") * H
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    # the top row's centre ray is atan(cy / fy) above the optical axis
    cap = math.degrees(math.atan2(height, 30.0) + math.atan2(cy, fy))
    pitch = math.radians(S.uniform("camera_pitch", hi=cap))
    yaw = math.radians(S.uniform("camera_yaw"))
    roll = math.radians(S.uniform("camera_roll"))
    R = _camera_axes(yaw, pitch, roll).T
    C = np.asarray(center, float)
    return CameraSpec(K, (int(W), int(H)), geometry.make_transform(R, -R @ C))


def _wide_lighting(S: dom.Sampler) -> Lighting:
    """Randomized sky: clear / partly cloudy / overcast days as ``_draw_lighting`` (wider sun
    elevations and haze), or night (no sun, a dim orange sky glow); wet roads."""
    rng = S.rng
    weather = S.choice("weather")
    night = weather == "night"
    # (at night the sun is off; its direction only sizes the movers' shadow bounding boxes,
    # so it stays high)
    elev = math.radians(45.0 if night else S.uniform("sun_elevation"))
    az = float(rng.uniform(0, 2 * math.pi))
    sun_dir = np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az),
                        math.sin(elev)])
    e = max(math.sin(elev), 0.0)
    sun_col = np.array([1.0, 0.9 + 0.08 * e, 0.75 + 0.2 * e])
    if weather == "clear":
        sun, sky, cloud = 1.0, float(rng.uniform(0.12, 0.3)), float(rng.uniform(0.0, 0.2))
        sky_col = np.array([0.8, 0.9, 1.12])
    elif weather == "partly":
        sun, sky = float(rng.uniform(0.4, 0.8)), float(rng.uniform(0.25, 0.45))
        cloud = float(rng.uniform(0.3, 0.7))
        sky_col = np.array([0.9, 0.95, 1.05])
    elif weather == "overcast":
        sun, sky, cloud = 0.0, float(rng.uniform(0.5, 0.9)), 1.0
        sky_col = np.array([0.97, 1.0, 1.03])
    else:  # night: urban sky glow of 0.2-2 lux
        sky = float(np.exp(rng.uniform(math.log(2e-6), math.log(2e-5))))
        sun, cloud = 0.0, float(rng.uniform(0, 1))
        sky_col = np.array([1.1, 0.95, 0.8])
    clear_z = np.array([0.35, 0.55, 1.0]) * 0.7
    clear_h = np.array([0.85, 0.92, 1.05]) * 1.5
    if night:
        zenith, horizon = sky * np.array([0.5, 0.5, 0.55]), sky * np.array([1.4, 1.2, 0.9])
    else:
        zenith = sky * (clear_z * (1 - cloud) + np.array([0.9, 0.92, 0.95]) * cloud)
        horizon = sky * (clear_h * (1 - cloud) + np.array([1.1, 1.1, 1.12]) * cloud)
    haze = S.uniform("haze_distance")
    wetness = S.uniform("wetness") if S.chance("wet") else 0.0
    return Lighting(sun_dir, sun * sun_col, sky * sky_col, zenith * float(rng.uniform(0.8, 1.2)),
                    horizon * float(rng.uniform(0.85, 1.15)), haze, cloud, weather, wetness=wetness)


def _wide_style(S: dom.Sampler, lighting: Lighting,
                lamps_xyz: np.ndarray) -> tuple[CameraStyle, WideLook]:
    """Randomized camera image formation and the extras of ``WideLook``: night lamps and
    exposure, wetness, motion blur, a burned-in timestamp."""
    rng = S.rng
    night = lighting.weather == "night"
    noise_a, noise_b = S.uniform("noise_shot"), S.uniform("noise_read")
    if night:  # high analogue gain amplifies both noise terms
        g = S.uniform("night_noise_gain")
        noise_a, noise_b = noise_a * g, noise_b * g
    style = CameraStyle(
        ev=S.uniform("exposure_offset"),
        wb=np.array([S.uniform("white_balance"), 1.0, S.uniform("white_balance")]),
        saturation=S.uniform("saturation"), contrast=S.uniform("contrast"),
        black=S.uniform("black_level"), noise_a=noise_a, noise_b=noise_b,
        blur_sigma=S.uniform("optics_blur"), vignette=S.uniform("vignetting"),
        jpeg_quality=int(S.uniform("jpeg_quality")), image_offset_us=int(rng.integers(2000, 20000)))
    lamps = cap = None
    if night:
        power = S.uniform("street_light_power") * LAMP_INTENSITY
        warm = np.array([1.0, 0.85, 0.6]) if rng.random() < 0.6 else np.array([0.95, 1.0, 1.05])
        n = len(lamps_xyz)
        scale = power * rng.uniform(0.8, 1.2, n)[:, None] * warm[None, :]
        lamps = np.c_[np.asarray(lamps_xyz, float).reshape(n, 3), scale]
        cap = E_SUNLIT * 2.0 ** S.uniform("night_exposure_stops")
    blur_px = S.uniform("motion_blur_length") if S.chance("motion_blur") else 0.0
    stamp = None
    if S.chance("timestamp"):
        stamp = (S.choice("timestamp_corner"), S.uniform("timestamp_height"),
                 S.choice("timestamp_colour"))
    look = WideLook(lamps=lamps, wetness=lighting.wetness, wet_seed=float(rng.uniform(0, 1000)),
                    exposure_cap=cap, motion_blur_px=blur_px,
                    motion_blur_angle=float(rng.uniform(0, math.pi)), timestamp=stamp)
    return style, look


VIEW_NAMES = frozenset({
    "camera_height", "camera_hfov", "camera_aspect", "camera_principal_offset", "camera_pitch",
    "camera_yaw", "camera_roll", "weather", "sun_elevation", "haze_distance", "wet", "wetness",
    "noise_shot", "noise_read", "night_noise_gain", "exposure_offset", "white_balance",
    "saturation", "contrast", "black_level", "optics_blur", "vignetting", "jpeg_quality",
    "street_light_power", "night_exposure_stops", "motion_blur", "motion_blur_length",
    "timestamp", "timestamp_corner", "timestamp_height", "timestamp_colour"})
"""The names ``_wide_camera``, ``_wide_lighting`` and ``_wide_style`` draw (a new view redraws
them)."""


def _lamp_positions(layout: L.Layout, ground_z) -> np.ndarray:
    """(K, 3) street-lamp heads of the layout on the ground surface."""
    if not layout.lamps:
        return np.zeros((0, 3))
    xyz = np.asarray(layout.lamps, float)
    return np.c_[xyz[:, :2], xyz[:, 2] + ground_z(xyz[:, 0], xyz[:, 1])]


def _wide_rig(S: dom.Sampler, image_size, z_pole: float, params: SceneParams):
    """Randomized mounting: camera height, the LiDAR below or beside it, the LiDAR and the
    camera. Returns ``(lidar, camera)``."""
    rng = S.rng
    h_cam = S.uniform("camera_height")
    if S.choice("lidar_mount") == "below":
        dz = S.uniform("lidar_below_drop")
        off = np.array([S.uniform("lidar_below_offset"), S.uniform("lidar_below_offset"), dz])
    else:
        dz = S.uniform("lidar_beside_drop")
        side = 1.0 if rng.random() < 0.5 else -1.0
        lateral = side * S.uniform("lidar_beside_lateral")
        off = np.array([float(rng.uniform(-0.2, 0.2)), lateral, dz])
    h_lidar = h_cam - dz
    lidar_origin = np.array([0.0, 0.0, z_pole + h_lidar])
    lidar = lidar_mod.draw_wide_lidar(S, lidar_origin, h_lidar,
                                      jitter=True if params.lidar_jitter else None)
    camera = _wide_camera(S, image_size, lidar_origin + off, h_cam)
    return lidar, camera


def make_scene(
    seed: int,
    *,
    frames: int = 100,
    image_size: tuple[int, int] = (1920, 1080),
    params: SceneParams | None = None,
    name: str | None = None,
    intersection: str | None = None,
) -> Scene:
    """Draws a complete scene from ``seed`` (see the module docstring).

    Args:
      seed: non-negative integer (the same seed gives the same scene); a benchmark scene by
        name is ``irujax.sim.scene_by_name``.
      frames: number of 10 Hz frames the traffic is simulated for.
      image_size: (width, height) of the camera.
      params: what to draw (``SceneParams()``: everything random).
      name: a display name (defaults to ``seed<N>``).
      intersection: ``intersection_loc`` written into the dataset (defaults to ``simNNNNNN``).
    """
    if isinstance(seed, str) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {seed!r} (a benchmark scene by name: "
                        "irujax.sim.scene_by_name)")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    params = params or SceneParams()
    wide = params.randomize
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(8)]
    r_layout, r_mat, r_sensor, r_light, r_style, r_traffic, r_world, _ = streams
    # randomized: every group draws through a recording sampler on its own stream
    groups = (r_layout, r_mat, r_sensor, r_light, r_style)
    S_layout, S_mat, S_sensor, S_light, S_style = (
        [dom.Sampler(r) for r in groups] if wide else [None] * 5)
    layout = L.build_layout(r_layout, params.layout, sampler=S_layout)

    # ground: -1.7 m +- 0.12 at the pole, slight slope, crown across the main road
    a0 = layout.arms[0]
    n0 = a0.n
    crown = -float(r_sensor.uniform(0.0, 1.2e-4))
    z_pole = -1.7 + float(r_sensor.uniform(-0.12, 0.12))
    sx, sy = (float(v) for v in r_sensor.uniform(-0.008, 0.008, 2))
    c_axis = float(n0 @ layout.center)
    coef = np.array([0.0, sx, sy, crown, n0[0], n0[1], c_axis])
    coef[0] = z_pole - (crown * c_axis**2)  # z_g(0, 0) = z_pole
    ground = rc.Ground(jnp.asarray(coef, jnp.float32))

    def gz(x, y):
        z0, sx_, sy_, k, ax, ay, c = coef
        return z0 + sx_ * np.asarray(x) + sy_ * np.asarray(y) + k * (ax * np.asarray(x) + ay * np.asarray(y) - c) ** 2

    if wide:
        materials = surface.draw_wide_materials(S_mat, layout.sidewalk_width)
    else:
        materials = surface.draw_base_materials(r_mat, layout.sidewalk_width)
    tables = surface.build_tables(layout.decals, layout.road_polygon, materials)
    objects = _lift_objects(_clear_view(layout.objects), gz)
    world = static_world(objects)

    look = drawn = None
    if wide:
        lidar, camera = _wide_rig(S_sensor, image_size, z_pole, params)
        lighting = _wide_lighting(S_light)
        lidar = dataclasses.replace(lidar, wetness=lighting.wetness)
        style, look = _wide_style(S_style, lighting, _lamp_positions(layout, gz))
        drawn = dom.merged(S_layout, S_mat, S_sensor, S_light, S_style)
    else:
        h_cam = float(r_sensor.uniform(5.5, 8.0))
        dz = float(r_sensor.uniform(0.2, 1.0))
        h_lidar = h_cam - dz
        lidar_origin = np.array([0.0, 0.0, z_pole + h_lidar])
        lidar = lidar_mod.draw_lidar(r_sensor, lidar_origin, h_lidar, num_lines=params.lidar_lines,
                                     azimuth_step_deg=params.lidar_azimuth_step,
                                     density_scale=params.lidar_density_scale,
                                     jitter=params.lidar_jitter, profile=params.lidar_profile)
        camera = _draw_camera(r_sensor, image_size, lidar_origin, dz)
        lighting = _draw_lighting(r_light)
        style = _draw_style(r_style)
    plan = traffic_mod.simulate_traffic(r_traffic, layout, frames, busy=params.busy)
    gt = L.layout_vector_map(layout, gz)
    yaw = float(r_world.uniform(0, 2 * math.pi))
    t = np.array([r_world.uniform(2000, 3500), r_world.uniform(1000, 2000), r_world.uniform(19.0, 22.0)])
    T_world_lidar = geometry.make_transform(geometry.rotation_z(yaw), t)
    start = BASE_TIMESTAMP_US + int(r_world.integers(0, 200 * 86400)) * 1_000_000
    name = name or f"seed{seed}"
    meta = dict(gt.meta)
    meta.update(intersection=intersection or f"sim{seed % 1_000_000:06d}", scene=name, seed=int(seed))
    gt = VectorMap(gt.elements, frame=gt.frame, meta=meta)
    return Scene(name=name, seed=int(seed), intersection=intersection or f"sim{seed % 1_000_000:06d}",
                 params=params, layout=layout, ground=ground, ground_coef=coef, tables=tables,
                 materials=materials, static=world, camera=camera, lidar=lidar, lighting=lighting,
                 style=style, traffic=plan, gt_map=gt, T_world_lidar=T_world_lidar, start_time_us=start,
                 num_frames=frames, look=look, domain=drawn)


def with_new_view(scene: Scene, rng: np.random.Generator, *, image_size: tuple[int, int] | None = None) -> Scene:
    """The same intersection and traffic seen by a redrawn camera (height, pose, intrinsics),
    lighting and camera style: cheap extra diversity for training images. A randomized scene
    redraws them from the randomized distribution (its ``domain`` records the new draws in
    place of the old camera, lighting and style ones)."""
    size = image_size or scene.camera.image_size
    z_ground = float(scene.ground_z(0.0, 0.0))
    if scene.params.randomize:
        S = dom.Sampler(rng)
        h_cam = S.uniform("camera_height")
        camera = _wide_camera(S, size, np.array([0.0, 0.0, z_ground + h_cam]), h_cam)
        lighting = _wide_lighting(S)
        style, look = _wide_style(S, lighting, _lamp_positions(scene.layout, scene.ground_z))
        drawn = {k: v for k, v in (scene.domain or {}).items() if k not in VIEW_NAMES}
        drawn.update(S.drawn)
        return dataclasses.replace(scene, camera=camera, lighting=lighting, style=style, look=look,
                                   domain=drawn)
    h_cam = float(rng.uniform(5.5, 8.0))
    origin = np.array([0.0, 0.0, z_ground + h_cam - 0.5])
    camera = _draw_camera(rng, size, origin, 0.5)
    return dataclasses.replace(scene, camera=camera, lighting=_draw_lighting(rng), style=_draw_style(rng))
