"""Camera projection kernels: LiDAR points -> pixels through a 3x4 ``P``, and class-map lookup.

Used by ``irujax.stages.project``. ``[u', v', w]^T = P [x, y, z, 1]^T``; a point is visible when it is
valid, ``w > near`` (in front of the camera: for ``P = K [R|t]`` with K's last row
``[0, 0, 1]``, ``w`` is the camera-frame depth), and ``u = u'/w``, ``v = v'/w`` fall in
``0 <= u < width``, ``0 <= v < height``. Pixel ``(col, row) = (floor(u), floor(v))``: pixel
``(c, r)`` covers ``u in [c, c+1)``, ``v in [r, r+1)``, so integer coordinates are pixel corners
and ``c + 0.5`` is a pixel centre.

The frame axis is inside every kernel (points ``(B, N)``, ``P`` ``(B,)`` of 3x4, class maps
``(B, H, W)``), so ``jax.vmap`` with the default ``broadcast_all`` folds into it correctly.
The products are evaluated in the same order as the jnp backend
(``((P0 x + P1 y) + P2 z) + P3``) so both give the same float32 values.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

mat34 = wp.types.matrix(shape=(3, 4), dtype=wp.float32)


@wp.kernel
def _project_points(
    # Inputs:
    points: wp.array2d[wp.vec3],
    valid: wp.array2d[wp.bool],
    P: wp.array[mat34],
    width: int,
    height: int,
    near: float,
    # Outputs:
    uv_out: wp.array2d[wp.vec2],
    visible_out: wp.array2d[wp.bool],
):
    frame, point_id = wp.tid()
    p = points[frame, point_id]
    m = P[frame]
    a = m[0, 0] * p[0] + m[0, 1] * p[1] + m[0, 2] * p[2] + m[0, 3]
    b = m[1, 0] * p[0] + m[1, 1] * p[1] + m[1, 2] * p[2] + m[1, 3]
    w = m[2, 0] * p[0] + m[2, 1] * p[1] + m[2, 2] * p[2] + m[2, 3]
    visible = valid[frame, point_id] and w > near
    u = float(-1.0)  # noqa: UP018  (Warp: dynamic variables, reassigned below)
    v = float(-1.0)  # noqa: UP018
    if visible:
        u = a / w
        v = b / w
        visible = u >= 0.0 and u < float(width) and v >= 0.0 and v < float(height)
    uv_out[frame, point_id] = wp.vec2(u, v)
    visible_out[frame, point_id] = visible


@wp.kernel
def _lookup_classes(
    # Inputs:
    uv: wp.array2d[wp.vec2],
    visible: wp.array2d[wp.bool],
    class_map: wp.array3d[wp.int32],
    # Outputs:
    class_out: wp.array2d[wp.int32],
):
    frame, point_id = wp.tid()
    class_out[frame, point_id] = -1
    if not visible[frame, point_id]:
        return
    q = uv[frame, point_id]
    col = wp.clamp(int(wp.floor(q[0])), 0, class_map.shape[2] - 1)
    row = wp.clamp(int(wp.floor(q[1])), 0, class_map.shape[1] - 1)
    class_out[frame, point_id] = class_map[frame, row, col]


# --------------------------------------------------------------------------------------------
# JAX bridges, built once at import.
# --------------------------------------------------------------------------------------------

project_points = wp.jax_kernel(_project_points, num_outputs=2)
"""``(points (B,N,3), valid (B,N), P (B,3,4), width, height, near)`` ->
``[uv (B,N,2), visible (B,N)]``."""

lookup_classes = wp.jax_kernel(_lookup_classes, num_outputs=1)
"""``(uv (B,N,2), visible (B,N), class_map (B,H,W) i32) -> [class (B,N) i32]`` (-1 = not seen)."""
