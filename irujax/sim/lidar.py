"""Roadside LiDAR model: horizon-dense beam table, intensity, drop-outs, noise (SIMULATOR.md §2-3).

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
