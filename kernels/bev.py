"""BEV gridding kernels: per-cell sums, counts, centroid sums and class votes.

Used by ``irujax.stages.bev``. Cell of a point (the paper's Eq. 2, float32 arithmetic exactly as in the
jnp backend): ``i = floor((x - x_min) / cell)``, ``j = floor((y - y_min) / cell)``; the point
counts when ``0 <= i < nx`` and ``0 <= j < ny`` (tested in float before the integer conversion,
so huge or NaN coordinates never overflow an int) and its ``valid`` flag is set.

Every kernel has the frame (batch) axis inside it: inputs ``(B, N)``, accumulators
``(B, nx, ny[, C])`` indexed ``[frame, i, j]``, launch ``(B, N)``. Under ``jax.vmap`` with the
default ``vmap_method="broadcast_all"`` Warp folds the vmapped axis into this leading axis, so
each frame's writes stay in its own slice (no vmapped write lands in another frame's). The
accumulators are ``in_out_argnames``: the caller passes zeros (or a running state) and uses the
returned arrays.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def _cell_of(p: wp.vec3, x_min: float, y_min: float, cell: float, nx: int, ny: int) -> wp.vec2i:
    """(i, j) of the cell holding p, or (-1, -1) outside the grid."""
    fi = wp.floor((p[0] - x_min) / cell)
    fj = wp.floor((p[1] - y_min) / cell)
    if fi >= 0.0 and fi < float(nx) and fj >= 0.0 and fj < float(ny):
        return wp.vec2i(int(fi), int(fj))
    return wp.vec2i(-1, -1)


@wp.kernel
def _scatter_sum_count(
    # Inputs:
    points: wp.array2d[wp.vec3],
    values: wp.array2d[float],
    valid: wp.array2d[wp.bool],
    x_min: float,
    y_min: float,
    cell: float,
    nx: int,
    ny: int,
    # In-out:
    sum_out: wp.array3d[float],
    count_out: wp.array3d[wp.int32],
):
    frame, point_id = wp.tid()
    if not valid[frame, point_id]:
        return
    ij = _cell_of(points[frame, point_id], x_min, y_min, cell, nx, ny)
    if ij[0] < 0:
        return
    wp.atomic_add(sum_out, frame, ij[0], ij[1], values[frame, point_id])
    wp.atomic_add(count_out, frame, ij[0], ij[1], 1)


@wp.kernel
def _accumulate_bev(
    # Inputs:
    points: wp.array2d[wp.vec3],
    intensity: wp.array2d[float],
    camera_class: wp.array2d[wp.int32],
    valid: wp.array2d[wp.bool],
    x_min: float,
    y_min: float,
    cell: float,
    nx: int,
    ny: int,
    num_classes: int,
    # In-out:
    sum_intensity: wp.array3d[float],
    count: wp.array3d[wp.int32],
    sum_dx: wp.array3d[float],
    sum_dy: wp.array3d[float],
    sum_z: wp.array3d[float],
    votes: wp.array4d[wp.int32],
):
    frame, point_id = wp.tid()
    if not valid[frame, point_id]:
        return
    p = points[frame, point_id]
    ij = _cell_of(p, x_min, y_min, cell, nx, ny)
    i = ij[0]
    j = ij[1]
    if i < 0:
        return
    wp.atomic_add(sum_intensity, frame, i, j, intensity[frame, point_id])
    wp.atomic_add(count, frame, i, j, 1)
    # offsets from the cell's lower corner keep float32 sums of many points precise
    wp.atomic_add(sum_dx, frame, i, j, p[0] - (x_min + float(i) * cell))
    wp.atomic_add(sum_dy, frame, i, j, p[1] - (y_min + float(j) * cell))
    wp.atomic_add(sum_z, frame, i, j, p[2])
    c = camera_class[frame, point_id]
    if c >= 0 and c < num_classes:
        wp.atomic_add(votes, frame, i, j, c, 1)


@wp.kernel
def _gather_cells(
    # Inputs:
    points: wp.array2d[wp.vec3],
    valid: wp.array2d[wp.bool],
    cell_map: wp.array3d[wp.int32],
    x_min: float,
    y_min: float,
    cell: float,
    # Outputs:
    value_out: wp.array2d[wp.int32],
):
    frame, point_id = wp.tid()
    value_out[frame, point_id] = -1
    if not valid[frame, point_id]:
        return
    ij = _cell_of(points[frame, point_id], x_min, y_min, cell, cell_map.shape[1], cell_map.shape[2])
    if ij[0] < 0:
        return
    value_out[frame, point_id] = cell_map[frame, ij[0], ij[1]]


# --------------------------------------------------------------------------------------------
# JAX bridges, built once at import. Scalars (grid geometry) are static.
# --------------------------------------------------------------------------------------------

scatter_sum_count = wp.jax_kernel(
    _scatter_sum_count, num_outputs=2, in_out_argnames=["sum_out", "count_out"]
)
"""``(points (B,N,3), values (B,N), valid (B,N), x_min, y_min, cell, nx, ny, sum (B,nx,ny) f32,
count (B,nx,ny) i32) -> [sum, count]``."""

accumulate_bev = wp.jax_kernel(
    _accumulate_bev,
    num_outputs=6,
    in_out_argnames=["sum_intensity", "count", "sum_dx", "sum_dy", "sum_z", "votes"],
)
"""``(points, intensity, camera_class, valid (B,N...), x_min, y_min, cell, nx, ny, num_classes,
sum_intensity, count, sum_dx, sum_dy, sum_z (B,nx,ny), votes (B,nx,ny,C)) -> [the six]``."""

gather_cells = wp.jax_kernel(_gather_cells, num_outputs=1)
"""``(points (B,N,3), valid (B,N), cell_map (B,nx,ny) i32, x_min, y_min, cell) -> [value (B,N)]``
(-1 for invalid points and points outside the grid). Launch and output dims: ``(B, N)``."""
