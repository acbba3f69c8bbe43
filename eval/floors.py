"""Each mapping stage's time against its floor: ``python -m eval.floors PROFILE.json``.

    python -m eval.floors prof/profile.json                    # measures this device
    python -m eval.floors h100/profile_gpu.json --bandwidth-gbs 3350 --gflops 67000

The floor of a stage is ``max(bytes / bandwidth, flops / throughput)``: the bytes it must move
at least once through main memory and the arithmetic it must do at least, over the device's
memory bandwidth and float32 throughput. Without ``--bandwidth-gbs`` / ``--gflops`` both are
*measured* here (a jitted 256 MiB array copy; a jitted 2048 x 2048 float32 matmul, best of 5);
a profile from another machine needs that machine's numbers given explicitly (the report then
says they were given, not measured).

Work per stage, for F frames of N points (``--points``, the profile's mean when it records
one) and the default ``PipelineConfig``:

- ground: RANSAC scores ``num_iterations`` hypotheses on every point (6 flops each: a dot
  product, an offset, an abs, a compare) in one pass over the points, then
  ``refine_iterations`` refits (one pass each); a pass reads 16 bytes a point (xyz +
  intensity, float32);
- projection+lookup: a 3 x 4 projection (about 30 flops) and one class-map read per point;
  16 bytes in, 1 out;
- gridding: one read of the point (16 bytes) and read-modify-writes of the cell's sums,
  count and class votes (about 40 bytes a point);
- camera_net / bev_net: the network's flops from XLA's cost analysis of its forward pass at
  the shipped checkpoint's input size (the camera net once per frame, the BEV net once per map);
  bytes are its input and the weights;
- read, outliers, clustering, vectorization, export: decode-bound or host-side steps on a
  few thousand cells; no floor is modelled (their time is listed as measured).
"""

import argparse
import json
import sys
import time
from pathlib import Path


def _best_seconds(f, *args) -> float:
    """Best of 5 timed calls of the jitted ``f(*args)``, after one that compiles."""
    f(*args).block_until_ready()
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        f(*args).block_until_ready()
        best = min(best, time.perf_counter() - t)
    return best


def measure_bandwidth_gbs(mib: int = 256) -> float:
    """Best-of-5 bytes moved per second (read + write) by a jitted copy of ``mib`` MiB."""
    import jax
    import jax.numpy as jnp

    x = jnp.ones((mib * 1024 * 1024 // 4,), jnp.float32)
    return 2 * x.nbytes / _best_seconds(jax.jit(lambda a: a * 1.0001), x) / 1e9


def measure_gflops(n: int = 2048) -> float:
    """Best-of-5 float32 matmul throughput, GFLOP/s."""
    import jax
    import jax.numpy as jnp

    a = jnp.ones((n, n), jnp.float32)
    return 2 * n**3 / _best_seconds(jax.jit(lambda u, v: u @ v), a, a) / 1e9


def network_cost(modality: str) -> dict:
    """Flops and bytes of one forward pass of the shipped ``modality`` network."""
    import jax
    import jax.numpy as jnp

    from irujax import mapping, pipeline, segment

    net = mapping.load_network(mapping.DEFAULT_MODEL, modality)
    if modality == "camera":
        w, h = net.input_size
        x = jnp.zeros((1, h, w, 3), jnp.float32)
    else:
        g = pipeline.PipelineConfig().grid
        x = jnp.zeros((1, g.nx, g.ny, int(net.meta["in_channels"])), jnp.float32)
    cost = jax.jit(segment._apply).lower(net, x).compile().cost_analysis()
    if isinstance(cost, list):  # older jax: one dict per computation
        cost = cost[0]
    weights = sum(v.nbytes for v in jax.tree.leaves(net.state))
    return {"flops": float(cost.get("flops", 0.0)), "bytes": float(x.nbytes + weights)}


def stage_work(frames: int, points: int, nets: dict) -> dict:
    """(bytes, flops) each modelled stage must at least move / compute."""
    from irujax.pipeline import PipelineConfig

    g = PipelineConfig().ground
    passes = 1 + g.refine_iterations
    n = frames * points
    return {
        "ground": (passes * n * 16.0, g.num_iterations * n * 6.0),
        "projection+lookup": (n * 17.0, n * 30.0),
        "gridding": (n * 56.0, n * 10.0),
        "camera_net": (frames * nets["camera"]["bytes"], frames * nets["camera"]["flops"]),
        "bev_net": (nets["bev"]["bytes"], nets["bev"]["flops"]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.floors", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("profile", type=Path, help="profile.json written by irujax profile")
    ap.add_argument("--points", type=int, default=None, help="points per frame (default: the profile's)")
    ap.add_argument("--bandwidth-gbs", type=float, default=None, help="memory bandwidth, GB/s")
    ap.add_argument("--gflops", type=float, default=None, help="float32 throughput, GFLOP/s")
    ap.add_argument("--out", type=Path, default=None, help="write the table as JSON here")
    args = ap.parse_args(argv)
    try:
        prof = json.loads(args.profile.read_text())
        rows = prof["rows"]
        if not isinstance(rows, list) or not all("frames" in r and "seconds" in r for r in rows):
            raise ValueError("rows: expected a list of {frames, seconds}")
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"eval.floors: error: {args.profile}: not a profile.json ({e})", file=sys.stderr)
        return 2
    measured = args.bandwidth_gbs is None or args.gflops is None
    bw = args.bandwidth_gbs or measure_bandwidth_gbs()
    fl = args.gflops or measure_gflops()
    points = args.points or int(prof.get("sequence", {}).get("mean_points_per_frame", 0)) or 80_000
    nets = {m: network_cost(m) for m in ("camera", "bev")}
    src = "measured here" if measured else "given"
    print(f"device numbers ({src}): {bw:.1f} GB/s, {fl:.1f} GFLOP/s; {points} points per frame; "
          f"camera net {nets['camera']['flops'] / 1e9:.2f} GFLOP, BEV net "
          f"{nets['bev']['flops'] / 1e9:.2f} GFLOP per forward pass")  # fmt: skip
    print("| frames | stage | measured s | floor s | measured / floor | bound by |")
    print("|---|---|---|---|---|---|")
    table = []
    for r in rows:
        f = r["frames"]
        work = stage_work(f, points, nets)
        for stage, secs in r["seconds"].items():
            if stage in ("fused", "from_files", "streamed", "geometric"):
                continue
            entry = {"frames": f, "stage": stage, "measured_s": secs}
            if stage in work:
                b, fp = work[stage]
                tb, tf = b / (bw * 1e9), fp / (fl * 1e9)
                floor = max(tb, tf)
                entry.update(floor_s=floor, ratio=secs / floor if floor > 0 else None,
                             bound="memory" if tb >= tf else "compute")  # fmt: skip
                print(f"| {f} | {stage} | {secs:.4f} | {floor:.5f} | {secs / floor:.0f}x | "
                      f"{entry['bound']} |")  # fmt: skip
            else:
                print(f"| {f} | {stage} | {secs:.4f} | - | - | not modelled |")
            table.append(entry)
    if args.out is not None:
        from irujax.atomic import write_json

        write_json(args.out, {"profile": str(args.profile), "bandwidth_gbs": bw, "gflops": fl,
                              "device_numbers": src, "points_per_frame": points,
                              "networks": nets, "rows": table})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
