"""Domain randomization (``SceneParams(randomize=True)``): the documented ranges hold for the
scenes actually built, over many seeds, and the ground truth stays exact.

Range tests measure the built objects (camera pose from ``T_cam_lidar``, intrinsics from ``K``,
widths from the ground-truth attributes, beam tables, light vectors) against the numbers of
``docs/simulator.md``, written out here; ``test_docs_table_matches_the_ranges`` ties the
document to ``irujax.sim.domain.WIDE``.
"""

import dataclasses
import io
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely
from PIL import Image

from irujax.io import encode_pcd, load_frame, open_dataset, read_pcd
from irujax.io.images import encode_jpeg
from irujax.sim import camera as cam
from irujax.sim import domain as dom
from irujax.sim import layout as L
from irujax.sim import lidar as lm
from irujax.sim import scene as sc_mod
from irujax.sim import surface
from irujax.sim.render import RAY_BUCKET, Renderer, burn_timestamp
from tests.sim.test_sequence import gt_samples
from irujax.sim.scene import SceneParams, make_scene, with_new_view
from irujax.sim.sequence import LABEL_DIR, simulate_sequence
from irujax.types import MapClass

REPO = Path(__file__).resolve().parents[2]
WIDE = SceneParams(randomize=True)
EPS = 1e-9


# ------------------------------------------------------------------------------------------
# The table and its document
# ------------------------------------------------------------------------------------------


def test_docs_table_matches_the_ranges():
    text = (REPO / "docs" / "simulator.md").read_text()
    rows = {ln.split("|")[1].strip(): ln.strip() for ln in text.splitlines()
            if ln.startswith("| `")}
    for group in ("rig", "geometry", "markings", "rendering", "lidar"):
        for row in dom.markdown_rows(group):
            name = row.split("|")[1].strip()
            assert rows.get(name) == row, f"docs/simulator.md row of {name} differs from WIDE"
    assert set(rows) >= {f"`{n}`" for n in dom.WIDE}


def test_table_is_well_formed():
    for name, spec in dom.WIDE.items():
        assert spec.group in ("rig", "geometry", "markings", "rendering", "lidar"), name
        if isinstance(spec, dom.Uniform):
            assert spec.lo < spec.hi and (not spec.log or spec.lo > 0), name
        elif isinstance(spec, dom.Choice):
            assert len(set(spec.options)) == len(spec.options) >= 2, name
            assert math.isclose(sum(spec.probabilities()), 1.0), name
        else:
            assert 0.0 < spec.p < 1.0, name


def test_sampler_records_and_respects_narrowed_bounds():
    s = dom.Sampler(np.random.default_rng(0))
    v = [s.uniform("camera_pitch", hi=7.0) for _ in range(200)]
    assert min(v) >= 5.0 and max(v) <= 7.0 and s.drawn["camera_pitch"] == v
    n = [s.uniform("lidar_lines_uniform") for _ in range(300)]
    assert all(isinstance(x, int) and 32 <= x <= 128 for x in n) and min(n) < 40 and max(n) > 110
    dashes = {s.choice("dash") for _ in range(100)}
    assert dashes == {(2.0, 4.0), (3.0, 6.0), (4.0, 6.0), (6.0, 9.0)}


def test_default_scenes_are_not_randomized():
    assert SceneParams().randomize is False
    s = make_scene(3, frames=1, image_size=(64, 36))
    assert s.domain is None and s.look is None and s.lidar.intensity_curve == "default"


# ------------------------------------------------------------------------------------------
# Rig
# ------------------------------------------------------------------------------------------


def _pose(camera):
    """(centre, yaw, pitch, roll) in degrees of a camera (from T_cam_lidar)."""
    R_lidar_cam = camera.T_cam_lidar[:3, :3].T
    right, fwd = R_lidar_cam[:, 0], R_lidar_cam[:, 2]
    pitch = -math.degrees(math.asin(fwd[2]))
    yaw = math.degrees(math.atan2(fwd[1], fwd[0]))
    r0 = np.array([math.sin(math.radians(yaw)), -math.cos(math.radians(yaw)), 0.0])
    d0 = np.cross(fwd, r0)
    roll = math.degrees(math.atan2(right @ d0, right @ r0))
    return camera.center, yaw, pitch, roll


@pytest.fixture(scope="module")
def rigs():
    """200 randomized rigs (LiDAR + camera) at 1920x1080 above a ground at z = -1.7."""
    out = []
    for seed in range(200):
        S = dom.Sampler(np.random.default_rng([seed, 3]))
        lidar, camera = sc_mod._wide_rig(S, (1920, 1080), -1.7, WIDE)
        out.append((lidar, camera, S.drawn))
    return out


def test_rig_ranges(rigs):
    mounts = set()
    for lidar, camera, _ in rigs:
        C, yaw, pitch, roll = _pose(camera)
        h = C[2] + 1.7
        assert 4.0 - EPS <= h <= 9.0 + EPS
        assert 5.0 - 1e-6 <= pitch <= 25.0 + 1e-6
        assert abs(yaw) <= 6.0 + 1e-6 and abs(roll) <= 3.0 + 1e-6
        K = camera.K
        hfov = 2 * math.degrees(math.atan(960.0 / K[0, 0]))
        assert 30.0 - 1e-6 <= hfov <= 80.0 + 1e-6
        assert 0.94 - EPS <= K[1, 1] / K[0, 0] <= 1.07 + EPS
        assert abs(K[0, 2] / 1920 - 0.5) <= 0.03 + EPS and abs(K[1, 2] / 1080 - 0.5) <= 0.03 + EPS
        # the LiDAR below (0.2-1.5 m, the camera within 0.3 m of its axis) or beside the camera
        off = C - lidar.origin
        if 0.2 - EPS <= off[2] <= 1.5 + EPS and max(abs(off[0]), abs(off[1])) <= 0.3 + EPS:
            mounts.add("below")
        else:
            assert abs(off[2]) <= 0.3 + EPS and 0.4 - EPS <= abs(off[1]) <= 1.5 + EPS
            assert abs(off[0]) <= 0.2 + EPS
            mounts.add("beside")
    assert mounts == {"below", "beside"}


def test_pitch_keeps_the_junction_in_view(rigs):
    """The top image row's centre ray meets the ground 30 m out or farther (or not at all)."""
    for _, camera, _ in rigs:
        K, T = camera.K, camera.T_cam_lidar
        d_cam = np.linalg.inv(K) @ np.array([K[0, 2], 0.0, 1.0])
        d = T[:3, :3].T @ d_cam
        C = camera.center
        if d[2] < 0:
            t = -(C[2] + 1.7) / d[2]
            assert math.hypot(*(C[:2] + t * d[:2])) >= 29.0


def test_lidar_ranges(rigs):
    tables, curves, storages = set(), set(), set()
    for lidar, _, drawn in rigs:
        el, az = lidar.elevations_deg, lidar.azimuths_deg
        assert np.all(np.diff(el) > 0) and 31 <= len(el) <= 300
        assert len(el) * len(az) <= dom.MAX_LIDAR_RAYS
        assert el[-1] - el[0] <= 45.0 + 1e-6
        step = az[1] - az[0]
        assert 0.08 - EPS <= step and az[-1] - az[0] <= 180.0 + EPS
        assert 60.0 - EPS <= lidar.fov_deg <= 180.0 + EPS
        assert az[-1] - az[0] >= lidar.fov_deg - step - EPS
        h = lidar.origin[2] + 1.7
        # the lowest beam meets flat ground 8-20 m out (before the +-2° tilt)
        d_low = h / math.tan(math.radians(-el[0]))
        assert 8.0 - 1e-6 <= d_low <= 20.0 + 1e-6 or drawn["lidar_dead_lines"][0] > 0
        assert 0.0 <= lidar.random_drop <= 0.1 and 150.0 <= lidar.r_min <= 400.0
        assert 0.005 <= lidar.range_sigma0 <= 0.05 and 0.0 <= lidar.range_sigma_k <= 5e-4
        assert 0.05 <= lidar.intensity_noise <= 0.35 and 0.03 <= lidar.divergence_deg <= 0.15
        tables.add(drawn["lidar_beam_table"][0])
        curves.add(lidar.intensity_curve)
        storages.add(lidar.intensity_storage)
        assert lidar.quantized or lidar.intensity_storage != "uint8"
    assert tables == {"horizon_dense", "uniform"}
    assert curves == set(lm.CURVES) and storages == {"float", "float255", "uint8"}


def test_uniform_tables_are_evenly_spaced_and_dense_ones_packed_at_the_horizon(rigs):
    for lidar, _, drawn in rigs:
        if drawn["lidar_dead_lines"][0] > 0:
            continue
        gaps = np.diff(lidar.elevations_deg)
        if drawn["lidar_beam_table"][0] == "uniform":
            np.testing.assert_allclose(gaps, gaps.mean(), rtol=1e-9)
        else:
            below = lidar.elevations_deg[1:] < -3.0
            assert gaps[below].min() < 0.5 * gaps[below].max()


@pytest.mark.parametrize("curve", lm.CURVES)
def test_reference_target_reads_the_drawn_level(rigs, curve):
    """Every curve maps the 12 % reference target 30 m out to the drawn asphalt level and
    rises with reflectivity (until the knee curve saturates)."""
    n = 0
    for lidar, _, drawn in rigs:
        if lidar.intensity_curve != curve:
            continue
        a, b, c = lidar.curve_params
        k = lm.CURVES.index(curve)
        r_ref, R_ref = lm.reference_reflectivity(lidar.origin[2] + 1.7)
        level = drawn["lidar_asphalt_level"][0]
        got = lm.curve_intensity(np.array([r_ref]), np.array([R_ref]), k, a, b, c)[0]
        np.testing.assert_allclose(got, level, rtol=1e-6)
        r = np.linspace(0.001, 2.0, 500)
        inten = lm.curve_intensity(r, np.full_like(r, R_ref), k, a, b, c)
        rising = np.diff(inten)
        assert np.all(rising >= 0) and np.all(rising[inten[1:] < 0.99] > 0)
        n += 1
    assert n > 10


# ------------------------------------------------------------------------------------------
# Geometry and markings
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def layouts():
    out = []
    for seed in range(80):
        rng = np.random.default_rng([seed, 1])
        S = dom.Sampler(rng)
        out.append((L.build_layout(rng, L.LayoutParams(), sampler=S), S.drawn))
    # each shape at least twice
    for k, kind in enumerate(L.KINDS):
        for seed in range(2):
            rng = np.random.default_rng([seed, 2, k])
            S = dom.Sampler(rng)
            out.append((L.build_layout(rng, L.LayoutParams(kind=kind), sampler=S), S.drawn))
    return out


def _axis_angle(a, b):
    """Angle (degrees, 0-90) between the lines of two headings."""
    d = abs(math.degrees(a - b)) % 180.0
    return min(d, 180.0 - d)


def test_geometry_ranges(layouts):
    kinds, medians = set(), set()
    for lay, drawn in layouts:
        kinds.add(lay.kind)
        assert len(lay.arms) == {"cross": 4, "T": 3, "Y": 3, "offset": 4, "5arm": 5}[lay.kind]
        assert 5.0 - EPS <= lay.style["curb_radius"] <= 25.0 + EPS
        assert 1.5 - EPS <= lay.sidewalk_width <= 8.0 + EPS
        for a in lay.arms:
            medians.add(a.median)
            assert all(2.8 - EPS <= w <= 4.0 + EPS for w in a.entry_widths + a.exit_widths)
            if a.median == "painted":
                assert 1.0 - EPS <= a.median_width <= 4.0 + EPS
            elif a.median == "raised":
                assert 1.0 - EPS <= a.median_width <= 8.0 + EPS
        h = [a.heading for a in lay.arms]
        if lay.kind in ("cross", "offset"):
            assert 55.0 - 1e-6 <= _axis_angle(h[1], h[0]) <= 90.0 + 1e-6
        if lay.kind == "Y":  # stem = arm 0; branches 25-60° off straight on, >= 70° apart
            through = h[0] + math.pi
            off = [abs(math.degrees(L._wrap(x - through))) for x in h[1:]]
            assert all(25.0 - 1e-6 <= o <= 60.0 + 1e-6 for o in off) and sum(off) >= 70.0 - 1e-6
        if lay.kind == "offset":
            # the side roads' axes cross the main road's axis |offset| apart
            main = lay.arms[2]
            m = main.u
            xs = []
            for a in (lay.arms[1], lay.arms[3]):
                p = L._line_intersection(lay.center + a.lateral * a.n, a.u, lay.center, m)
                xs.append((p - lay.center) @ m)
            assert 12.0 - 1e-6 <= abs(xs[0] - xs[1]) <= 30.0 + 1e-6
            np.testing.assert_allclose(abs(xs[0] - xs[1]), abs(drawn["offset_distance"][0]),
                                       rtol=1e-6)
        if lay.kind == "5arm":
            hs = sorted(L._wrap(x) for x in h)
            gaps = np.diff(hs + [hs[0] + 2 * math.pi])
            assert gaps.min() >= math.radians(25.0)
    assert kinds == set(L.KINDS)
    assert medians == {"double", "single", "painted", "raised", "none"}


def test_pole_sites(layouts):
    """Approach poles stand 15-35 m behind the near crossing's inner edge, corner poles
    0.5-6 m behind the near arm's outermost entry marking; both off the road."""
    sites = set()
    for lay, drawn in layouts:
        near = lay.arms[0]
        D = float(-(lay.center @ near.u))  # the pole is the origin
        (site,) = drawn["pole_site"]
        sites.add(site)
        if site == "corner":
            back = max(near.s_cross1 if near.has_crossing else near.s_cross0,
                       near.s_stop + near.stop_width / 2)
            assert 0.5 - EPS <= D - back <= 6.0 + EPS
            np.testing.assert_allclose(D - back, drawn["corner_setback"][0], atol=1e-6)
            # aimed at the centre within 8° plus the drawn corner offset (the LiDAR's +x axis)
            off = math.degrees(math.atan2(lay.center[1], lay.center[0]))
            assert abs(off + drawn["corner_look"][0]) <= 8.0 + 1e-6
        else:
            assert 15.0 - EPS <= D - near.s_cross0 <= 35.0 + EPS
            assert abs(math.degrees(math.atan2(lay.center[1], lay.center[0]))) <= 8.0 + 1e-6
        assert not lay.road_polygon.contains(shapely.Point(0.0, 0.0))
    assert sites == {"approach", "corner"}


def test_marking_ranges(layouts):
    dashes = set()
    colours = set()
    for lay, drawn in layouts:
        st = lay.style
        assert 0.10 - EPS <= st["divider_width"] <= 0.25 + EPS
        assert 0.10 - EPS <= st["edge_width"] <= 0.25 + EPS
        assert 0.10 - EPS <= st["double_gap"] <= 0.30 + EPS
        for a in lay.arms:
            assert 0.2 - EPS <= a.stop_width <= 0.5 + EPS
            assert 3.0 - EPS <= a.cross_width <= 8.0 + EPS
            assert 5.0 - EPS <= a.solid_length <= 50.0 + EPS
        for cls, pts, attrs in lay.gt_elements:
            if cls == MapClass.LANE_DIVIDER:
                assert 0.10 - EPS <= attrs["width"] <= 0.25 + EPS
                colours.add(attrs["color"])
                if attrs["style"] == "dashed":
                    dashes.add(tuple(attrs["dash"]))
                    assert tuple(attrs["dash"]) == st["dash"]
            elif cls == MapClass.STOP_LINE:
                assert 0.2 - EPS <= attrs["width"] <= 0.5 + EPS
            else:
                assert 0.4 - EPS <= attrs["bar_width"] <= 0.6 + EPS
                assert 0.4 - EPS <= attrs["bar_gap"] <= 0.8 + EPS
        assert 0.0 <= st["wear"] <= 0.6 and all(d.wear <= 0.6 + EPS for d in lay.decals)
        assert all(d.label == 0 for d in lay.decals if d.kind != L.DECAL_PAINT)
    assert dashes == {(2.0, 4.0), (3.0, 6.0), (4.0, 6.0), (6.0, 9.0)}
    assert colours == {"white", "yellow"}


def test_every_gt_element_lies_on_its_paint(layouts):
    """As for the default layouts: lines along the centre of a decal of their class, crossings
    covered by theirs, for every junction shape."""
    for lay, _ in layouts:
        paint = [(d, shapely.Polygon(d.verts)) for d in lay.decals
                 if d.kind == L.DECAL_PAINT and d.shape == L.SHAPE_POLY]
        for cls, pts, attrs in lay.gt_elements:
            same = [p for d, p in paint if d.label == cls]
            if cls == MapClass.PED_CROSSING:
                assert any(p.buffer(1e-6).contains(shapely.Polygon(pts)) for p in same)
                continue
            line = shapely.LineString(pts)
            mid = line.interpolate(0.5, normalized=True)
            host = [p for p in same if p.buffer(1e-6).contains(mid)]
            assert host, (lay.kind, cls, attrs)
            centre = line.buffer(0.25 * attrs["width"], cap_style="flat")
            assert host[0].buffer(1e-6).contains(centre)


def test_repaint_ghosts_and_text_are_background(layouts):
    n_ghost = n_pattern = 0
    for lay, drawn in layouts:
        n_ghost += sum(drawn.get("ghost_lines", []))
        n_pattern += sum(d.kind == L.DECAL_MULTIPLY and d.pattern is not None for d in lay.decals)
        for d in lay.decals:
            if d.kind != L.DECAL_PAINT or d.label == 0:
                continue
            assert d.label in (MapClass.LANE_DIVIDER, MapClass.STOP_LINE, MapClass.PED_CROSSING)
    assert n_ghost > 50 and n_pattern > 10  # removed dashes and old zebra bars exist


_EVAL = jax.jit(surface.evaluate)


def _runs(on: np.ndarray, step: float) -> tuple[list[float], list[float]]:
    """Lengths of the interior on- and off-runs of a boolean sequence sampled every ``step``."""
    edges = np.flatnonzero(np.diff(on.astype(int))) + 1
    bounds = np.r_[0, edges, len(on)]
    ons, offs = [], []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        if k == 0 or b == len(on):
            continue  # partial end runs
        (ons if on[a] else offs).append((b - a) * step)
    return ons, offs


@pytest.mark.parametrize("dash", [(2.0, 4.0), (3.0, 6.0), (4.0, 6.0), (6.0, 9.0)])
def test_painted_dashes_match_the_ground_truth_pattern(dash):
    """Along a dashed divider's map element, the map-class label of the ground (1 cm samples)
    is on for ``dash`` metres and off for ``gap`` metres, the pattern the element records."""
    for seed in range(400):
        rng = np.random.default_rng([seed, 9])
        S = dom.Sampler(rng)
        lay = L.build_layout(rng, L.LayoutParams(), sampler=S)
        dashed = [(p, a) for c, p, a in lay.gt_elements if c == MapClass.LANE_DIVIDER
                  and a["style"] == "dashed" and tuple(a["dash"]) == dash]
        if dashed:
            break
    else:
        pytest.fail(f"no layout with a {dash} dashed divider")
    mats = surface.draw_base_materials(np.random.default_rng(0), lay.sidewalk_width)
    tables = surface.build_tables(lay.decals, lay.road_polygon, mats)
    pts, attrs = max(dashed, key=lambda e: np.linalg.norm(e[0][-1] - e[0][0]))
    a, b = np.asarray(pts[0]), np.asarray(pts[-1])
    step = 0.01
    n = int(np.linalg.norm(b - a) / step)
    xy = a + np.linspace(0, 1, n)[:, None] * (b - a)
    jac = np.tile([[0.005, 0.0, 0.0, 0.005]], (n, 1))
    out = _EVAL(jnp.asarray(xy, jnp.float32), jnp.asarray(jac, jnp.float32), tables)
    lab = np.asarray(out.label)
    ons, offs = _runs(lab == MapClass.LANE_DIVIDER, step)
    assert len(ons) >= 2 and len(offs) >= 2
    np.testing.assert_allclose(np.median(ons), dash[0], atol=0.03)
    np.testing.assert_allclose(np.median(offs), dash[1], atol=0.03)
    # the element starts and ends on paint
    assert lab[1] == MapClass.LANE_DIVIDER and lab[-2] == MapClass.LANE_DIVIDER


# ------------------------------------------------------------------------------------------
# Rendering
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def looks():
    out = []
    for seed in range(300):
        S = dom.Sampler(np.random.default_rng([seed, 4]))
        light = sc_mod._wide_lighting(S)
        style, look = sc_mod._wide_style(S, light, np.array([[20.0, 5.0, 6.0]]))
        mats = surface.draw_wide_materials(S, 3.0)
        out.append((light, style, look, mats, S.drawn))
    return out


def test_rendering_ranges(looks):
    weathers, wet, blur, stamps, flat = set(), 0, 0, 0, 0
    for light, style, look, mats, drawn in looks:
        weathers.add(light.weather)
        elev = math.degrees(math.asin(light.sun_dir[2]))
        if light.weather == "night":
            assert np.all(light.sun_rgb == 0) and look.lamps is not None and look.exposure_cap > 0
            assert E_CAP_LO <= look.exposure_cap <= E_CAP_HI
        else:
            assert 5.0 - 1e-6 <= elev <= 75.0 + 1e-6
            assert look.lamps is None and look.exposure_cap is None
        assert 120.0 - 1e-6 <= light.haze_distance <= 5000.0 + 1e-6
        assert light.wetness == 0.0 or 0.3 - EPS <= light.wetness <= 1.0 + EPS
        wet += light.wetness > 0
        assert 60 <= style.jpeg_quality <= 95 and isinstance(style.jpeg_quality, int)
        assert 0.0 <= style.vignette <= 0.6 and 0.2 <= style.blur_sigma <= 2.0
        assert -1.2 <= style.ev <= 1.2 and 0.0 <= style.black <= 0.08
        assert 0.7 <= style.wb[0] <= 1.35 and 0.7 <= style.wb[2] <= 1.35
        assert 0.4 <= style.saturation <= 1.4 and 0.7 <= style.contrast <= 1.5
        gain = drawn["night_noise_gain"][0] if light.weather == "night" else 1.0
        assert 5e-5 * gain - EPS <= style.noise_a <= 5e-3 * gain + EPS
        assert look.motion_blur_px == 0.0 or 1.0 <= look.motion_blur_px <= 8.0
        blur += look.motion_blur_px > 0
        if look.timestamp is not None:
            corner, frac, colour = look.timestamp
            assert corner in ("top-left", "top-right", "bottom-left", "bottom-right")
            assert 0.015 <= frac <= 0.04 and colour in ("white", "yellow", "black")
            stamps += 1
        assert 0.04 * 0.94 <= np.mean(mats.asphalt) <= 0.30 * 1.06
        assert 0.2 <= mats.sidewalk_rho <= 0.8 and 0.15 <= mats.verge_rho <= 0.8
        if mats.flat:
            flat += 1
            assert mats.asphalt_grain == 0 and mats.asphalt_blotch == 0
    assert weathers == {"clear", "partly", "overcast", "night"}
    assert 40 < wet < 110 and 60 < blur < 130 and 110 < stamps < 190 and 45 < flat < 110


E_CAP_LO = sc_mod.E_SUNLIT * 2.0**9.0
E_CAP_HI = sc_mod.E_SUNLIT * 2.0**12.5


def test_flat_ground_has_no_texture():
    rng = np.random.default_rng(5)
    lay = L.build_layout(rng, L.LayoutParams(kind="cross"))
    base = surface.draw_base_materials(np.random.default_rng(1), lay.sidewalk_width)
    flat = dataclasses.replace(base, asphalt_grain=0.0, asphalt_blotch=0.0, flat=True)
    # a patch of open road, far from paint and kerbs
    sd_in = lay.road_polygon.buffer(-2.0)
    paint = shapely.union_all([shapely.Polygon(d.verts) if d.shape == L.SHAPE_POLY
                               else shapely.Point(d.ring[:2]).buffer(d.ring[3])
                               for d in lay.decals]).buffer(1.0)
    g = np.random.default_rng(0).uniform([0, -60], [120, 60], (20000, 2))
    keep = np.array([sd_in.contains(shapely.Point(p)) and not paint.contains(shapely.Point(p))
                     for p in g])
    xy = jnp.asarray(g[keep][:2000], jnp.float32)
    jac = jnp.tile(jnp.asarray([[0.005, 0.0, 0.0, 0.005]], jnp.float32), (xy.shape[0], 1))
    out = {}
    for name, mats in (("textured", base), ("flat", flat)):
        tables = surface.build_tables(lay.decals, lay.road_polygon, mats)
        out[name] = np.asarray(_EVAL(xy, jac, tables).albedo)
    assert xy.shape[0] > 300
    assert out["textured"].std(axis=0).max() > 0.005
    want = np.broadcast_to(flat.asphalt, out["flat"].shape)
    np.testing.assert_allclose(out["flat"], want, atol=1e-6)


def test_lamp_irradiance_matches_a_float64_reference():
    rng = np.random.default_rng(0)
    p = np.c_[rng.uniform(-30, 30, (500, 2)), rng.uniform(-0.5, 12.0, 500)]
    n = rng.normal(size=(500, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    lamps = np.c_[rng.uniform(-20, 20, (5, 2)), rng.uniform(5, 10, 5), rng.uniform(0, 0.1, (5, 3))]
    lamps[4, 3:] = 0.0  # a padding row adds nothing
    ref = np.zeros((500, 3))
    for lamp in lamps:
        for i in range(500):
            lv = lamp[:3] - p[i]
            d2 = max(lv @ lv, 1.0)
            ld = lv / math.sqrt(d2)
            ref[i] += max(n[i] @ ld, 0.0) * math.sqrt(min(max(ld[2], 0.0), 1.0)) / d2 * lamp[3:]
    got = cam.lamp_irradiance(jnp.asarray(p, jnp.float32), jnp.asarray(n, jnp.float32),
                              jnp.asarray(lamps, jnp.float32))
    np.testing.assert_allclose(np.asarray(got), ref, rtol=2e-4, atol=1e-9)
    assert np.all(np.asarray(got)[p[:, 2] > lamps[:, 2].max()] == 0)  # nothing above a lamp


def test_motion_blur_spreads_a_point_along_its_line():
    img = np.zeros((41, 41, 3), np.float32)
    img[20, 20] = 9.0
    off = cam.motion_offsets(8.0, 0.0)  # horizontal, 9 taps over 8 px
    out = np.asarray(cam.motion_blur(jnp.asarray(img), jnp.asarray(off), pad=cam.MOTION_PAD))
    assert math.isclose(out.sum(), img.sum(), rel_tol=1e-6)
    np.testing.assert_array_equal(np.flatnonzero(out[..., 0].sum(0)), np.arange(16, 25))
    assert np.all(out[:20] == 0) and np.all(out[21:] == 0)


def test_wet_ground_darkens_and_reflects():
    light = jnp.asarray(sc_mod._draw_lighting(np.random.default_rng(0)).vector())
    n = 256
    xy = np.random.default_rng(1).uniform(10, 50, (n, 2))
    p = jnp.asarray(np.c_[xy, np.full(n, -1.7)], jnp.float32)
    d = p - jnp.array([[0.0, 0.0, 5.0]])
    d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    nrm = jnp.tile(jnp.array([[0.0, 0.0, 1.0]]), (n, 1))
    alb = jnp.full((n, 3), 0.1)
    for w in (0.0, 1.0):
        a, spec, _ = cam.wet_ground(p, d, nrm, jnp.ones(n, bool), alb, jnp.array([w, 3.0]), light,
                                    None)
        if w == 0:
            np.testing.assert_allclose(np.asarray(a), 0.1, rtol=1e-6)
            assert float(jnp.max(spec)) == 0.0
        else:
            # film = 0.35-1: albedo x (1 - film / 2)
            assert float(jnp.max(a)) <= 0.1 * (1 - 0.5 * 0.35) + 1e-6
            assert float(jnp.min(a)) >= 0.05 - 1e-6
            assert float(jnp.min(spec)) > 0.0


def test_timestamp_pixels_are_background():
    rgb = np.full((180, 320, 3), 90, np.uint8)
    label = np.ones((180, 320), np.uint8)
    burn_timestamp(rgb, label, "2021-07-13 14:25:36", corner="bottom-right", height_frac=0.04,
                   colour="white")
    changed = np.any(rgb != 90, axis=-1)
    assert changed.sum() > 100
    assert np.all(label[changed] == 0)  # every pixel the text touched is background
    ys, xs = np.nonzero(label == 0)
    assert ys.min() > 180 * 0.8 and xs.min() > 320 * 0.4  # in its corner
    assert label.sum() > 0.95 * label.size


def test_jpeg_quality_changes_the_file():
    rng = np.random.default_rng(0)
    img = np.clip(rng.normal(120, 40, (90, 160, 3)), 0, 255).astype(np.uint8)
    lo, hi = encode_jpeg(img, quality=60), encode_jpeg(img, quality=95)
    assert lo != hi and len(lo) < len(hi)
    err = [np.abs(np.asarray(Image.open(io.BytesIO(b)), float) - img).mean() for b in (lo, hi)]
    assert err[0] > err[1]


def test_camera_samples_see_the_jpeg_of_their_quality():
    from irujax.sim.training import jpeg_roundtrip

    rng = np.random.default_rng(0)
    img = np.clip(rng.normal(120, 40, (64, 96, 3)), 0, 255).astype(np.uint8)
    lo, hi = jpeg_roundtrip(img, 60), jpeg_roundtrip(img, 95)
    assert lo.shape == img.shape and lo.dtype == np.uint8
    decoded = np.asarray(Image.open(io.BytesIO(encode_jpeg(img, quality=95))))
    np.testing.assert_array_equal(hi, decoded)
    assert np.abs(lo.astype(int) - img).mean() > np.abs(hi.astype(int) - img).mean() > 0


def _frame_mean(scene):
    rgb, _, _, _ = Renderer(scene).camera_frame(0)
    return float(rgb.mean())


@pytest.mark.slow
def test_night_is_darker():
    """The same randomized scene at night (lamps, capped exposure) is darker than by day."""
    base = make_scene(118, frames=1, image_size=(96, 54), params=WIDE)
    assert base.lighting.weather == "night" and base.look.lamps is not None
    day_light = sc_mod._draw_lighting(np.random.default_rng(2))
    day = dataclasses.replace(base, lighting=day_light,
                              look=dataclasses.replace(base.look, lamps=None, exposure_cap=None))
    night_mean, day_mean = _frame_mean(base), _frame_mean(day)
    assert night_mean < 0.75 * day_mean, (night_mean, day_mean)


def test_new_views_redraw_from_the_randomized_distribution():
    base = make_scene(2, frames=30, image_size=(96, 54), params=WIDE)
    for v in range(5):
        view = with_new_view(base, np.random.default_rng([v, 5]))
        C, _, pitch, _ = _pose(view.camera)
        h = C[2] - view.ground_z(0.0, 0.0)
        assert math.isclose(h, view.domain["camera_height"][0], rel_tol=1e-9)
        assert 4.0 - EPS <= h <= 9.0 + EPS and 5.0 - 1e-6 <= pitch <= 25.0 + 1e-6
        assert view.domain["junction"] == base.domain["junction"]  # the intersection stays


# ------------------------------------------------------------------------------------------
# LiDAR intensity storage
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
@pytest.mark.parametrize("fmt", ["float", "float255", "uint8"])
def test_stored_intensity_reads_back_normalised(tmp_path, data, fmt):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(300, 3)).astype(np.float32) * 20
    q = (rng.integers(0, 256, 300) / 255.0).astype(np.float32)
    q[0] = 1.0
    path = tmp_path / "c.pcd"
    path.write_bytes(encode_pcd(pts, q, data=data, intensity_format=fmt))
    pc = read_pcd(path)
    np.testing.assert_array_equal(pc.points, pts)
    np.testing.assert_array_equal(pc.intensity, q)  # k/255 steps come back exactly
    assert pc.intensity_scale == (1.0 if fmt == "float" else 1.0 / 255.0)
    head = path.read_bytes().split(b"DATA")[0].decode()
    assert ("TYPE F F F U" in head) == (fmt == "uint8")
    if fmt != "uint8":  # continuous values survive to float32 rounding
        c = rng.uniform(0, 1, 300).astype(np.float32)
        c[0] = 1.0
        path.write_bytes(encode_pcd(pts, c, data=data, intensity_format=fmt))
        np.testing.assert_allclose(read_pcd(path).intensity, c, atol=2e-7)


# ------------------------------------------------------------------------------------------
# A randomized sequence on disk
# ------------------------------------------------------------------------------------------

SEQ_SEED = 196  # a Y junction, clear, uint8 intensities, a burned-in timestamp, an approach pole
SEQ_SIZE = (320, 180)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    scene = make_scene(SEQ_SEED, frames=2, image_size=SEQ_SIZE, params=WIDE)
    root = tmp_path_factory.mktemp("wide") / "data"
    renderer = Renderer(scene)
    frames = [renderer.frame(i) for i in range(2)]
    simulate_sequence(root, scene)
    return scene, root, frames


def test_sequence_is_what_the_fixture_needs(written):
    scene, _, _ = written
    assert scene.lidar.intensity_storage == "uint8" and scene.look.timestamp is not None
    assert scene.lighting.weather != "night"


def test_written_pcd_intensity_is_the_rendered_one(written):
    scene, root, frames = written
    seq = open_dataset(root)[0]
    for rec, fo in zip(seq.records, frames):
        head = rec.pointcloud_path.read_bytes().split(b"DATA")[0].decode()
        assert "TYPE F F F U" in head and "SIZE 4 4 4 1" in head
        f = load_frame(rec)
        np.testing.assert_array_equal(f.points, fo.points)
        np.testing.assert_array_equal(f.intensity, fo.intensity)


def test_written_jpeg_uses_the_drawn_quality(written):
    scene, root, frames = written
    jpg = sorted((root / "infrastructure-side" / "image").glob("*.jpg"))[0]
    ref = Image.open(io.BytesIO(encode_jpeg(frames[0].image, quality=scene.style.jpeg_quality)))
    assert Image.open(jpg).quantization == ref.quantization
    other = 60 if scene.style.jpeg_quality > 70 else 95
    alt = Image.open(io.BytesIO(encode_jpeg(frames[0].image, quality=other)))
    assert alt.quantization != ref.quantization


def test_scene_json_records_the_draws(written):
    scene, root, _ = written
    summary = json.loads((root / "ground_truth" / "scene.json").read_text())
    assert summary["params"]["randomize"] is True
    assert summary["domain"]["junction"] == [scene.layout.kind]
    for name, values in summary["domain"].items():
        spec = dom.WIDE[name]
        assert all(spec.contains(tuple(v) if isinstance(v, list) else v) for v in values), name
    assert summary["lidar_curve"]["storage"] == "uint8"


def test_padding_rays_return_nothing(written):
    scene, _, frames = written
    s = Renderer(scene).lidar_state()
    assert s["dirs"].shape[0] % RAY_BUCKET == 0 and s["dirs"].shape[0] > s["n_rays"]
    for fo in frames:
        assert 0 < len(fo.points) <= s["n_rays"]
        o = scene.lidar.origin
        above = (np.hypot(*(fo.points[:, :2] - o[:2]).T) < 0.05) & (fo.points[:, 2] > o[2])
        assert not above.any()


def _painted(scene, cls, pts, margin=0.05):
    """Which of ``pts`` lie on a paint decal of class ``cls``, ``margin`` metres inside its
    dash pattern (a dashed divider's map element spans its gaps too)."""
    keep = np.zeros(len(pts), bool)
    for d in scene.layout.decals:
        if d.kind != L.DECAL_PAINT or d.label != cls or d.shape != L.SHAPE_POLY:
            continue
        poly = shapely.Polygon(d.verts).buffer(1e-6)
        inside = np.array([poly.contains(shapely.Point(p[:2])) for p in pts])
        if d.pattern is not None and cls == MapClass.LANE_DIVIDER:
            dx, dy, off, per, on = d.pattern
            q = np.mod(dx * pts[:, 0] + dy * pts[:, 1] - off, per)
            inside &= (q > margin) & (q < on - margin)
        keep |= inside
    return keep


def _gt_samples(scene, cls):
    """Painted points along the map elements of ``cls`` (crossings: the centre line of every
    bar), sensor frame, at any range."""
    q = gt_samples(scene, cls, r_min=0.0, r_max=np.inf)
    return q[_painted(scene, cls, q)]


def test_label_images_agree_with_the_projected_map(written):
    """Painted map points projected with the written calibration land on pixels labelled
    with their class (within 1 px), where the camera sees the ground (street furniture and
    islands hide paint; traffic counts as a miss); the timestamp's pixels are background."""
    scene, root, frames = written
    lab = np.asarray(Image.open(root / "infrastructure-side" / LABEL_DIR / "000000.png"))
    np.testing.assert_array_equal(lab, frames[0].label)
    calib = scene.calibration
    W, H = calib.image_size
    static = Renderer(scene).camera_state()["static"]
    ground = cam.from_tiles(np.asarray(static.is_ground), H, W) > 0.5
    hits = total = 0
    for cls in (MapClass.LANE_DIVIDER, MapClass.STOP_LINE, MapClass.PED_CROSSING):
        pts = _gt_samples(scene, cls)
        hom = np.c_[pts, np.ones(len(pts))] @ calib.projection.T
        z = hom[:, 2]
        uv = np.round(hom[:, :2] / np.maximum(z, 1e-6)[:, None]).astype(int)
        depth = np.c_[pts, np.ones(len(pts))] @ scene.camera.T_cam_lidar[2]
        ok = ((z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
              & (depth < 40.0))
        for u, v in uv[ok]:
            if not ground[v, u]:
                continue
            total += 1
            hits += np.any(lab[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2] == int(cls))
    assert total > 100 and hits / total > 0.9, (hits, total)


def test_timestamp_only_blanks_labels_under_its_text(written):
    scene, _, frames = written
    plain = dataclasses.replace(scene, look=dataclasses.replace(scene.look, timestamp=None))
    rgb, lab, _, _ = Renderer(plain).camera_frame(0)
    text = np.any(rgb != frames[0].image, axis=-1)
    H, W = lab.shape
    ys, xs = np.nonzero(text)
    corner = scene.look.timestamp[0]
    assert len(ys) > 50
    assert (ys.max() < H / 4) if corner.startswith("top") else (ys.min() > 3 * H / 4)
    assert (xs.max() < W / 2) if corner.endswith("left") else (xs.min() > W / 2)
    np.testing.assert_array_equal(frames[0].label[~text], lab[~text])
    assert np.all(frames[0].label[text] == 0)
