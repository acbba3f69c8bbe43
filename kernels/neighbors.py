"""Neighbour queries on a Warp ``HashGrid``: exact k-NN mean distances and eps-connected components.

Used by ``irujax.stages.outliers`` (statistical outlier removal) and ``irujax.stages.cluster`` (Euclidean
clustering). Both are multi-kernel programs that build an acceleration structure, so they are
exposed to JAX through ``wp.jax_callable`` with graph capture off
(``JaxCallableGraphMode.NONE``: the grid build allocates and the growth loops read a counter back
to the host) and ``vmap_method="sequential"`` (one cloud per call; a batch is a loop).

Input convention of both bridges: the caller compacts the valid points to the front of
``points`` and passes their number in ``num_valid`` (shape ``(1,)``, int32). Rows at and after
``num_valid`` are ignored (their outputs are 0 / -1). The grid is built over the first
``num_valid`` rows only, so padding never enters a cell.

k-NN (``knn_mean_distance``): for every point, the mean Euclidean distance to its
``min(k, num_valid)`` nearest points, the point itself included (distance 0), as Open3D's
``KDTreeFlann::SearchKNN`` returns them for a point of the cloud. Exactness: a query with
radius ``r`` visits every point within ``r``; if at least ``k`` points lie within ``r`` (or all
``num_valid`` do), the ``k`` nearest are among them and the result is exact. Points for which
neither holds are re-queried on a grid rebuilt with ``2 r``, until none is left (the loop ends
at the latest when ``r`` exceeds the cloud's diameter; for finite coordinates). The caller
picks the first radius; a good one holds about ``k`` points for most queries. Coordinates must
be finite: a NaN or inf point has no neighbours (mean 0, count 0) and links to nothing.

Connected components (``connected_components``): points ``i, j`` are linked when
``|p_i - p_j| <= eps``. Parallel union-find by hooking: every thread finds the roots of itself
and of each linked neighbour and hooks the larger root under the smaller with ``atomic_min``;
a compression pass then points every node at its root; repeat until a pass hooks nothing.
Parents only ever decrease and stay inside their component, so the loop terminates and, once a
pass changes nothing, every link joins one tree: the roots are the components, and each root
is its component's smallest index.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

# Hash-table side per axis: the smallest power of two with dim^3 >= 8 n, in [16, 128]. Building
# clears all dim^3 cells (2.9 ms at 128 on one CPU core, 0.3 ms at 64), so small clouds get
# small tables; large ones get enough cells that distant cells rarely share a bucket.
_GRID_DIM_MIN = 16
_GRID_DIM_MAX = 128
# Queries are issued with the radius inflated by this relative amount so that a point exactly
# at distance ``r`` is never lost to rounding in the cell-range computation; the exact test on
# the squared distance then decides.
_QUERY_INFLATE = 1.0 + 1e-5
# The k-NN growth loop stops doubling here (metres, far beyond any scene): a last pass then
# accepts what it found. Only non-finite coordinates can get that far (a NaN or inf point has
# no neighbour; it gets mean distance 0 and 0 neighbours).
_MAX_RADIUS = 1.0e6


@wp.func
def _find_root(parent: wp.array[wp.int32], i: int) -> int:
    r = i
    while parent[r] != r:
        r = parent[r]
    return r


@wp.kernel
def _knn_query(
    # Inputs:
    grid: wp.uint64,
    points: wp.array[wp.vec3],
    query_ids: wp.array[wp.int32],
    num_valid: int,
    k: int,
    radius: float,
    last_pass: int,
    # Outputs:
    best_d2: wp.array2d[float],
    mean_distance_out: wp.array[float],
    num_neighbors_out: wp.array[wp.int32],
    num_incomplete_out: wp.array[wp.int32],
    incomplete_ids_out: wp.array[wp.int32],
):
    slot = wp.tid()
    point_id = query_ids[slot]
    p = points[point_id]
    r2 = radius * radius
    found = int(0)  # noqa: UP018  (Warp: a dynamic variable, mutated in the loop)
    query = wp.hash_grid_query(grid, p, radius * _QUERY_INFLATE)
    other = int(0)  # noqa: UP018  (Warp: written by hash_grid_query_next)
    while wp.hash_grid_query_next(query, other):
        d = points[other] - p
        d2 = wp.dot(d, d)
        if not (d2 <= r2):  # also rejects NaN
            continue
        pos = found
        if found < k:
            found += 1
        else:
            if d2 >= best_d2[point_id, k - 1]:
                continue
            pos = k - 1
        # insertion into the ascending list best_d2[point_id, 0:found]
        while pos > 0 and best_d2[point_id, pos - 1] > d2:
            best_d2[point_id, pos] = best_d2[point_id, pos - 1]
            pos -= 1
        best_d2[point_id, pos] = d2
    if found < k and found < num_valid and last_pass == 0:
        out = wp.atomic_add(num_incomplete_out, 0, 1)
        incomplete_ids_out[out] = point_id
        return
    total = float(0.0)  # noqa: UP018  (Warp: a dynamic variable)
    for m in range(found):
        total += wp.sqrt(best_d2[point_id, m])
    mean_distance_out[point_id] = total / float(wp.max(found, 1))
    num_neighbors_out[point_id] = found


@wp.kernel
def _fill_tail(
    # Inputs:
    num_valid: int,
    float_value: float,
    int_value: int,
    # Outputs:
    float_out: wp.array[float],
    int_out: wp.array[wp.int32],
):
    point_id = wp.tid()
    if point_id >= num_valid:
        float_out[point_id] = float_value
        int_out[point_id] = int_value


@wp.kernel
def _iota(
    # Outputs:
    ids_out: wp.array[wp.int32],
):
    slot = wp.tid()
    ids_out[slot] = slot


@wp.kernel
def _init_parent(
    # Inputs:
    num_valid: int,
    # Outputs:
    parent_out: wp.array[wp.int32],
):
    point_id = wp.tid()
    if point_id < num_valid:
        parent_out[point_id] = point_id
    else:
        parent_out[point_id] = -1


@wp.kernel
def _hook_neighbors(
    # Inputs:
    grid: wp.uint64,
    points: wp.array[wp.vec3],
    eps: float,
    # In-out:
    parent: wp.array[wp.int32],
    changed: wp.array[wp.int32],
):
    point_id = wp.tid()
    p = points[point_id]
    eps2 = eps * eps
    root = _find_root(parent, point_id)
    query = wp.hash_grid_query(grid, p, eps * _QUERY_INFLATE)
    other = int(0)  # noqa: UP018  (Warp: written by hash_grid_query_next)
    while wp.hash_grid_query_next(query, other):
        if other <= point_id:
            continue  # each link is handled once, from its smaller end
        d = points[other] - p
        if not (wp.dot(d, d) <= eps2):  # also rejects NaN
            continue
        other_root = _find_root(parent, other)
        if other_root != root:
            lo = wp.min(root, other_root)
            hi = wp.max(root, other_root)
            wp.atomic_min(parent, hi, lo)
            changed[0] = 1
            root = lo


@wp.kernel
def _compress(
    # In-out:
    parent: wp.array[wp.int32],
):
    point_id = wp.tid()
    parent[point_id] = _find_root(parent, point_id)


# --------------------------------------------------------------------------------------------
# Host side of the callables (runs inside the FFI callback, on JAX's device and stream).
# --------------------------------------------------------------------------------------------

_grids: dict = {}


def _grid_for(device, num_points: int) -> wp.HashGrid:
    """A reusable hash grid per device and table size (creating one allocates its tables)."""
    dim = _GRID_DIM_MIN
    while dim < _GRID_DIM_MAX and dim**3 < 8 * num_points:
        dim *= 2
    key = (str(device), dim)
    grid = _grids.get(key)
    if grid is None:
        grid = wp.HashGrid(dim, dim, dim, device=device)
        _grids[key] = grid
    return grid


def _read_int(arr: wp.array) -> int:
    """arr[0] on the host, ordered after the work queued on the current stream."""
    if arr.device.is_cpu:
        return int(arr.numpy()[0])
    host = wp.empty(1, dtype=wp.int32, device="cpu", pinned=True)
    stream = wp.get_stream(arr.device)
    wp.copy(host, arr, count=1, stream=stream)
    wp.synchronize_stream(stream)
    return int(host.numpy()[0])


def _knn_mean_distance(
    points: wp.array[wp.vec3],
    num_valid: wp.array[wp.int32],
    k: int,
    radius: float,
    mean_distance: wp.array[float],
    num_neighbors: wp.array[wp.int32],
):
    device = points.device
    capacity = points.shape[0]
    n = min(_read_int(num_valid), capacity)
    wp.launch(
        _fill_tail,
        dim=capacity,
        inputs=[n, 0.0, 0],
        outputs=[mean_distance, num_neighbors],
        device=device,
    )
    if n == 0:
        return
    valid_points = points[:n]
    grid = _grid_for(device, n)
    best_d2 = wp.empty((n, k), dtype=float, device=device)
    query_ids = wp.empty(n, dtype=wp.int32, device=device)
    wp.launch(_iota, dim=n, outputs=[query_ids], device=device)
    incomplete_ids = wp.empty(n, dtype=wp.int32, device=device)
    num_incomplete = wp.zeros(1, dtype=wp.int32, device=device)
    num_queries = n
    r = min(float(radius), _MAX_RADIUS)
    while num_queries > 0:
        last_pass = int(r >= _MAX_RADIUS)
        grid.build(valid_points, r)
        num_incomplete.zero_()
        wp.launch(
            _knn_query,
            dim=num_queries,
            inputs=[grid.id, valid_points, query_ids, n, k, r, last_pass],
            outputs=[best_d2, mean_distance, num_neighbors, num_incomplete, incomplete_ids],
            device=device,
        )
        num_queries = _read_int(num_incomplete)
        query_ids, incomplete_ids = incomplete_ids, query_ids
        r = min(2.0 * r, _MAX_RADIUS)


def _connected_components(
    points: wp.array[wp.vec3],
    num_valid: wp.array[wp.int32],
    eps: float,
    root: wp.array[wp.int32],
):
    device = points.device
    capacity = points.shape[0]
    n = min(_read_int(num_valid), capacity)
    wp.launch(_init_parent, dim=capacity, inputs=[n], outputs=[root], device=device)
    if n == 0:
        return
    valid_points = points[:n]
    parent = root[:n]
    grid = _grid_for(device, n)
    grid.build(valid_points, float(eps))
    changed = wp.zeros(1, dtype=wp.int32, device=device)
    while True:
        changed.zero_()
        wp.launch(
            _hook_neighbors,
            dim=n,
            inputs=[grid.id, valid_points, float(eps), parent, changed],
            device=device,
        )
        wp.launch(_compress, dim=n, inputs=[parent], device=device)
        if _read_int(changed) == 0:
            break


# --------------------------------------------------------------------------------------------
# JAX bridges, built once at import.
# --------------------------------------------------------------------------------------------

knn_mean_distance = wp.jax_callable(
    _knn_mean_distance,
    num_outputs=2,
    graph_mode=wp.JaxCallableGraphMode.NONE,
    vmap_method="sequential",
)
"""``(points (N,3) f32, num_valid (1,) i32, k, radius) -> (mean_distance (N,) f32,
num_neighbors (N,) i32)``.

``k`` (int) and ``radius`` (float, first search radius in metres) are static. Rows past
``num_valid`` get 0 / 0.
"""

connected_components = wp.jax_callable(
    _connected_components,
    num_outputs=1,
    graph_mode=wp.JaxCallableGraphMode.NONE,
    vmap_method="sequential",
)
"""``(points (N,3) f32, num_valid (1,) i32, eps) -> root (N,) i32``: the smallest index of each
point's eps-connected component (indices into the compacted rows), -1 past ``num_valid``."""
