"""Domain randomization: the wide scene distribution the segmentation networks train on.

The default scene distribution (``SceneParams(randomize=False)``) is one look: a DAIR-like rig
(6.5 m pole, 47° camera, 300-line horizon-dense LiDAR), Chinese markings, daylight, a textured
asphalt, one intensity scale. It stays exactly as it was (the benchmark scenes are drawn from
it). ``SceneParams(randomize=True)`` draws every scene from the wide distribution below
instead, so that networks trained on it meet unseen rigs, junctions, markings, renderers and
LiDARs as one more sample of what they were trained on.

``WIDE`` is the one table of the wide distribution: a name per randomized quantity, its range
(or options with probabilities), unit, group and meaning. The scene builders draw every
randomized quantity through a ``Sampler`` by its name, which checks the draw against the table
and records it, so the table, the drawn values (``Scene.domain``, written to
``ground_truth/scene.json``) and ``docs/simulator.md`` cannot drift apart.

Groups: ``rig`` (camera and LiDAR mounting, camera intrinsics), ``geometry`` (junction shape,
lanes, kerbs, medians, islands), ``markings`` (paint sizes, patterns, colours, wear, ghosts,
distractors), ``rendering`` (ground materials, light, weather, camera image formation) and
``lidar`` (beam table, field of view, intensity curve and scale, drop-outs, noise, bright
kerbs and sidewalks).

>>> s = Sampler(__import__("numpy").random.default_rng(0))
>>> 4.0 <= s.uniform("camera_height") <= 9.0
True
>>> sorted(s.drawn)
['camera_height']
"""

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class Uniform:
    """A continuous (or integer) range, drawn uniformly (or log-uniformly) by default.

    Attributes:
      lo, hi: inclusive bounds.
      unit: the unit of the value ("" for none).
      group: rig / geometry / markings / rendering / lidar.
      what: what the value is.
      log: draw log-uniformly.
      integer: draw an integer in [lo, hi].
    """

    lo: float
    hi: float
    unit: str
    group: str
    what: str
    log: bool = False
    integer: bool = False

    def contains(self, value) -> bool:
        v = float(value)
        ok = self.lo - 1e-9 <= v <= self.hi + 1e-9
        return ok and (not self.integer or float(v).is_integer())


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of ``options`` with probabilities ``p`` (None: equal)."""

    options: tuple
    p: tuple | None
    group: str
    what: str

    def contains(self, value) -> bool:
        v = tuple(value) if isinstance(value, (list, tuple, np.ndarray)) else value
        return v in self.options

    def probabilities(self) -> tuple[float, ...]:
        n = len(self.options)
        return tuple(self.p) if self.p is not None else (1.0 / n,) * n


@dataclasses.dataclass(frozen=True)
class Chance:
    """A yes/no draw with probability ``p`` of yes."""

    p: float
    group: str
    what: str

    def contains(self, value) -> bool:
        return isinstance(value, (bool, np.bool_))


Spec = Uniform | Choice | Chance

_R, _G, _M, _N, _L = "rig", "geometry", "markings", "rendering", "lidar"

WIDE: dict[str, Spec] = {
    # --- rig ---------------------------------------------------------------------------
    "camera_height": Uniform(4.0, 9.0, "m", _R, "camera above the ground at the pole"),
    "camera_hfov": Uniform(30.0, 80.0, "deg", _R, "horizontal field of view (sets fx)"),
    "camera_aspect": Uniform(0.94, 1.07, "", _R,
                             "pixel aspect fy / fx (DAIR's resampled frames: 1.067)"),
    "camera_principal_offset": Uniform(-0.03, 0.03, "", _R,
                                       "principal point offset, fraction of width / height"),
    "camera_pitch": Uniform(5.0, 25.0, "deg", _R,
                            "optical axis below horizontal, capped so that the top image row "
                            "still reaches the ground 30 m out (an installer aims at the "
                            "junction)"),
    "camera_yaw": Uniform(-6.0, 6.0, "deg", _R,
                          "optical axis left of the LiDAR's x axis (which looks at the junction "
                          "within ±8°)"),
    "camera_roll": Uniform(-3.0, 3.0, "deg", _R, "roll about the optical axis"),
    "corner_look": Uniform(-30.0, 30.0, "deg", _R,
                           "corner pole: the sensors' heading off the junction centre (aimed "
                           "across the junction; approach poles: within ±8°)"),
    "lidar_mount": Choice(("below", "beside"), (0.6, 0.4), _R, "LiDAR position on the pole"),
    "lidar_below_drop": Uniform(0.2, 1.5, "m", _R, "below mount: LiDAR under the camera"),
    "lidar_below_offset": Uniform(-0.3, 0.3, "m", _R,
                                  "below mount: horizontal camera offset (x and y)"),
    "lidar_beside_lateral": Uniform(0.4, 1.5, "m", _R,
                                    "beside mount: sideways distance to the camera (either side)"),
    "lidar_beside_drop": Uniform(-0.3, 0.3, "m", _R, "beside mount: height difference"),
    "lidar_tilt": Uniform(-2.0, 2.0, "deg", _R, "LiDAR roll and pitch (each)"),
    # --- geometry ----------------------------------------------------------------------
    "junction": Choice(("cross", "T", "Y", "offset", "5arm"), (0.35, 0.2, 0.15, 0.15, 0.15), _G,
                       "junction shape: 4-way cross, T, Y fork, offset (staggered) cross, "
                       "5 arms"),
    "crossing_angle": Uniform(55.0, 90.0, "deg", _G,
                              "angle between the two roads (skew up to 35°; 30 % of junctions "
                              "are square); cross, T, offset, 5arm"),
    "y_branch_angle": Uniform(25.0, 60.0, "deg", _G,
                              "Y: each branch's angle off straight on (the two at least 70° "
                              "apart)"),
    "offset_distance": Uniform(12.0, 30.0, "m", _G,
                               "offset cross: distance between the two side roads' axes"),
    "through_lanes": Uniform(1.0, 4.0, "", _G, "through lanes per entry on the main road",
                             integer=True),
    "lane_width": Uniform(2.8, 4.0, "m", _G, "through-lane width (every lane kept in range)"),
    "turn_lane_width": Uniform(2.8, 3.5, "m", _G, "turn-lane width"),
    "curb_radius": Uniform(5.0, 25.0, "m", _G, "kerb return radius at the corners"),
    "median": Choice(("double", "single", "painted", "raised", "none"),
                     (0.4, 0.15, 0.15, 0.22, 0.08), _G,
                     "centre of each road: double line, single line (solid or dashed), "
                     "painted median with hatching, raised median, nothing"),
    "painted_median_width": Uniform(1.0, 4.0, "m", _G, "painted median width"),
    "raised_median_width": Uniform(1.0, 8.0, "m", _G, "raised median width"),
    "refuge_island": Chance(0.5, _G, "a raised median runs on through the crossing as a "
                                     "pedestrian refuge island"),
    "median_island": Chance(0.4, _G, "a kerbed island stands inside a painted median"),
    "sidewalk_width": Uniform(1.5, 8.0, "m", _G, "sidewalk width"),
    "pole_site": Choice(("approach", "corner"), (0.6, 0.4), _G,
                        "where the pole stands: beside the near approach, well behind its "
                        "markings, or at a junction corner just behind them"),
    "center_distance_ahead": Uniform(15.0, 35.0, "m", _G,
                                     "approach pole: to the near crossing's inner edge, along "
                                     "the road"),
    "corner_setback": Uniform(0.5, 6.0, "m", _G,
                              "corner pole: behind the near arm's outermost entry marking "
                              "(crossing or stop line), along the road"),
    # --- markings ----------------------------------------------------------------------
    "divider_width": Uniform(0.10, 0.25, "m", _M, "lane-divider line width"),
    "edge_width": Uniform(0.10, 0.25, "m", _M, "edge-line width"),
    "centre_width": Uniform(0.10, 0.25, "m", _M, "centre-line width (each line of a double)"),
    "double_gap": Uniform(0.10, 0.30, "m", _M, "gap between the two lines of a double line"),
    "dash": Choice(((2.0, 4.0), (3.0, 6.0), (4.0, 6.0), (6.0, 9.0)), None, _M,
                   "dash / gap of dashed lines (m)"),
    "centre_colour": Choice(("yellow", "white"), (0.7, 0.3), _M, "colour of centre lines"),
    "solid_length": Uniform(5.0, 50.0, "m", _M, "solid run of lane dividers before a stop line"),
    "bar_width": Uniform(0.40, 0.60, "m", _M, "zebra bar width"),
    "bar_gap": Uniform(0.40, 0.80, "m", _M, "zebra gap between bars"),
    "crossing_width": Uniform(3.0, 8.0, "m", _M, "crossing width (bar length)"),
    "stop_width": Uniform(0.20, 0.50, "m", _M, "stop-line width"),
    "white_albedo": Uniform(0.40, 0.90, "", _M, "white paint albedo (camera)"),
    "wear": Uniform(0.0, 0.6, "", _M,
                    "scene paint wear (fraction of area worn, per marking x0.5-1.3, at most "
                    "0.6; labels keep the worn marking)"),
    "ghost_lines": Chance(0.7, _M, "per arm: repaint ghosts (a removed line, dashes, stop "
                                   "line or bars in a slightly different shade)"),
    "road_text": Chance(0.6, _M, "per arm: painted text blocks (background class)"),
    "paint_rho": Uniform(0.25, 0.80, "", _M, "paint diffuse reflectivity at 905 nm"),
    "paint_retro": Uniform(0.0, 1.5, "", _M, "paint retro-reflective amplitude (glass beads)"),
    # --- rendering ---------------------------------------------------------------------
    "asphalt_texture": Choice(("textured", "flat"), (0.75, 0.25), _N,
                              "ground texture (flat: no grain, blotches, stones, pavers or "
                              "verge patches, as simple renderers draw it)"),
    "asphalt_albedo": Uniform(0.04, 0.30, "", _N, "asphalt albedo (fresh to concrete-light)"),
    "sidewalk_albedo": Uniform(0.15, 0.60, "", _N, "sidewalk albedo"),
    "weather": Choice(("clear", "partly", "overcast", "night"), (0.35, 0.2, 0.25, 0.2), _N,
                      "sky: clear sun (hard shadows), partly cloudy, overcast (no shadows), "
                      "night with street lights"),
    "sun_elevation": Uniform(5.0, 75.0, "deg", _N, "sun elevation (day)"),
    "wet": Chance(0.25, _N, "wet road: darker asphalt, mirror glare of sky, sun and lamps"),
    "wetness": Uniform(0.3, 1.0, "", _N, "wet road: water film amount"),
    "haze_distance": Uniform(120.0, 5000.0, "m", _N, "aerial haze e-folding distance",
                             log=True),
    "street_light_power": Uniform(0.3, 3.0, "", _N,
                                  "night: street-lamp intensity, x the reference lamp"),
    "night_exposure_stops": Uniform(9.0, 12.5, "stops", _N,
                                    "night: longest exposure x gain over a sunlit exposure"),
    "night_noise_gain": Uniform(4.0, 16.0, "", _N, "night: sensor noise x (analogue gain)"),
    "exposure_offset": Uniform(-1.2, 1.2, "stops", _N, "offset from auto exposure"),
    "white_balance": Uniform(0.70, 1.35, "", _N, "red and blue gains (each)"),
    "saturation": Uniform(0.4, 1.4, "", _N, "colour saturation"),
    "contrast": Uniform(0.7, 1.5, "", _N, "tone-curve contrast"),
    "black_level": Uniform(0.0, 0.08, "", _N, "black lift"),
    "noise_shot": Uniform(5e-5, 5e-3, "", _N, "Poisson-Gaussian noise a (var = a y + b)",
                          log=True),
    "noise_read": Uniform(1e-6, 1e-4, "", _N, "Poisson-Gaussian noise b", log=True),
    "optics_blur": Uniform(0.2, 2.0, "px", _N, "Gaussian optics blur sigma (1920-wide pixels)"),
    "motion_blur": Chance(0.3, _N, "linear motion blur (pole sway, long exposure)"),
    "motion_blur_length": Uniform(1.0, 8.0, "px", _N, "motion blur length (1920-wide pixels)"),
    "vignetting": Uniform(0.0, 0.6, "", _N, "corner darkening"),
    "jpeg_quality": Uniform(60.0, 95.0, "", _N, "JPEG quality of the written images",
                            integer=True),
    "timestamp": Chance(0.5, _N, "burned-in timestamp text (its pixels are labelled "
                                 "background)"),
    "timestamp_height": Uniform(0.015, 0.04, "", _N, "timestamp text height / image height"),
    "timestamp_corner": Choice(("top-left", "top-right", "bottom-left", "bottom-right"), None,
                               _N, "timestamp position"),
    "timestamp_colour": Choice(("white", "yellow", "black"), (0.6, 0.25, 0.15), _N,
                               "timestamp colour (with a dark or light outline)"),
    "kerb_albedo": Uniform(0.2, 0.8, "", _N, "kerb stone albedo"),
    # --- lidar -------------------------------------------------------------------------
    "lidar_beam_table": Choice(("horizon_dense", "uniform"), (0.5, 0.5), _L,
                               "beam elevations: packed near the horizon to a density "
                               "profile, or evenly spaced"),
    "lidar_lines_dense": Uniform(100.0, 300.0, "", _L,
                                 "horizon-dense table: lines (before dead lines)", integer=True),
    "lidar_lines_uniform": Uniform(32.0, 128.0, "", _L,
                                   "uniform table: lines (before dead lines)", log=True,
                                   integer=True),
    "lidar_density_profile": Choice(("paper", "dair_c"), (0.5, 0.5), _L,
                                    "horizon-dense target density profile"),
    "lidar_density_scale": Uniform(0.3, 1.2, "", _L,
                                   "x the profile's default scale (lowered until the table "
                                   "fits its lines)"),
    "lidar_vertical_fov": Uniform(25.0, 45.0, "deg", _L, "vertical field of view"),
    "lidar_near_ground": Uniform(8.0, 20.0, "m", _L, "where the lowest beam meets the ground"),
    "lidar_azimuth_fov": Uniform(60.0, 180.0, "deg", _L, "horizontal field of view"),
    "lidar_azimuth_step": Uniform(0.08, 0.4, "deg", _L,
                                  "column spacing (raised to keep lines x columns <= "
                                  "196,608 rays)"),
    "lidar_dead_lines": Uniform(0.0, 0.03, "", _L, "fraction of lines that return nothing"),
    "lidar_intensity_curve": Choice(("linear", "range_falloff", "log", "knee"), None, _L,
                                    "reflectivity -> intensity: calibrated and clipped "
                                    "(saturates), raw with range falloff, log low-boost, "
                                    "linear diffuse range with compressed retro-reflectors"),
    "lidar_asphalt_level": Uniform(0.03, 0.7, "", _L,
                                   "intensity of a 12 % diffuse ground target 30 m out",
                                   log=True),
    "lidar_gamma": Uniform(0.8, 1.2, "", _L, "linear curve: exponent"),
    "lidar_range_exponent": Uniform(0.5, 2.0, "", _L, "range-falloff curve: I ~ (R_ref/R)^p"),
    "lidar_log_knee": Uniform(0.5, 20.0, "", _L,
                              "log curve: I ~ log(1 + c r / r_ref) (c lowered where a dim level "
                              "would put saturation beyond 1e13 r_ref)", log=True),
    "lidar_knee_level": Uniform(0.3, 0.5, "", _L,
                                "knee curve: intensity at the knee (raised above the reference "
                                "level when that is brighter)"),
    "lidar_knee_compression": Uniform(1.0, 8.0, "", _L, "knee curve: retro compression"),
    "lidar_intensity_storage": Choice(("float", "float255", "uint8"), (0.4, 0.3, 0.3), _L,
                                      "PCD intensity field: float32 in [0, 1], float32 in "
                                      "[0, 255], uint8"),
    "lidar_quantized": Chance(0.7, _L, "float storage: intensity in steps of 1/255"),
    "lidar_intensity_noise": Uniform(0.05, 0.35, "", _L, "log-normal intensity noise sigma"),
    "lidar_random_drop": Uniform(0.0, 0.10, "", _L, "fraction of returns dropped at random"),
    "lidar_r_min": Uniform(150.0, 400.0, "m", _L,
                           "detection threshold: a 10 % target is just seen at this range"),
    "lidar_range_sigma0": Uniform(0.005, 0.05, "m", _L, "range noise at 0 m"),
    "lidar_range_sigma_k": Uniform(0.0, 5e-4, "", _L, "range noise growth per metre"),
    "lidar_atmosphere": Uniform(0.0002, 0.005, "1/m", _L, "two-way attenuation"),
    "lidar_divergence": Uniform(0.03, 0.15, "deg", _L, "beam divergence"),
    "lidar_jitter": Chance(0.2, _L, "per-frame angular jitter (non-repeating pattern)"),
    "kerb_rho": Uniform(0.2, 0.9, "", _L, "kerb diffuse reflectivity"),
    "kerb_painted": Chance(0.3, _L, "kerbs painted (retro-reflective paint on top and face)"),
    "kerb_retro": Uniform(0.2, 0.8, "", _L, "painted kerb retro amplitude"),
    "sidewalk_rho": Uniform(0.2, 0.8, "", _L, "sidewalk diffuse reflectivity"),
    "verge_rho": Uniform(0.15, 0.8, "", _L, "verge (grass, dirt, plaza) reflectivity"),
}
"""The wide distribution: name -> range or options (see the module docstring)."""

MAX_LIDAR_RAYS = 196_608
"""Ray budget of a randomized LiDAR (lines x columns); the default DAIR-like one has 150,300."""


class Sampler:
    """Draws named quantities of ``WIDE`` from a generator and records every draw.

    Attributes:
      rng: the NumPy generator (shared with the caller's other draws).
      drawn: name -> list of the values drawn (in order).
    """

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.drawn: dict[str, list] = {}

    def _spec(self, name: str, kind: type):
        spec = WIDE[name]
        if not isinstance(spec, kind):
            raise TypeError(f"{name} is a {type(spec).__name__}, not a {kind.__name__}")
        return spec

    def _record(self, name: str, value):
        if not WIDE[name].contains(value):
            raise ValueError(f"{name} = {value!r} outside its documented range")
        self.drawn.setdefault(name, []).append(value)
        return value

    def uniform(self, name: str, lo: float | None = None, hi: float | None = None) -> float | int:
        """A draw of ``name`` (optionally in a narrower ``[lo, hi]`` inside its range; an int
        for integer ranges)."""
        spec = self._spec(name, Uniform)
        a = spec.lo if lo is None else max(spec.lo, lo)
        b = spec.hi if hi is None else min(spec.hi, hi)
        b = max(a, b)
        if spec.integer:
            if spec.log:
                v = int(round(math.exp(self.rng.uniform(math.log(a), math.log(b)))))
            else:
                v = int(self.rng.integers(int(math.ceil(a)), int(math.floor(b)) + 1))
            return self._record(name, v)
        if spec.log:
            v = float(math.exp(self.rng.uniform(math.log(a), math.log(b))))
        else:
            v = float(self.rng.uniform(a, b))
        return self._record(name, float(min(max(v, spec.lo), spec.hi)))

    def choice(self, name: str):
        """One of the options of ``name``."""
        spec = self._spec(name, Choice)
        i = int(self.rng.choice(len(spec.options), p=spec.probabilities()))
        return self._record(name, spec.options[i])

    def chance(self, name: str) -> bool:
        """True with the probability of ``name``."""
        spec = self._spec(name, Chance)
        return self._record(name, bool(self.rng.random() < spec.p))



def merged(*samplers: Sampler) -> dict[str, list]:
    """The records of several samplers in one dict (values in sampler order)."""
    out: dict[str, list] = {}
    for s in samplers:
        for k, v in s.drawn.items():
            out.setdefault(k, []).extend(v)
    return out


def jsonable(drawn: dict[str, list]) -> dict[str, list]:
    """The records as JSON-able lists (floats to 7 significant digits)."""
    def conv(v):
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        if isinstance(v, (int, np.integer)):
            return int(v)
        if isinstance(v, (float, np.floating)):
            return float(f"{float(v):.7g}")
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        return v

    return {k: [conv(x) for x in vs] for k, vs in sorted(drawn.items())}


def _fmt(v: float) -> str:
    return f"{v:g}"


def range_text(spec: Spec) -> str:
    """The range of ``spec`` as ``docs/simulator.md`` writes it: ``lo–hi`` (``log`` /
    ``integer`` noted), options with probabilities, or ``p = x``."""
    if isinstance(spec, Uniform):
        notes = [n for n, on in (("log-uniform", spec.log), ("integer", spec.integer)) if on]
        text = f"±{_fmt(spec.hi)}" if spec.lo == -spec.hi else f"{_fmt(spec.lo)}–{_fmt(spec.hi)}"
        return text + (f" ({', '.join(notes)})" if notes else "")
    if isinstance(spec, Choice):
        def opt(o):
            return "/".join(_fmt(x) for x in o) if isinstance(o, tuple) else str(o)
        return ", ".join(f"{opt(o)} {_fmt(p)}" for o, p in zip(spec.options, spec.probabilities()))
    return f"p = {_fmt(spec.p)}"


def markdown_rows(group: str) -> list[str]:
    """The rows of ``group``'s table in ``docs/simulator.md``: name, range, unit, meaning."""
    rows = []
    for name, spec in WIDE.items():
        if spec.group == group:
            unit = getattr(spec, "unit", "")
            rows.append(f"| `{name}` | {range_text(spec)} | {unit} | {spec.what} |")
    return rows
