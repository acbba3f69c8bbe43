"""LiDAR model: beam table density, return physics against float64 references."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irujax.sim import lidar as lm
from irujax.sim import render

BANDS = [(15, 25), (25, 35), (35, 45), (45, 55), (55, 65)]
PAPER = [54.0, 42.0, 25.0, 20.0, 11.0]


@pytest.mark.parametrize("height", [5.0, 6.5, 7.5])
def test_elevation_table_realises_the_target_density(height):
    """The analytic flat-ground density of the table, h / ((h² + d²) d dθ dφ), follows the
    target between consecutive beams."""
    dphi = 0.2
    el = lm.elevation_table(height, azimuth_step_deg=dphi, fov_deg=(-28.0, 12.0))
    assert len(el) <= 300 and np.all(np.diff(el) > 0)
    th = np.radians(el[el < -2.0])
    d_mid = height / np.tan(-0.5 * (th[1:] + th[:-1]))
    dth = np.diff(th)
    rho = height / ((height**2 + d_mid**2) * d_mid * dth * np.radians(dphi))
    # (near the bottom of a high pole's field of view the spacing is capped at 0.6°: denser)
    sel = (d_mid > 15) & (d_mid < 70) & (dth < np.radians(0.6) * 0.999)
    assert sel.sum() > 50
    np.testing.assert_allclose(rho[sel], lm.target_density(d_mid[sel]), rtol=0.08)
    assert np.all(rho[(d_mid > 15) & (d_mid < 70)] >= 0.92 * lm.target_density(d_mid[(d_mid > 15) & (d_mid < 70)]))


def test_dair_profile_is_sparser_and_steeper():
    d = np.array([20.0, 60.0])
    paper, dair = lm.profile_density(d, "paper"), lm.profile_density(d, "dair_c")
    assert np.all(dair < paper) and dair[0] / dair[1] > paper[0] / paper[1]
    with pytest.raises(ValueError):
        lm.profile_density(d, "nope")


def test_paper_density_interpolates_table5():
    np.testing.assert_allclose(lm.paper_density(np.array([20.0, 30.0, 40.0, 50.0, 60.0])), PAPER)
    assert lm.paper_density(np.array([70.0]))[0] < 11.0 < lm.paper_density(np.array([55.0]))[0]


def _flat_ground_density(spec, az_half=5.0):
    """Single-frame density of the beam table on flat ground in a narrow wedge (float64)."""
    h = spec.origin[2] + 1.7
    el = np.radians(spec.elevations_deg)
    az = np.radians(spec.azimuths_deg)
    az = az[np.abs(az) <= math.radians(az_half)]
    d = np.where(el < 0, h / np.tan(np.maximum(-el, 1e-9)), np.inf)
    wedge = len(az) * math.radians(spec.azimuths_deg[1] - spec.azimuths_deg[0])
    out = []
    for a, b in BANDS:
        n = np.sum((d >= a) & (d < b)) * len(az)
        out.append(n / (0.5 * wedge * (b * b - a * a)))
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_drawn_beam_tables_meet_the_density_targets(seed):
    """Fast variant of the density target (the full table, flat ground, no traffic): each band
    within a factor 2 of the paper's Table 5, near/far ratio between 3 and 8."""
    rng = np.random.default_rng(seed)
    h = float(rng.uniform(4.5, 7.5))
    spec = lm.draw_lidar(rng, np.array([0.0, 0.0, h - 1.7]), h)
    dens = _flat_ground_density(spec)
    rel = dens / np.array(PAPER)
    assert np.all((rel > 0.5) & (rel < 2.0)), rel
    assert 3.0 <= dens[0] / dens[-1] <= 8.0, dens


def _ref_returns(d, t, normal, rho, retro, spec):
    cos_a = np.clip(np.abs(np.sum(d * normal, -1)), 1e-3, 1.0)
    r = rho * cos_a + retro * cos_a**0.3
    power = r / t**2 * np.exp(-2 * spec.atmosphere * t)
    keep = power > spec.rho_min / spec.r_min**2
    inten = np.clip(spec.gain * r**spec.gamma, 0.0, 1.0)
    return keep, inten, power / (spec.rho_min / spec.r_min**2)


@pytest.mark.parametrize("jit", [False, True])
def test_returns_match_reference(jit, rng):
    n = 3000
    spec = lm.LidarSpec(elevations_deg=np.array([-10.0]), azimuths_deg=np.array([0.0]), origin=np.zeros(3),
                        R_tilt=np.eye(3), intensity_noise=0.0, random_drop=0.0, range_sigma0=0.0,
                        range_sigma_k=0.0, threshold_width=1e-4)
    az = rng.uniform(-0.8, 0.8, n)
    el = rng.uniform(-0.4, 0.05, n)
    d = np.c_[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    t = rng.uniform(5, 200, n)
    normal = np.tile([0.0, 0.0, 1.0], (n, 1))
    rho = rng.uniform(0.05, 0.6, n)
    retro = np.where(rng.random(n) < 0.3, rng.uniform(0.3, 1.5, n), 0.0)
    kind = np.full(n, 1, np.int32)
    label = (retro > 0).astype(np.int32)
    p = jnp.asarray(render.lidar_param_vector(spec))
    f = render.lidar_returns
    f = jax.jit(f) if jit else f
    pts, q, keep, cls, ground = f(jnp.zeros(3), jnp.asarray(d, jnp.float32), jnp.asarray(t, jnp.float32),
                                  jnp.asarray(kind), jnp.asarray(normal, jnp.float32),
                                  jnp.asarray(rho, jnp.float32), jnp.asarray(retro, jnp.float32),
                                  jnp.asarray(label), jax.random.key(0), p)
    keep_ref, inten_ref, snr = _ref_returns(d, t, normal, rho, retro, spec)
    # crop: x >= 0 and |azimuth| <= 50 degrees
    keep_ref &= (d[:, 0] * t >= 0) & (np.degrees(np.abs(np.arctan2(d[:, 1], d[:, 0]))) <= 50.0)
    clear = np.abs(snr - 1.0) > 1e-3
    np.testing.assert_array_equal(np.asarray(keep)[clear], keep_ref[clear])
    np.testing.assert_allclose(np.asarray(q), np.round(inten_ref * 255) / 255, atol=1.01 / 255)
    np.testing.assert_allclose(np.asarray(pts), d * t[:, None], rtol=1e-5, atol=1e-4)
    qq = np.asarray(q, np.float64) * 255
    assert np.all(np.abs(qq - np.round(qq)) < 1e-4)  # k/255 in float32, like the real scans
    np.testing.assert_array_equal(np.asarray(cls), label)
    assert keep_ref.mean() > 0.3 and (~keep_ref).mean() > 0.05  # both cases exercised


def test_paint_contrast_grows_with_distance():
    """Asphalt returns fall with cos(incidence); retro-reflective paint falls much less."""
    h = 6.0
    d = np.array([20.0, 40.0, 60.0])
    cos_a = h / np.hypot(h, d)
    asphalt = 0.12 * cos_a
    paint = 0.55 * cos_a + 0.8 * cos_a**0.3
    ratio = paint / asphalt
    assert np.all(np.diff(ratio) > 0)


@pytest.mark.parametrize("rho, h, dist, lo, hi", [
    (0.07, 5.0, 40.0, 0.99, 1.01),  # dark asphalt, low pole: kept
    (0.07, 5.0, 65.0, 0.45, 1.0),  # ... half of it still at the 65 m edge of the paper's range
    (0.12, 6.0, 65.0, 0.99, 1.01),
    (0.12, 6.0, 130.0, 0.0, 0.2),  # asphalt fades out far away
])
def test_detection_threshold(rho, h, dist, lo, hi):
    spec = lm.LidarSpec(elevations_deg=np.array([0.0]), azimuths_deg=np.array([0.0]), origin=np.zeros(3),
                        R_tilt=np.eye(3), r_min=300.0)  # the low end of the drawn range
    R = math.hypot(h, dist)
    r = rho * h / R
    snr = r / R**2 * math.exp(-2 * spec.atmosphere * R) / (spec.rho_min / spec.r_min**2)
    keep = 1 / (1 + math.exp(-(snr - 1) / spec.threshold_width))
    assert lo <= keep <= hi, (dist, keep)


@pytest.mark.slow  # renders a full 300-line frame of a real scene (~20 s)
@pytest.mark.parametrize("name", ["cross-skew70-3lane", "t-junction-3lane"])
def test_scene_density_meets_targets_without_traffic(name):
    """The slow variant: a whole scene's single frame (full beam table, street furniture, no
    traffic) measured like the report does."""
    import dataclasses

    from irujax.metrics.bands import DISTANCE_BANDS, SectorArea, band_key, ground_point_density
    from irujax.sim.render import Renderer
    from irujax.sim.suite import BENCHMARK
    from irujax.sim.scene import make_scene

    b = BENCHMARK[name]
    scene = make_scene(b.seed, frames=1, image_size=(64, 36), params=dataclasses.replace(b.params, busy=0.0))
    pts, inten, cls, ground, road, occ = Renderer(scene).lidar_frame(0)
    d = ground_point_density(pts[ground], area=SectorArea(patch=None, azimuth_deg=(-50.0, 50.0)))
    dens = np.array([d[band_key(x)]["density_per_m2"] for x in DISTANCE_BANDS])
    rel = dens / np.array(PAPER)
    assert np.all((rel > 0.5) & (rel < 2.0)), rel
    assert 3.0 <= dens[0] / dens[-1] <= 8.0, dens
    assert 40_000 < len(pts) < 100_000
