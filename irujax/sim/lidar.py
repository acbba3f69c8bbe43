"""Roadside LiDAR model: horizon-dense beam table, intensity, drop-outs, noise.

**Beam table.** A static LiDAR at height ``h`` with elevation spacing ``dθ(d)`` and azimuth
step ``dφ`` puts ``ρ(d) = h / ((h² + d²) · d · dθ · dφ)`` points per m² on flat ground at
distance ``d``. ``elevation_table`` inverts that: starting at the lowest beam it places each next
beam ``dθ(d) = h / ((h² + d²) d ρ(d) dφ)`` higher, for a target density ``ρ(d)`` (default: the
paper's Table 5 interpolated, scaled, see ``target_density``), until the ground band ends; the
far ground and the upper field of view get coarse fixed steps. The table is explicit (degrees,
as firmware stores it).

**Intensity** (calibrated reflectivity; the sensor removes the 1/R² term, the incidence term
stays): ``r = ρ_d cos α + ρ_retro cos(α)^0.3`` (glass beads in paint retro-reflect towards
grazing), reported as ``I = clip(gain · r^γ, 0, 1)`` with a per-sensor gain 5-8 and γ near 1,
times log-normal noise, quantised to k/255. (A real DAIR-V2X-C infrastructure scan has ground
intensity medians falling from ~0.25 at 15-25 m to ~0.06 at 55-65 m and paint saturating near
1.0; the defaults reproduce that.)

**Drop-outs.** A return needs raw power ``r / R² · exp(-2 κ R)`` above the power of a 10 %
target at ``R_min`` (300-360 m: aged asphalt returns to well past 65 m, the darkest fresh asphalt
(ρ 0.07) seen from a 5 m pole fades out near 65 m, and all asphalt by ~130 m); around the
threshold the keep probability is
logistic in the SNR (width 0.2), plus a random drop of 1-3 %.

**Noise.** Range noise ``σ = σ0 + k R`` (1.5-2 cm + 2e-4 R), growing as the SNR falls;
optional per-frame angular jitter of the beams (0.01-0.03°).

Those are the default (DAIR-like) sensor's numbers. ``draw_wide_lidar`` draws a randomized one
(``irujax.sim.domain.WIDE``): uniform or horizon-dense tables of 32-300 lines, 25-45° x
60-180° fields of view, one of four intensity curves (``curve_intensity``) scaled to a drawn
asphalt level, 8-bit or float intensities stored as [0, 1] floats, 0-255 floats or uint8,
wider drop-out, noise and threshold ranges, and a wet road's weaker ground returns.
"""

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class LidarSpec:
    """One roadside LiDAR.

    Attributes:
      elevations_deg: (L,) beam elevations in the sensor frame, ascending (explicit table).
      azimuths_deg: (C,) column azimuths, ascending (0 = sensor +x, positive = left).
      origin: (3,) sensor centre in the virtual-LiDAR frame, metres.
      R_tilt: (3, 3) sensor axes in the virtual-LiDAR frame (small tilt).
      max_range: returns beyond this are dropped (280 m).
      fov_deg: horizontal field of view the cloud is cropped to (±fov/2).
      gain, gamma: intensity mapping ``clip(gain · r^gamma)``.
      intensity_noise: log-normal sigma of the intensity.
      rho_min, r_min: detection threshold: a ``rho_min`` target is just detected at ``r_min``.
      threshold_width: logistic width of the keep probability in SNR units.
      random_drop: probability of dropping any return.
      range_sigma0, range_sigma_k: range noise ``σ0 + k R`` (metres).
      atmosphere: two-way attenuation coefficient κ (1/m).
      divergence_deg: beam divergence (spot size on the ground).
      jitter_deg: per-frame angular jitter sigma (0 = a repeating scan pattern).
      intensity_curve: ``"default"`` (the mapping above, as the benchmark scenes have it) or
        one of ``CURVES`` (randomized scenes; ``curve_params`` parametrise it, see
        ``curve_intensity``).
      curve_params: (a, b, c) of the curve.
      quantized: intensities in steps of 1/255 (else float32).
      intensity_storage: how the PCD stores intensity: ``"float"`` in [0, 1], ``"float255"``
        in [0, 255] or ``"uint8"`` (``irujax.io.encode_pcd``); readers normalise all three.
      wetness: a water film on the road (weaker diffuse and retro returns from the ground).
    """

    elevations_deg: np.ndarray
    azimuths_deg: np.ndarray
    origin: np.ndarray
    R_tilt: np.ndarray
    max_range: float = 280.0
    fov_deg: float = 100.0
    gain: float = 6.5
    gamma: float = 1.0
    intensity_noise: float = 0.15
    rho_min: float = 0.1
    r_min: float = 330.0
    threshold_width: float = 0.2
    random_drop: float = 0.02
    range_sigma0: float = 0.017
    range_sigma_k: float = 2e-4
    atmosphere: float = 0.001
    divergence_deg: float = 0.06
    jitter_deg: float = 0.0
    intensity_curve: str = "default"
    curve_params: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quantized: bool = True
    intensity_storage: str = "float"
    wetness: float = 0.0

    @property
    def num_rays(self) -> int:
        return len(self.elevations_deg) * len(self.azimuths_deg)

    def directions(self) -> np.ndarray:
        """(L*C, 3) unit ray directions in the virtual-LiDAR frame, row-major (line, column)."""
        el = np.radians(np.asarray(self.elevations_deg, float))[:, None]
        az = np.radians(np.asarray(self.azimuths_deg, float))[None, :]
        d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                      np.broadcast_to(np.sin(el), (el.shape[0], az.shape[1]))], -1).reshape(-1, 3)
        return d @ np.asarray(self.R_tilt, float).T


_BAND_CENTRES = np.array([20.0, 30.0, 40.0, 50.0, 60.0])
DENSITY_PROFILES: dict[str, np.ndarray] = {
    # the paper's Table 5
    "paper": np.array([54.0, 42.0, 25.0, 20.0, 11.0]),
    # measured here on one real DAIR-V2X-C infrastructure scan (frame 001366, 53,653 points;
    # ground = |z + 1.72| < 0.25 m; area = band ring within ±50°): far steeper (18:1)
    "dair_c": np.array([29.6, 13.0, 6.1, 4.0, 1.6]),
}
"""Single-frame ground density (pts/m²) in the 10 m bands centred at 20, 30, ..., 60 m."""
DEFAULT_SCALE = {"paper": 0.7, "dair_c": 1.0}
"""Scale of each profile used for beam tables: the paper's densities times 70 % fit a cloud of
~70-80k points (see ``target_density``); the DAIR-V2X-C profile is used as measured."""


def profile_density(d: "float | np.ndarray", profile: str = "paper", scale: float = 1.0) -> np.ndarray:
    """A density profile as a function of distance: log-linear between band centres,
    extrapolated outside with the end bands' log slope; times ``scale``."""
    if profile not in DENSITY_PROFILES:
        raise ValueError(f"unknown density profile {profile!r}; known: {sorted(DENSITY_PROFILES)}")
    v = np.log(DENSITY_PROFILES[profile])
    d = np.asarray(d, float)
    logd = np.interp(d, _BAND_CENTRES, v)
    near_slope = (v[1] - v[0]) / 10.0  # per metre
    far_slope = min((v[-1] - v[-2]) / 10.0, -1.0 / 25.5)
    logd = np.where(d < 20.0, v[0] + (d - 20.0) * near_slope, logd)
    logd = np.where(d > 60.0, v[-1] + (d - 60.0) * far_slope, logd)
    return np.asarray(scale * np.exp(logd))


def paper_density(d: "float | np.ndarray", scale: float = 1.0) -> np.ndarray:
    """The paper's Table 5 (54/42/25/20/11 pts/m² in the bands centred at 20..60 m) as a
    function of distance (``profile_density(d, "paper", scale)``)."""
    return profile_density(d, "paper", scale)


def target_density(d: "float | np.ndarray", scale: float = 0.7, profile: str = "paper") -> np.ndarray:
    """The beam table's design density: ``scale`` times the profile, raised by up to 40 % from
    40 to 60 m, where weak asphalt returns start to drop out and vehicle shadows grow (so that
    the *measured* density keeps the profile's shape)."""
    d = np.asarray(d, float)
    boost = 1.0 + 0.4 * np.clip((d - 40.0) / 20.0, 0.0, 1.0)
    return np.asarray(profile_density(d, profile, scale) * boost)


PAPER_TABLE5 = {"15-25": 54.0, "25-35": 42.0, "35-45": 25.0, "45-55": 20.0, "55-65": 11.0}
"""The paper's single-intersection ground density per distance band (pts/m²)."""


def elevation_table(
    height: float,
    *,
    num_lines: int = 300,
    fov_deg: tuple[float, float] = (-20.0, 20.0),
    azimuth_step_deg: float = 0.2,
    density=None,
    d_far: float = 75.0,
    far_step_deg: float = 0.45,
    upper_step_deg: float = 0.25,
    min_step_deg: float = 0.02,
    max_step_deg: float = 0.6,
) -> np.ndarray:
    """Beam elevations (degrees, ascending) whose single-frame flat-ground density follows
    ``density(d)`` pts/m² for a sensor ``height`` m above the ground.

    Integrates ``dN/dθ = 1/dθ(θ)`` from the bottom of the field of view up to the depression
    angle of ``d_far``; from there to the horizon the lines are ``far_step_deg`` apart (far
    ground returns little: asphalt drops out beyond ~80 m), and above the horizon
    ``upper_step_deg`` apart up to the top of the field of view (buildings and trees there need
    no fine spacing); ``num_lines`` is the maximum (300 as DAIR's): lines that would not fit
    are not made, and if the upper part would need more than the lines left, the lines left
    are spread evenly over it. Raises ``ValueError`` if the ground band alone needs more than
    ``num_lines`` lines.
    """
    if density is None:
        density = target_density
    lo, hi = fov_deg
    dphi = math.radians(azimuth_step_deg)
    th = math.radians(lo)
    top_ground = -math.atan2(height, d_far)
    lines = [lo]
    while True:
        d = height / math.tan(-th) if th < -1e-6 else 1e9
        step = height / ((height**2 + d**2) * d * float(density(d)) * dphi)
        step = min(max(step, math.radians(min_step_deg)), math.radians(max_step_deg))
        th += step
        if th >= top_ground or th >= math.radians(hi):
            break
        lines.append(math.degrees(th))
    if len(lines) > num_lines:
        raise ValueError(f"the ground band needs {len(lines)} lines > {num_lines}")
    far = list(np.arange(lines[-1] + far_step_deg, 0.0, far_step_deg))
    lines += far[: max(0, num_lines - len(lines))]
    rest = num_lines - len(lines)
    if rest > 0:
        n_up = int(math.floor((hi - lines[-1]) / upper_step_deg))
        if n_up > rest:
            lines += list(np.linspace(lines[-1], hi, rest + 1)[1:])
        else:
            lines += list(lines[-1] + upper_step_deg * np.arange(1, n_up + 1))
    return np.asarray(lines, np.float64)


def draw_lidar(rng: np.random.Generator, origin: np.ndarray, height: float, *,
               num_lines: int = 300, azimuth_step_deg: float = 0.2,
               density_scale: float | None = None, jitter: bool = False,
               profile: str = "paper") -> LidarSpec:
    """A randomised DAIR-like roadside LiDAR (100° x 40°, 300 lines, horizon-dense).

    The 40° vertical field of view is pitched down just enough for the lowest beam to reach
    the ground 13-15 m out (a level ±20° sensor on a 7.5 m pole would see nothing closer than
    20 m); the table is given in the level frame. A further small tilt (±1°) is applied to the
    rays.
    """
    d_near = float(rng.uniform(13.0, 15.0))
    pitch = max(0.0, math.degrees(math.atan2(height, d_near)) - 20.0)
    tilt = np.radians(rng.uniform(-1.0, 1.0, 2))
    cx, sx = math.cos(tilt[0]), math.sin(tilt[0])
    cy, sy = math.cos(tilt[1]), math.sin(tilt[1])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    base = DEFAULT_SCALE[profile] if density_scale is None else density_scale
    scale = base * float(rng.uniform(0.97, 1.08))
    el = elevation_table(height, num_lines=num_lines, azimuth_step_deg=azimuth_step_deg,
                         fov_deg=(-20.0 - pitch, 20.0 - pitch),
                         density=lambda d: target_density(d, scale, profile))
    half = 50.0
    az = np.arange(-half, half + 1e-9, azimuth_step_deg)
    return LidarSpec(
        elevations_deg=el, azimuths_deg=az, origin=np.asarray(origin, float), R_tilt=Ry @ Rx,
        gain=float(rng.uniform(5.0, 8.0)), gamma=float(rng.uniform(0.9, 1.1)),
        intensity_noise=float(rng.uniform(0.1, 0.2)), r_min=float(rng.uniform(300.0, 360.0)),
        random_drop=float(rng.uniform(0.01, 0.03)), range_sigma0=float(rng.uniform(0.015, 0.02)),
        atmosphere=float(rng.uniform(0.0005, 0.002)), divergence_deg=float(rng.uniform(0.04, 0.09)),
        jitter_deg=float(rng.uniform(0.01, 0.03)) if jitter else 0.0)


# ------------------------------------------------------------------------------------------
# The randomized LiDAR (SceneParams.randomize; ranges in irujax.sim.domain.WIDE)
# ------------------------------------------------------------------------------------------

CURVES = ("linear", "range_falloff", "log", "knee")
"""Reflectivity -> intensity curves of randomized LiDARs (see ``curve_intensity``)."""

WET_RHO, WET_RETRO = 0.5, 0.7
"""A water film of wetness w scales ground returns' diffuse reflectivity by ``1 - WET_RHO w``
and their retro-reflection by ``1 - WET_RETRO w`` (specular loss; beads under water)."""


def wide_param_vector(spec: LidarSpec) -> np.ndarray:
    """(8,) float32 of a randomized LiDAR's curve for the renderer: curve index, a, b, c,
    quantized, ground diffuse and retro factors of the wetness, 0."""
    a, b, c = spec.curve_params
    w = spec.wetness
    return np.array([CURVES.index(spec.intensity_curve), a, b, c, float(spec.quantized),
                     1.0 - WET_RHO * w, 1.0 - WET_RETRO * w, 0.0], np.float32)


REF_RHO = 0.12
"""The reference target of ``lidar_asphalt_level``: a 12 % diffuse patch of ground 30 m out."""


def reference_reflectivity(height: float) -> tuple[float, float]:
    """(calibrated reflectivity r, range R) of the reference target for a sensor ``height``
    metres above flat ground: ``r = REF_RHO cos α`` at 30 m ground distance."""
    R = math.hypot(height, 30.0)
    return REF_RHO * height / R, R


def curve_intensity(r, R, curve, a, b, c, xp=np):
    """Intensity (before noise, clipping and quantisation) of calibrated reflectivity ``r`` at
    range ``R`` for curve ``CURVES[curve]``:

    - ``linear``: ``a r^b`` (gain a, exponent b; clipped at 1 later: a calibrated,
      reflectivity-saturated scale);
    - ``range_falloff``: ``a r (b / R)^c`` (raw intensity, not range compensated: reference
      range b, exponent c);
    - ``log``: ``log(1 + a r) / log(1 + a b)`` (low values boosted; 1 at ``r = b``);
    - ``knee``: ``a r`` up to the knee level b, above it ``b + (1 - b)(1 - exp(-(a r - b) /
      ((1 - b) c)))`` (diffuse targets linear, retro-reflectors compressed into [b, 1]).

    ``xp`` is ``numpy`` or ``jax.numpy``; ``curve`` is an int (that curve alone is evaluated)
    or an array (all four are, and selected elementwise).
    """
    r = xp.maximum(r, 1e-6)

    def lin():
        return a * xp.power(r, b)

    def fall():
        return a * r * xp.power(b / xp.maximum(R, 1e-3), c)

    def lg():
        return xp.log1p(a * r) / xp.log1p(xp.maximum(a * b, 1e-12))

    def kn():
        x = a * r
        over = xp.maximum(x - b, 0.0) / xp.maximum((1.0 - b) * c, 1e-6)
        return xp.where(x <= b, x, b + (1.0 - b) * (1.0 - xp.exp(-over)))

    fns = (lin, fall, lg, kn)
    if isinstance(curve, (int, np.integer)):
        return fns[int(curve)]()
    return xp.where(curve == 0, lin(),
                    xp.where(curve == 1, fall(), xp.where(curve == 2, lg(), kn())))


def _wide_curve(S, height: float) -> tuple[str, tuple[float, float, float]]:
    """A randomized intensity curve whose reference target reads ``lidar_asphalt_level``."""
    name = S.choice("lidar_intensity_curve")
    level = S.uniform("lidar_asphalt_level")
    r_ref, R_ref = reference_reflectivity(height)
    if name == "linear":
        g = S.uniform("lidar_gamma")
        return name, (level / r_ref**g, g, 0.0)
    if name == "range_falloff":
        p = S.uniform("lidar_range_exponent")
        return name, (level / r_ref, R_ref, p)
    if name == "log":
        # log(1 + a r_ref) / log(1 + a b) = level  ->  b; a is lowered where a dim level would
        # put the saturation point b beyond 1e13 x the reference (float32 overflow)
        c = min(S.uniform("lidar_log_knee"), math.expm1(30.0 * level))
        a = c / r_ref
        b = math.expm1(math.log1p(c) / level) / a
        return name, (a, b, 0.0)
    knee = S.uniform("lidar_knee_level")
    comp = S.uniform("lidar_knee_compression")
    gain = level / r_ref
    return name, (gain, max(knee, min(level * 1.01, 0.95)), comp)


def draw_wide_lidar(S, origin: np.ndarray, height: float, *,
                    jitter: bool | None = None) -> LidarSpec:
    """A randomized roadside LiDAR (``irujax.sim.domain.WIDE``, group lidar).

    Beam table: horizon-dense (``elevation_table`` to a scaled density profile; the scale is
    lowered until the table fits its lines) or uniform; vertical field of view 25-45° whose
    lowest beam meets the ground 8-20 m out; horizontal field of view 60-180°; a few dead
    lines; the azimuth step raised where lines x columns would exceed
    ``domain.MAX_LIDAR_RAYS``. Intensity: one of ``CURVES`` scaled so that the reference
    target reads the drawn level, noise, 8-bit steps or float, and a PCD storage. Detection
    threshold, drop-out, range noise, attenuation, divergence and jitter from wider ranges.

    Args:
      S: the sensor group's ``domain.Sampler``.
      origin: (3,) sensor centre, virtual-LiDAR frame.
      height: sensor height above the ground, metres.
      jitter: force per-frame jitter on (True) or draw it (None).
    """
    from irujax.sim import domain as dom

    rng = S.rng
    table = S.choice("lidar_beam_table")
    vfov = S.uniform("lidar_vertical_fov")
    d_near = S.uniform("lidar_near_ground")
    lo = -math.degrees(math.atan2(height, d_near))
    hi = lo + vfov
    az_fov = S.uniform("lidar_azimuth_fov")
    step = S.uniform("lidar_azimuth_step")
    if table == "uniform":
        n = int(S.uniform("lidar_lines_uniform"))
        step = max(step, az_fov / (dom.MAX_LIDAR_RAYS // n - 1))
        el = np.linspace(lo, hi, n)
    else:
        n = int(S.uniform("lidar_lines_dense"))
        step = max(step, az_fov / (dom.MAX_LIDAR_RAYS // n - 1))
        profile = S.choice("lidar_density_profile")
        scale = DEFAULT_SCALE[profile] * S.uniform("lidar_density_scale")
        while True:
            try:
                el = elevation_table(height, num_lines=n, azimuth_step_deg=step, fov_deg=(lo, hi),
                                     density=lambda d, sc=scale: target_density(d, sc, profile))
                break
            except ValueError:
                scale *= 0.8
    dead = S.uniform("lidar_dead_lines")
    k = int(round(dead * len(el)))
    if k:
        el = np.delete(el, rng.choice(len(el), size=k, replace=False))
    tilt = np.radians([S.uniform("lidar_tilt"), S.uniform("lidar_tilt")])
    cx, sx = math.cos(tilt[0]), math.sin(tilt[0])
    cy, sy = math.cos(tilt[1]), math.sin(tilt[1])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    half = 0.5 * az_fov
    az = np.arange(-half, half + 1e-9, step)
    curve, params = _wide_curve(S, height)
    storage = S.choice("lidar_intensity_storage")
    quantized = True if storage == "uint8" else S.chance("lidar_quantized")
    jit = S.chance("lidar_jitter") if jitter is None else jitter
    return LidarSpec(
        elevations_deg=np.asarray(el, np.float64), azimuths_deg=az,
        origin=np.asarray(origin, float), R_tilt=Ry @ Rx, fov_deg=float(az_fov),
        gain=float(params[0]),
        gamma=float(params[1]) if curve == "linear" else 1.0,
        intensity_noise=S.uniform("lidar_intensity_noise"), r_min=S.uniform("lidar_r_min"),
        random_drop=S.uniform("lidar_random_drop"), range_sigma0=S.uniform("lidar_range_sigma0"),
        range_sigma_k=S.uniform("lidar_range_sigma_k"), atmosphere=S.uniform("lidar_atmosphere"),
        divergence_deg=S.uniform("lidar_divergence"),
        jitter_deg=float(rng.uniform(0.01, 0.03)) if jit else 0.0,
        intensity_curve=curve, curve_params=tuple(float(x) for x in params),
        quantized=bool(quantized), intensity_storage=storage)
