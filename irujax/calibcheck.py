"""Calibration check: the LiDAR-camera rotation and translation under which the two sensors'
paint agrees best.

A roadside camera drifts (wind, maintenance, a repainted pole) while its stored
``virtuallidar_to_camera`` stays put. The LiDAR's paint returns (``irujax.agreement``: ground
points brighter than ``PAINT_CONTRAST`` x their range ring's median) must land on the pixels
the camera network calls paint; when the stored extrinsic is off, they land beside them. So
the check scores small rotations and translations of the extrinsic and reports the best one.

A perturbation ``delta = (yaw, pitch, roll, tx, ty, tz)`` (degrees, metres) moves the LiDAR
frame before the stored transform: ``T'(delta) = T_cam_lidar @ D(delta)`` with ``D`` rotating
by ``Rz(yaw) Ry(pitch) Rx(roll)`` (yaw about the LiDAR's vertical z axis, pitch about y, roll
about x) and then translating by ``t`` (LiDAR axes), so the projection into the
network-resolution class map is ``P'(delta) = P @ D(delta)``. The score of ``delta`` is

    s(delta) = mean q(paint points) - mean q(asphalt points)

over the frames' ground points that project into the image, with ``q`` the camera network's
paint probability (``1 - p(background)``), blurred by a Gaussian of ``BLUR_PX`` network pixels
and sampled bilinearly (so that ``s`` varies smoothly with ``delta``), and *asphalt* the ground
points darker than ``ASPHALT_CONTRAST`` x their ring's median. Subtracting the asphalt term
keeps a rotation from winning by pointing the whole cloud at a region the camera finds paint
everywhere. The search is a grid over the three angles (``[-range_deg, range_deg]^3``) then
finer grids around the best; then, with that rotation, the same over the three translations
(``[-range_m, range_m]^3``); then one finer rotation grid at that translation. For points tens
of metres away a small translation looks much like a small rotation, so the rotation absorbs
what it can first and the translation is what the near paint still asks for; ``range_m = 0``
searches rotations only.

The stored calibration is flagged when the best rotation is larger than ``threshold_deg``
(L2 over the three angles) or its translation larger than ``threshold_m`` (L2), and it scores
at least ``min_gain`` (relative) better than the stored one; but only when the evidence is
conclusive: at least ``MIN_VISIBLE_PAINT`` LiDAR paint points project into the image and the
best score is at least ``MIN_SCORE`` (the camera does find more paint under the LiDAR's paint
than under its asphalt). A LiDAR whose near
returns saturate on asphalt, or a camera network that misses the site's paint, gives no
evidence, and the check says so instead of guessing.
"""

import dataclasses
import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from irujax import agreement

BLUR_PX = 1.5
ASPHALT_CONTRAST = 1.5
MAX_POINTS_PER_FRAME = 16384  # of each kind (paint, asphalt), a deterministic subsample
MIN_VISIBLE_PAINT = 200
MIN_SCORE = 0.02


@dataclasses.dataclass(frozen=True)
class CheckParams:
    """Search and warning parameters of the calibration check.

    Attributes:
      range_deg: the first grid spans ``[-range_deg, range_deg]`` on each angle.
      coarse_steps: grid points per angle of the first grid (odd, so 0 is on it).
      refine_levels: finer grids around the best, each ``refine_factor`` times narrower.
      refine_factor: shrink of the grid's half-width per level (the steps per angle stay).
      threshold_deg: a best rotation larger than this is a drift worth a warning.
      range_m: the translation grid spans ``[-range_m, range_m]`` on each axis (0: rotations
        only).
      threshold_m: a best translation larger than this (L2, metres) is a drift worth a warning.
      min_gain: ... when its score beats the stored calibration's by this fraction.
    """

    range_deg: float = 2.0
    coarse_steps: int = 9
    refine_levels: int = 3
    refine_factor: float = 4.0
    threshold_deg: float = 0.3
    range_m: float = 0.3
    threshold_m: float = 0.1
    min_gain: float = 0.05

    def __post_init__(self):
        if not self.range_deg > 0:
            raise ValueError(f"range_deg must be > 0, got {self.range_deg}")
        if self.coarse_steps < 3 or self.coarse_steps % 2 == 0:
            raise ValueError(f"coarse_steps must be odd and >= 3, got {self.coarse_steps}")
        if self.refine_levels < 0 or not self.refine_factor > 1:
            raise ValueError("refine_levels must be >= 0 and refine_factor > 1")
        if not self.threshold_deg >= 0 or not self.min_gain >= 0:
            raise ValueError("threshold_deg and min_gain must be >= 0")
        if not (self.range_m >= 0 and math.isfinite(self.range_m)) or not self.threshold_m >= 0:
            raise ValueError("range_m must be finite and >= 0, threshold_m >= 0")


class Evidence(NamedTuple):
    """What the check scores, per frame (padded to one point count).

    Attributes:
      paint: (F, M, 3) float32 LiDAR paint points; ``paint_valid`` (F, M) bool.
      asphalt: (F, M, 3) float32 asphalt ground points; ``asphalt_valid`` (F, M) bool.
      paint_prob: (F, h, w) float32 blurred camera paint probability at network resolution.
      P: (F, 3, 4) float32 stored projection into the network-resolution map.
    """

    paint: Float[Array, "f m 3"]
    paint_valid: Bool[Array, "f m"]
    asphalt: Float[Array, "f m 3"]
    asphalt_valid: Bool[Array, "f m"]
    paint_prob: Float[Array, "f h w"]
    P: Float[Array, "f 3 4"]


def rotation(delta_deg: Float[Array | np.ndarray, "... 3"]) -> Float[Array, "... 4 4"]:
    """``D(delta) = Rz(yaw) Ry(pitch) Rx(roll)`` as homogeneous 4x4 (module docstring)."""
    d = jnp.deg2rad(jnp.asarray(delta_deg, jnp.float32))
    y, p, r = d[..., 0], d[..., 1], d[..., 2]
    cy, sy, cp, sp, cr, sr = jnp.cos(y), jnp.sin(y), jnp.cos(p), jnp.sin(p), jnp.cos(r), jnp.sin(r)
    one, zero = jnp.ones_like(y), jnp.zeros_like(y)
    R = jnp.stack([
        jnp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, zero], -1),
        jnp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, zero], -1),
        jnp.stack([-sp, cp * sr, cp * cr, zero], -1),
        jnp.stack([zero, zero, zero, one], -1),
    ], -2)  # fmt: skip
    return R


def transform(delta: Float[Array | np.ndarray, "... d"]) -> Float[Array, "... 4 4"]:
    """``D(delta)`` for ``delta = (yaw, pitch, roll, tx, ty, tz)`` (degrees, metres): the
    rotation of ``rotation`` followed by the translation (module docstring). Three columns
    are a rotation alone."""
    d = jnp.asarray(delta, jnp.float32)
    D = rotation(d[..., :3])
    if d.shape[-1] == 3:
        return D
    return D.at[..., :3, 3].set(d[..., 3:6])


def _bilinear(img: Float[Array, "h w"], uv: Float[Array, "n 2"]) -> Float[Array, " n"]:
    """``img`` at pixel coordinates ``uv`` (pixel centres at ``+0.5``), edges clamped."""
    h, w = img.shape
    x = jnp.clip(uv[:, 0] - 0.5, 0.0, w - 1.0)
    y = jnp.clip(uv[:, 1] - 0.5, 0.0, h - 1.0)
    x0 = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, w - 2)
    y0 = jnp.clip(jnp.floor(y).astype(jnp.int32), 0, h - 2)
    fx, fy = x - x0.astype(jnp.float32), y - y0.astype(jnp.float32)
    a = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    b = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return a * (1 - fy) + b * fy


def _sample(prob, P, pts, valid):
    """Sum of ``prob`` at the visible projections of ``pts`` under ``P``, and their count."""
    h, w = prob.shape
    hom = jnp.concatenate([pts, jnp.ones((*pts.shape[:-1], 1), pts.dtype)], -1)
    q = hom @ P.T
    z = q[:, 2]
    front = valid & (z > 0.1)
    uv = q[:, :2] / jnp.where(front, z, 1.0)[:, None]
    vis = front & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    val = _bilinear(prob, uv)
    return jnp.sum(jnp.where(vis, val, 0.0)), jnp.sum(vis)


def scores(ev: Evidence, deltas: Float[Array | np.ndarray, "k d"]) -> Float[Array, " k"]:
    """``s(delta)`` for each row of ``deltas`` (3 angles in degrees, or those and 3
    translations in metres: ``transform``), over all the evidence's frames."""

    def one(delta):
        D = transform(delta)

        def frame(prob, P, paint, pv, asph, av):
            Pd = P @ D
            sp, np_ = _sample(prob, Pd, paint, pv)
            sa, na = _sample(prob, Pd, asph, av)
            return jnp.stack([sp, np_.astype(jnp.float32), sa, na.astype(jnp.float32)])

        t = jnp.sum(jax.vmap(frame)(ev.paint_prob, ev.P, ev.paint, ev.paint_valid, ev.asphalt,
                                    ev.asphalt_valid), axis=0)  # fmt: skip
        return t[0] / jnp.maximum(t[1], 1.0) - t[2] / jnp.maximum(t[3], 1.0)

    return jax.lax.map(one, jnp.asarray(deltas, jnp.float32), batch_size=32)


scores_jit = jax.jit(scores)


def blur(prob: Float[Array, "f h w"], sigma_px: float = BLUR_PX) -> Float[Array, "f h w"]:
    """Separable Gaussian blur (radius 3 sigma, edges renormalised)."""
    r = max(1, int(math.ceil(3 * sigma_px)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_px) ** 2)
    k = jnp.asarray(k / k.sum(), jnp.float32)
    x = jnp.asarray(prob, jnp.float32)
    ones = jnp.ones_like(x)

    def conv(a, axis):
        return jnp.apply_along_axis(lambda v: jnp.convolve(v, k, mode="same"), axis, a)

    num = conv(conv(x, 1), 2)
    den = conv(conv(ones, 1), 2)
    return num / den


def frame_evidence(points: np.ndarray, intensity: np.ndarray, ground: np.ndarray,
                   paint_prob: np.ndarray, P: np.ndarray, *, seed: int = 0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """One frame's paint and asphalt points (each at most ``MAX_POINTS_PER_FRAME``, a seeded
    subsample) from its ground points and intensities; returns (paint, asphalt,
    paint_prob, P)."""
    pts = np.asarray(points, np.float32)
    inten = np.asarray(intensity, np.float32)
    g = np.asarray(ground, bool)
    paint = np.asarray(agreement.lidar_paint(pts, inten, g))
    ring = np.asarray(agreement.ring_of(pts))
    med = np.full(agreement.NUM_RINGS, np.inf, np.float32)
    for k in np.unique(ring[g]):
        v = np.sort(inten[g & (ring == k)])
        med[k] = v[(len(v) - 1) // 2]
    asphalt = g & ~paint & (inten < ASPHALT_CONTRAST * med[ring])
    rng = np.random.default_rng(seed)

    def take(mask):
        idx = np.flatnonzero(mask)
        if len(idx) > MAX_POINTS_PER_FRAME:
            idx = np.sort(rng.choice(idx, MAX_POINTS_PER_FRAME, replace=False))
        return pts[idx]

    return take(paint), take(asphalt), np.asarray(paint_prob, np.float32), np.asarray(P, np.float32)


def stack_evidence(frames: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
                   ) -> Evidence:  # fmt: skip
    """Pads per-frame ``frame_evidence`` results into one ``Evidence``."""
    def pad(arrs):
        m = max(1, max(len(a) for a in arrs))
        m = 1 << (m - 1).bit_length()  # few distinct shapes, few compiles
        out = np.zeros((len(arrs), m, 3), np.float32)
        val = np.zeros((len(arrs), m), bool)
        for i, a in enumerate(arrs):
            out[i, : len(a)] = a
            val[i, : len(a)] = True
        return jnp.asarray(out), jnp.asarray(val)

    paint, pv = pad([f[0] for f in frames])
    asph, av = pad([f[1] for f in frames])
    prob = blur(jnp.asarray(np.stack([f[2] for f in frames])))
    return Evidence(paint, pv, asph, av, prob, jnp.asarray(np.stack([f[3] for f in frames])))


def _grid(center: np.ndarray, half: float, steps: int) -> np.ndarray:
    axis = np.linspace(-half, half, steps)
    return center[None, :] + np.array(list(itertools.product(axis, axis, axis)))


@dataclasses.dataclass(frozen=True)
class CheckResult:
    """The outcome of the check.

    Attributes:
      best_deg: (yaw, pitch, roll) the rotation of the LiDAR frame (degrees) and
      best_m: (tx, ty, tz) its translation (metres) that maximize agreement;
        ``T_cam_lidar @ D(best_deg, best_m)`` is the corrected extrinsic.
      score_stored / score_best: ``s`` at zero and at the best.
      offset_deg / offset_m: L2 norms of ``best_deg`` and ``best_m``.
      warn: whether the stored calibration looks off (module docstring).
      paint_points / asphalt_points: evidence used, over all frames.
      paint_visible: LiDAR paint points inside the image under the stored calibration.
      conclusive: whether the evidence suffices to judge (module docstring).
    """

    best_deg: tuple[float, float, float]
    score_stored: float
    score_best: float
    offset_deg: float
    warn: bool
    paint_points: int
    asphalt_points: int
    paint_visible: int = 0
    conclusive: bool = True
    best_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset_m: float = 0.0

    @property
    def delta(self) -> np.ndarray:
        """The best ``(yaw, pitch, roll, tx, ty, tz)``."""
        return np.array([*self.best_deg, *self.best_m], np.float64)


def visible_paint(ev: Evidence) -> int:
    """LiDAR paint points projecting into the image under the stored calibration."""
    def frame(prob, P, paint, pv):
        return _sample(prob, P, paint, pv)[1]

    return int(jnp.sum(jax.vmap(frame)(ev.paint_prob, ev.P, ev.paint, ev.paint_valid)))


def _refine(ev: Evidence, best: np.ndarray, best_s: float, axes: slice, half: float,
            levels: int, params: CheckParams) -> tuple[np.ndarray, float]:
    """Coarse-to-fine grids over the three coordinates ``axes`` of the 6-vector ``best``
    (the others held), ``levels + 1`` grids from half-width ``half``."""
    center = best.copy()
    for _ in range(levels + 1):
        cand = np.repeat(best[None], params.coarse_steps ** 3, axis=0)
        cand[:, axes] = _grid(center[axes], half, params.coarse_steps)
        s = np.asarray(scores_jit(ev, jnp.asarray(cand, jnp.float32)))
        i = int(np.argmax(s))
        if s[i] > best_s:
            best, best_s = cand[i], float(s[i])
        center = best
        half = half / params.refine_factor
    return best, best_s


def search(ev: Evidence, params: CheckParams = CheckParams()) -> CheckResult:
    """Coarse-to-fine grid search of the rotation, then the translation, maximizing
    ``scores`` (module docstring)."""
    rot, trans = slice(0, 3), slice(3, 6)
    s0 = float(scores_jit(ev, jnp.zeros((1, 6)))[0])
    best, best_s = _refine(ev, np.zeros(6), s0, rot, params.range_deg, params.refine_levels,
                           params)  # fmt: skip
    if params.range_m > 0:
        best, best_s = _refine(ev, best, best_s, trans, params.range_m, params.refine_levels,
                               params)  # fmt: skip
        last = params.range_deg / params.refine_factor ** params.refine_levels
        best, best_s = _refine(ev, best, best_s, rot, last, 0, params)
    offset = float(np.linalg.norm(best[rot]))
    offset_m = float(np.linalg.norm(best[trans]))
    gain = (best_s - s0) / max(abs(s0), 1e-6)
    seen = visible_paint(ev)
    conclusive = seen >= MIN_VISIBLE_PAINT and best_s >= MIN_SCORE
    moved = offset > params.threshold_deg or offset_m > params.threshold_m
    warn = conclusive and moved and gain >= params.min_gain
    return CheckResult(tuple(round(float(v), 4) for v in best[rot]), round(s0, 5),
                       round(best_s, 5), round(offset, 4), bool(warn),
                       int(np.sum(np.asarray(ev.paint_valid))),
                       int(np.sum(np.asarray(ev.asphalt_valid))), seen, bool(conclusive),
                       tuple(round(float(v), 4) for v in best[trans]), round(offset_m, 4))


def _paint_probability(net, images: jax.Array) -> jax.Array:
    from irujax import segment
    from irujax.models import preprocess_camera

    x = preprocess_camera(images, size=net.input_size)
    prob = jax.nn.softmax(segment._apply(net, x).astype(jnp.float32), axis=-1)
    return 1.0 - prob[..., 0]


_paint_probability_jit = jax.jit(_paint_probability)


def sequence_evidence(records, cfg, camera, *, frames: int) -> tuple[Evidence, int]:
    """The evidence of the first ``frames`` paired frames of ``records`` (ground from
    ``irujax.pipeline.ground_stage``, paint probability from ``camera``); and the frames used."""
    from irujax import pipeline
    from irujax.io.reader import iter_chunks

    paired = [r for r in records if r.pointcloud_path is not None and r.image_path is not None]
    got: list = []
    for chunk, real in iter_chunks(paired[: max(frames * 2, frames + 4)],
                                   chunk_size=min(cfg.chunk_size, frames),
                                   point_bucket=cfg.point_bucket,
                                   image_size=camera.input_size):  # fmt: skip
        _, is_ground = pipeline.ground_stage(chunk, cfg=cfg)
        prob = np.asarray(_paint_probability_jit(camera, jnp.asarray(chunk.images)))
        g = np.asarray(is_ground)
        for b in range(real):
            if not chunk.has_image[b] or not g[b].any():
                continue
            v = np.asarray(chunk.valid[b])
            got.append(frame_evidence(np.asarray(chunk.points[b])[v],
                                      np.asarray(chunk.intensity[b])[v], g[b][v], prob[b],
                                      np.asarray(chunk.P[b]), seed=len(got)))  # fmt: skip
            if len(got) == frames:
                break
        if len(got) == frames:
            break
    return (stack_evidence(got) if got else None), len(got)


def paint_hits(ev: Evidence, delta) -> float | None:
    """Fraction of the visible LiDAR paint points whose (blurred) camera paint probability is
    at least 0.5 under the perturbation ``delta`` (``transform``: 3 angles, or 3 angles and 3
    translations): the agreement, in plain terms."""
    D = transform(jnp.asarray(delta, jnp.float32))

    def frame(prob, P, paint, pv):
        hit, n = _sample(jnp.where(prob >= 0.5, 1.0, 0.0), P @ D, paint, pv)
        return jnp.stack([hit, n.astype(jnp.float32)])

    t = np.asarray(jnp.sum(jax.vmap(frame)(ev.paint_prob, ev.P, ev.paint, ev.paint_valid), 0))
    return round(float(t[0] / t[1]), 4) if t[1] > 0 else None


def result_dict(res: CheckResult, calibration, ev: Evidence | None = None) -> dict:
    """``res`` as JSON: angles, translation, scores, warning and the corrected extrinsic of
    ``calibration`` (``T_cam_lidar @ D(best)``); with ``ev``, ``paint_hits`` before and
    after."""
    corrected = np.asarray(calibration.T_cam_lidar, np.float64) @ np.asarray(
        transform(res.delta), np.float64)
    out = {
        "best_rotation_deg": {"yaw": res.best_deg[0], "pitch": res.best_deg[1],
                              "roll": res.best_deg[2]},
        "best_translation_m": {"x": res.best_m[0], "y": res.best_m[1], "z": res.best_m[2]},
        "offset_deg": res.offset_deg,
        "offset_m": res.offset_m,
        "score_stored": res.score_stored,
        "score_best": res.score_best,
        "warn": res.warn,
        "paint_points": res.paint_points,
        "asphalt_points": res.asphalt_points,
        "paint_visible": res.paint_visible,
        "conclusive": res.conclusive,
        "corrected_T_cam_lidar": [[round(float(v), 9) for v in row] for row in corrected],
    }
    if ev is not None:
        out["paint_hits_stored"] = paint_hits(ev, np.zeros(3))
        out["paint_hits_best"] = paint_hits(ev, res.delta)
    return out
