"""Camera projection of LiDAR points and class lookup in the camera network's class map.

Data-level fusion of the paper (Eq. 1): a ground point ``X = (x, y, z)`` in the sensor frame
goes to pixel coordinates through the 3x4 projection ``P = K [R|t]`` exactly as given
(``Calibration.projection``; for a class map at the network's resolution the caller passes
``Calibration.scaled(width, height).projection``)::

    [u', v', w]^T = P [x, y, z, 1]^T,    u = u' / w,    v = v' / w.

A point is *visible* when it is valid, ``w > near`` (in front of the camera: with K's last row
``[0, 0, 1]``, ``w`` is the camera-frame depth ``z_cam``) and ``0 <= u < width``,
``0 <= v < height``. Pixel convention: pixel ``(col, row)`` covers ``u in [col, col + 1)`` and
``v in [row, row + 1)`` (integer coordinates are pixel corners, ``col + 0.5`` is a centre), so
the nearest-pixel lookup is ``class_map[floor(v), floor(u)]``.

Backends: ``"jnp"`` (fuses with the surrounding XLA program) and ``"warp"``
(``kernels.projection``). Both evaluate ``((P0 x + P1 y) + P2 z) + P3`` in float32 and agree
to rounding; a point within about 1e-4 px of a pixel edge, of the image border, or within
1e-6 m of the near plane may land on the other side in one of them.

>>> import jax.numpy as jnp
>>> P = jnp.array([[100.0, 0, 50, 0], [0, 100.0, 40, 0], [0, 0, 1.0, 0]])
>>> pts = jnp.array([[0.0, 0.0, 10.0], [0.1, 0.2, 10.0], [0.0, 0.0, -5.0]])
>>> uv, vis = project_points(pts, jnp.ones(3, bool), P, 100, 80)
>>> uv[:2].tolist(), vis.tolist()
([[50.0, 40.0], [51.0, 42.0]], [True, True, False])
>>> cmap = jnp.zeros((80, 100), jnp.int32).at[42, 51].set(3)
>>> lookup_classes(cmap, uv, vis).tolist()
[0, 3, -1]
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax.arrays import point_cloud


def _kproj():
    """``kernels.projection``, imported on first use: importing irujax needs no Warp (the training
    code and the jnp backends run without it), the Warp backends do."""
    from kernels import projection

    return projection


BACKENDS = ("jnp", "warp")

_In = Array | np.ndarray


@dataclasses.dataclass(frozen=True)
class ProjectParams:
    """Parameters of the projection stage.

    Attributes:
      near: points with ``w <= near`` (metres in front of the camera) are not visible.
      backend: ``"jnp"`` or ``"warp"``.
    """

    near: float = 0.1
    backend: str = "jnp"

    def __post_init__(self):
        if not self.near >= 0.0:
            raise ValueError(f"ProjectParams.near must be >= 0, got {self.near}")
        if self.backend not in BACKENDS:
            raise ValueError(
                f"ProjectParams.backend must be one of {BACKENDS}, got {self.backend!r}"
            )


def project_points(
    points: Float[_In, "n 3"],
    valid: Bool[_In, " n"],
    P: Float[_In, "3 4"],
    width: int,
    height: int,
    *,
    params: ProjectParams = ProjectParams(),
) -> tuple[Float[Array, "n 2"], Bool[Array, " n"]]:
    """Pixel coordinates of every point and whether it is visible in a width x height image.

    Args:
      points: (N, 3) float32 sensor-frame xyz, metres.
      valid: (N,) bool.
      P: (3, 4) float32 projection matrix (homogeneous sensor point -> homogeneous pixel).
      width: image width in pixels (static).
      height: image height in pixels (static).
      params: near plane and backend.

    Returns:
      ``(uv, visible)``: (N, 2) float32 pixel coordinates ``(u, v)`` (``(-1, -1)`` where the
      point is invalid or not in front of the camera; ``u/w, v/w`` otherwise, even when
      outside the image) and (N,) bool.
    """
    p, v = point_cloud(points, valid)
    Pm = jnp.asarray(P, dtype=jnp.float32)
    if Pm.shape != (3, 4):
        raise ValueError(f"P: expected (3, 4), got {Pm.shape}")
    width, height = int(width), int(height)
    if width <= 0 or height <= 0:
        raise ValueError(f"width/height must be positive, got {(width, height)}")
    if params.backend == "warp":
        uv, vis = _kproj().project_points(
            p[None], v[None], Pm[None], width, height, float(params.near)
        )
        return uv[0], vis[0]
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    a = Pm[0, 0] * x + Pm[0, 1] * y + Pm[0, 2] * z + Pm[0, 3]
    b = Pm[1, 0] * x + Pm[1, 1] * y + Pm[1, 2] * z + Pm[1, 3]
    w = Pm[2, 0] * x + Pm[2, 1] * y + Pm[2, 2] * z + Pm[2, 3]
    front = v & (w > params.near)
    safe_w = jnp.where(front, w, 1.0)
    u = jnp.where(front, a / safe_w, -1.0)
    vv = jnp.where(front, b / safe_w, -1.0)
    visible = front & (u >= 0) & (u < width) & (vv >= 0) & (vv < height)
    return jnp.stack([u, vv], axis=-1), visible


def lookup_classes(
    class_map: Int[_In, "h w"],
    uv: Float[_In, "n 2"],
    visible: Bool[_In, " n"],
    *,
    backend: str = "jnp",
) -> Int[Array, " n"]:
    """The class of each visible point's pixel: ``class_map[floor(v), floor(u)]``, -1 if not seen.

    Args:
      class_map: (H, W) int32 per-pixel classes at the resolution ``uv`` was computed for.
      uv: (N, 2) float32 pixel coordinates from ``project_points``.
      visible: (N,) bool from ``project_points`` (computed with this W, H).
      backend: ``"jnp"`` or ``"warp"``.

    Returns:
      (N,) int32 class per point, -1 where not visible.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    m = jnp.asarray(class_map, dtype=jnp.int32)
    q = jnp.asarray(uv, dtype=jnp.float32)
    vis = jnp.asarray(visible)
    if m.ndim != 2 or q.ndim != 2 or q.shape[1] != 2 or vis.shape != q.shape[:1]:
        raise ValueError(
            f"class_map (H, W), uv (N, 2), visible (N,); got {m.shape} {q.shape} {vis.shape}"
        )
    if backend == "warp":
        (out,) = _kproj().lookup_classes(q[None], vis[None], m[None])
        return out[0]
    h, w = m.shape
    # visible pixels are in range already; the clip only keeps the gather of hidden ones legal
    col = jnp.clip(jnp.floor(q[:, 0]), 0, w - 1).astype(jnp.int32)
    row = jnp.clip(jnp.floor(q[:, 1]), 0, h - 1).astype(jnp.int32)
    return jnp.where(vis, m[row, col], -1)


def camera_classes(
    points: Float[_In, "n 3"],
    valid: Bool[_In, " n"],
    P: Float[_In, "3 4"],
    class_map: Int[_In, "h w"],
    *,
    params: ProjectParams = ProjectParams(),
) -> tuple[Int[Array, " n"], Bool[Array, " n"]]:
    """``project_points`` then ``lookup_classes`` with the class map's own (W, H).

    Returns ``(class, visible)``: (N,) int32 (-1 = not seen) and (N,) bool.
    """
    h, w = jnp.shape(class_map)
    uv, vis = project_points(points, valid, P, w, h, params=params)
    return lookup_classes(class_map, uv, vis, backend=params.backend), vis


def camera_classes_batch(
    points: Float[_In, "b n 3"],
    valid: Bool[_In, "b n"],
    P: Float[_In, "b 3 4"],
    class_map: Int[_In, "b h w"],
    *,
    params: ProjectParams = ProjectParams(),
) -> tuple[Int[Array, "b n"], Bool[Array, "b n"]]:
    """``camera_classes`` over a batch of B frames (``jax.vmap``; padded points + masks)."""
    fn = functools.partial(camera_classes, params=params)
    return jax.vmap(fn)(
        jnp.asarray(points, jnp.float32),
        jnp.asarray(valid),
        jnp.asarray(P, jnp.float32),
        jnp.asarray(class_map, jnp.int32),
    )


def project_points_batch(
    points: Float[_In, "b n 3"],
    valid: Bool[_In, "b n"],
    P: Float[_In, "b 3 4"],
    width: int,
    height: int,
    *,
    params: ProjectParams = ProjectParams(),
) -> tuple[Float[Array, "b n 2"], Bool[Array, "b n"]]:
    """``project_points`` over a batch of B frames sharing one image size (``jax.vmap``)."""
    fn = functools.partial(project_points, width=width, height=height, params=params)
    return jax.vmap(fn)(
        jnp.asarray(points, jnp.float32), jnp.asarray(valid), jnp.asarray(P, jnp.float32)
    )
