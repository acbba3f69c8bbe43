"""Micro-benchmarks of irujax's dense stages: ``python -m eval.bench kernels``.

    python -m eval.bench kernels                     # 1, 10, 50 frames of 55k points
    python -m eval.bench kernels --frames 1 10 --out bench.json
    python -m eval.bench kernels --stages bev,cluster --repeats 5

Expected: about 2 minutes on a 2-core CPU; unchanged on a GPU (the device is JAX's default,
and every Warp bridge runs on the device of its JAX inputs).

For every stage and frame count B the benchmark builds one synthetic chunk of B frames of
``--points`` points (a road plane at z = -1.7 m, gently sloped, 2 cm noise; dashed dividers,
a stop line and a zebra crossing painted brighter than asphalt; walls and vehicle boxes as
off-ground structure; a fresh noise draw per frame), jits the stage once, and reports:

- ``first_s``: the first call (trace + XLA compile + Warp module load + one run);
- ``steady_s``: the median of ``--repeats`` further calls (compile excluded), with
  ``block_until_ready``;
- ``reference_s``: the float64 NumPy/SciPy reference of ``tests/reference/dense.py`` on the same
  inputs (one run; skipped when the repository's tests are not present).

What each stage gets for B frames:

- ``ground``: ``fit_ground_plane_batch`` (one frame after the other, ``lax.map``) over the B
  frames (reference: the same hypotheses scored and refitted in float64, frame by frame).
- ``project``: ``camera_classes_batch`` (projection + class lookup in a 288 x 512 class map).
- ``bev``: one ``bev.update`` of the whole (B, N) chunk onto the default 600 x 600 grid.
- ``outliers`` / ``cluster``: SOR (k = 20) and 0.5 m Euclidean clustering of the *painted cells*
  after accumulating the B frames (centroids of the occupied cells whose mean intensity is
  paint-bright): the roadside LiDAR hits the same ground spots every frame, so the map's
  element points are cells, bounded by the grid, not raw point lists.
- ``outliers_frame`` (B = 1 only): SOR of one raw frame (55k points), the k-NN kernel's stress
  case.

The jnp k-NN backend is O(N^2); on CPU it is only run up to ``--jnp-knn-max`` points.
"""

import argparse
import dataclasses
import functools
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np

STAGES = ("ground", "project", "bev", "outliers", "cluster", "outliers_frame")


# --------------------------------------------------------------------------------------------
# Synthetic inputs
# --------------------------------------------------------------------------------------------


def synthetic_frames(num_frames: int, num_points: int, seed: int = 0):
    """(B, N, 3) float32 points, (B, N) intensity, (B, N) valid (some padding)."""
    rng = np.random.default_rng(seed)
    # a fixed scene (same seed), a fresh sensor-noise draw per frame
    scene = np.random.default_rng(1234)
    ng = int(0.85 * num_points)
    xy = np.c_[scene.uniform(10, 70, ng), scene.uniform(-30, 30, ng)]
    z = -1.7 + 0.02 * (xy[:, 0] - 10) * 0.3 + 0.005 * xy[:, 1]
    lane = np.abs(((xy[:, 1] + 1.75) % 3.5) - 1.75) < 0.075  # dividers every 3.5 m
    dashed = ((xy[:, 0] % 6.0) < 2.0) | (np.abs(xy[:, 1]) < 0.1)
    stop = (np.abs(xy[:, 0] - 30.0) < 0.2) & (xy[:, 1] > 0)
    zebra = (
        (xy[:, 0] > 32.0) & (xy[:, 0] < 36.0) & (np.abs(xy[:, 1]) < 15) & ((xy[:, 1] % 1.0) < 0.4)
    )
    paint = (lane & dashed) | stop | zebra
    inten_g = np.where(paint, scene.uniform(0.6, 0.9, ng), scene.uniform(0.05, 0.3, ng))
    no = num_points - ng
    walls = np.c_[
        scene.uniform(10, 70, no // 2), np.full(no // 2, 31.0), scene.uniform(-1.7, 6, no // 2)
    ]
    boxes = scene.uniform([15, -20, -1.4], [60, 20, 0.0], (no - no // 2, 3))
    base = np.concatenate([np.c_[xy, z], walls, boxes])
    inten = np.concatenate([inten_g, scene.uniform(0.0, 0.5, no)])
    pts = base[None] + rng.normal(0, 0.02, (num_frames, num_points, 3))
    valid = np.ones((num_frames, num_points), bool)
    valid[:, -num_points // 50 :] = False  # padding at the end of each frame
    return (
        pts.astype(np.float32),
        np.broadcast_to(inten, (num_frames, num_points)).astype(np.float32),
        valid,
    )


def roadside_projection(width: int = 512, height: int = 288) -> np.ndarray:
    """A DAIR-like 1920 x 1080 camera looking down into +x, scaled to the network size."""
    from irujax.types import Calibration

    K = np.array([[2180.0, 0, 960.0], [0, 2200.0, 540.0], [0, 0, 1.0]])
    p = np.radians(12.0)
    Rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    T = np.eye(4)
    T[:3, :3] = Rx @ np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    calib = Calibration(K=K, image_size=(1920, 1080), T_cam_lidar=T).scaled(width, height)
    return calib.projection.astype(np.float32)


def _bucket(n: int, step: int = 4096) -> int:
    return max(step, -(-n // step) * step)


# --------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------


def _block(tree):
    import jax

    for leaf in jax.tree_util.tree_leaves(tree):
        leaf.block_until_ready()
    return tree


def time_jitted(fn, args, repeats: int) -> tuple[float, float]:
    """(first call seconds, median steady seconds) of ``fn(*args)`` (already jitted)."""
    t0 = time.perf_counter()
    _block(fn(*args))
    first = time.perf_counter() - t0
    steady = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        _block(fn(*args))
        steady.append(time.perf_counter() - t0)
    return first, statistics.median(steady)


def time_once(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def load_reference():
    """``tests/reference/dense.py`` of this checkout, or None when the tests aren't present."""
    path = Path(__file__).resolve().parents[1] / "tests" / "reference" / "dense.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("_irujax_bench_reference_dense", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------------------------
# The kernels benchmark
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Row:
    """One measurement: seconds, or None where the run or the reference was skipped."""

    stage: str
    backend: str
    frames: int
    points: int
    first_s: float | None
    steady_s: float | None
    reference_s: float | None
    note: str = ""


def _ground_reference(ref, pts, valid, triples, params) -> None:
    for b in range(len(pts)):
        thr, tilt, refine = params.distance_threshold, params.max_tilt_deg, params.refine_iterations
        ref.ransac_ground(pts[b], valid[b], triples[b], thr, tilt, refine)


def _project_reference(ref, pts, valid, Ps, cmaps) -> None:
    H, W = cmaps.shape[1:]
    for b in range(len(pts)):
        uv, vis, _ = ref.project_points(pts[b], valid[b], Ps[b], W, H, 0.1)
        ref.lookup_classes(cmaps[b], uv, vis)


def painted_cells(pts, inten, valid, grid):
    """Centroids of the occupied cells whose mean intensity is paint-bright, padded to a bucket."""
    import jax
    import jax.numpy as jnp

    from irujax.stages import bev

    cls = jnp.full(valid.shape, -1, jnp.int32)
    state = jax.jit(functools.partial(bev.update, grid=grid))(
        bev.init(grid, 4), pts, inten, valid, cls
    )
    cen, occ = bev.cell_centroids(state, grid=grid)
    mean = np.asarray(bev.bev_image(state.sum_intensity, state.count)[..., 0])
    sel = np.asarray(occ) & (mean > 0.45)
    p = np.asarray(cen)[sel].astype(np.float32)
    cap = _bucket(len(p))
    out = np.zeros((cap, 3), np.float32)
    out[: len(p)] = p
    v = np.zeros(cap, bool)
    v[: len(p)] = True
    return out, v


def run_kernels(args) -> list[Row]:
    import jax

    from irujax.stages import bev, cluster, ground, outliers, project
    from irujax.types import GridSpec

    ref = None if args.no_reference else load_reference()
    device = jax.devices()[0]
    stages = [s.strip() for s in args.stages.split(",")] if args.stages else list(STAGES)
    for s in stages:
        if s not in STAGES:
            raise SystemExit(f"eval.bench: unknown stage {s!r}; expected some of {STAGES}")
    on_cpu = device.platform == "cpu"
    rows: list[Row] = []
    grid = GridSpec()
    P = roadside_projection()
    H, W = 288, 512

    def put(*a):
        return [jax.device_put(x, device) for x in a]

    for B in args.frames:
        pts_np, inten_np, valid_np = synthetic_frames(B, args.points, seed=B)
        pts, inten, valid = put(pts_np, inten_np, valid_np)
        n_total = int(valid_np.sum())

        if "ground" in stages:
            params = ground.GroundParams()
            fn = jax.jit(functools.partial(ground.fit_ground_plane_batch, params=params))
            first, steady = time_jitted(fn, (pts, valid), args.repeats)
            t_ref = None
            if ref is not None:
                triples = [
                    np.asarray(ground.sample_hypotheses(pts_np[b], valid_np[b], params=params)[0])
                    for b in range(B)
                ]

                t_ref = time_once(_ground_reference, ref, pts_np, valid_np, triples, params)
            rows.append(Row("ground", "jnp", B, n_total, first, steady, t_ref))

        if "project" in stages:
            rng = np.random.default_rng(B)
            cmaps_np = rng.integers(0, 4, (B, H, W)).astype(np.int32)
            Ps_np = np.broadcast_to(P, (B, 3, 4)).copy()
            cmaps, Ps = put(cmaps_np, Ps_np)
            t_ref = None
            if ref is not None:
                t_ref = time_once(_project_reference, ref, pts_np, valid_np, Ps_np, cmaps_np)
            for backend in project.BACKENDS:
                params = project.ProjectParams(backend=backend)
                fn = jax.jit(functools.partial(project.camera_classes_batch, params=params))
                first, steady = time_jitted(fn, (pts, valid, Ps, cmaps), args.repeats)
                rows.append(Row("project", backend, B, n_total, first, steady, t_ref))

        if "bev" in stages:
            cls_np = np.random.default_rng(B).integers(-1, 4, (B, args.points)).astype(np.int32)
            (cls,) = put(cls_np)
            t_ref = None
            if ref is not None:
                t_ref = time_once(
                    ref.bev_accumulate,
                    pts_np,
                    inten_np,
                    valid_np,
                    cls_np,
                    grid.x_min,
                    grid.y_min,
                    grid.cell,
                    grid.nx,
                    grid.ny,
                    4,
                )
            for backend in bev.BACKENDS:
                fn = jax.jit(functools.partial(bev.update, grid=grid, backend=backend))
                first, steady = time_jitted(
                    fn, (bev.init(grid, 4), pts, inten, valid, cls), args.repeats
                )
                rows.append(Row("bev", backend, B, n_total, first, steady, t_ref))

        if "outliers" in stages or "cluster" in stages:
            cells_np, cvalid_np = painted_cells(pts, inten, valid, grid)
            cells, cvalid = put(cells_np, cvalid_np)
            n_cells = int(cvalid_np.sum())
            note = "painted-cell centroids"
            if "outliers" in stages:
                t_ref = (
                    None if ref is None else time_once(ref.sor_open3d, cells_np, cvalid_np, 20, 2.0)
                )
                for backend in outliers.BACKENDS:
                    if backend == "jnp" and on_cpu and len(cells_np) > args.jnp_knn_max:
                        rows.append(
                            Row(
                                "outliers",
                                backend,
                                B,
                                n_cells,
                                None,
                                None,
                                t_ref,
                                f"{note}; skipped: O(N^2) on CPU",
                            )
                        )
                        continue
                    params = outliers.OutlierParams(backend=backend)
                    fn = jax.jit(
                        functools.partial(outliers.remove_statistical_outliers, params=params)
                    )
                    first, steady = time_jitted(fn, (cells, cvalid), args.repeats)
                    rows.append(Row("outliers", backend, B, n_cells, first, steady, t_ref, note))
            if "cluster" in stages:
                params = cluster.ClusterParams()
                t_ref = None
                if ref is not None:
                    t_ref = time_once(
                        ref.euclidean_clusters, cells_np, cvalid_np, params.eps, params.min_points
                    )
                fn = jax.jit(functools.partial(cluster.euclidean_clusters, params=params))
                first, steady = time_jitted(fn, (cells, cvalid), args.repeats)
                rows.append(Row("cluster", "warp", B, n_cells, first, steady, t_ref, note))

        if "outliers_frame" in stages and B == 1:
            p1, v1 = pts[0], valid[0]
            t_ref = (
                None if ref is None else time_once(ref.sor_open3d, pts_np[0], valid_np[0], 20, 2.0)
            )
            for backend in outliers.BACKENDS:
                if backend == "jnp" and on_cpu and args.points > args.jnp_knn_max:
                    rows.append(
                        Row(
                            "outliers_frame",
                            backend,
                            1,
                            int(valid_np[0].sum()),
                            None,
                            None,
                            t_ref,
                            "raw frame; skipped: O(N^2) on CPU",
                        )
                    )
                    continue
                params = outliers.OutlierParams(backend=backend)
                fn = jax.jit(functools.partial(outliers.remove_statistical_outliers, params=params))
                first, steady = time_jitted(fn, (p1, v1), args.repeats)
                rows.append(
                    Row(
                        "outliers_frame",
                        backend,
                        1,
                        int(valid_np[0].sum()),
                        first,
                        steady,
                        t_ref,
                        "raw frame",
                    )
                )
        print(f"  frames={B}: done", file=sys.stderr, flush=True)
    return rows


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e3:10.1f}"


def print_table(rows: list[Row], device: str) -> None:
    print(f"irujax dense stages on {device} (times in ms; first = trace + compile + first run)")
    head = (
        f"{'stage':<15}{'backend':<8}{'frames':>7}{'points':>10}"
        f"{'first':>11}{'steady':>11}{'reference':>11}  note"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r.stage:<15}{r.backend:<8}{r.frames:>7}{r.points:>10}{_fmt(r.first_s):>11}"
            f"{_fmt(r.steady_s):>11}{_fmt(r.reference_s):>11}  {r.note}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m eval.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="suite", metavar="SUITE", required=True)
    k = sub.add_parser("kernels", help="dense stages: ground, project, bev, outliers, cluster")
    k.add_argument(
        "--frames", type=int, nargs="+", default=[1, 10, 50], help="frame counts (1 10 50)"
    )
    k.add_argument("--points", type=int, default=55_000, help="points per frame (55000)")
    k.add_argument("--repeats", type=int, default=3, help="steady-state calls per measurement (3)")
    k.add_argument("--stages", default="", help=f"comma-separated subset of {','.join(STAGES)}")
    k.add_argument(
        "--jnp-knn-max",
        type=int,
        default=20_000,
        help="largest cloud for the O(N^2) jnp k-NN on CPU (20000)",
    )
    k.add_argument("--no-reference", action="store_true", help="skip the NumPy/SciPy references")
    k.add_argument("--out", type=Path, help="write the results as JSON here")
    args = parser.parse_args(argv)
    if any(b < 1 for b in args.frames) or args.points < 100 or args.repeats < 1:
        parser.error("--frames must be >= 1, --points >= 100, --repeats >= 1")

    import jax

    import kernels  # noqa: F401  (quiet Warp initialisation)

    device = jax.devices()[0]
    device_name = f"{device.platform}:{getattr(device, 'device_kind', device.platform)}"
    rows = run_kernels(args)
    print_table(rows, device_name)
    if args.out is not None:
        from irujax import atomic

        payload = {
            "suite": "kernels",
            "device": device_name,
            "jax": jax.__version__,
            "warp": __import__("warp").__version__,
            "points_per_frame": args.points,
            "repeats": args.repeats,
            "rows": [dataclasses.asdict(r) for r in rows],
        }
        atomic.write_json(args.out, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
