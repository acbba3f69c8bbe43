"""Cold and warm start of ``irujax map``: ``python -m eval.startup``.

    python -m eval.startup DATA_DIR                      # fusion, the default config
    python -m eval.startup DATA_DIR --modality lidar --out startup.json

Runs ``python -m irujax`` in fresh processes, each with a compilation cache (and a Warp kernel
cache) of its own in a temporary directory, one after the other:

1. ``map`` with both caches empty (cold: every program compiled);
2. ``map`` again with what run 1 left (a second run);
3. with new empty caches, ``warmup DATA_DIR``, then ``map`` (after warmup).

For each: the wall time of the whole process as the shell sees it (Python start-up, imports,
networks, mapping, every output written), the time to the first frame as ``irujax map``
reports it in ``summary.json`` (``startup.seconds_to_first_frame``: from the CLI's start to the
first chunk mapped), and how the compilation cache was found (programs loaded / compiled).
Then, in one more fresh process with run 1's warm cache, where a warm start's time goes:
imports, loading the networks, reading the first chunk, loading the serialized chunk program
(``irujax.programs``; or tracing it where it is not serialized), lowering its call, loading
its compiled code from the cache, and running it (``phases``). Prints Markdown tables; ``--out``
also writes the rows as JSON.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(args: list[str], work: Path, cache: str) -> tuple[float, subprocess.CompletedProcess]:
    env = dict(os.environ, IRUJAX_COMPILATION_CACHE=str(work / f"cc-{cache}"),
               XDG_CACHE_HOME=str(work / f"xdg-{cache}"))  # fmt: skip
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "irujax", *args], env=env, capture_output=True,
                       text=True)  # fmt: skip
    wall = time.perf_counter() - t
    if r.returncode != 0:
        sys.exit(f"eval.startup: {' '.join(args[:2])} failed:\n{r.stderr[-2000:]}")
    return wall, r


def measure(data_dir: Path, modality: str, work: Path, extra: list[str]) -> list[dict]:
    """The three runs of the module docstring; one row each (warmup's own row too)."""
    rows = []

    def map_row(name: str, cache: str) -> None:
        out = work / f"out-{len(rows)}"
        wall, _ = _run(["map", str(data_dir), "--out", str(out), "--modality", modality, "-q",
                        *extra], work, cache)  # fmt: skip
        summ = json.loads((out / "summary.json").read_text())
        st = summ["startup"]
        rows.append({"run": name, "wall_s": round(wall, 2),
                     "first_frame_s": st["seconds_to_first_frame"],
                     "map_s": summ["seconds_total"],
                     "cache": st["compilation_cache"]})  # fmt: skip

    map_row("map, empty cache (cold)", "a")
    map_row("map again (second run)", "a")
    wall, r = _run(["warmup", str(data_dir), "--modality", modality, *extra], work, "b")
    rows.append({"run": "warmup DATA_DIR, empty cache", "wall_s": round(wall, 2),
                 "first_frame_s": None, "map_s": None,
                 "cache": {"summary": r.stdout.strip().splitlines()[-1]}})  # fmt: skip
    map_row("map after warmup", "b")
    return rows


def _phases_child(data_dir: str, modality: str, sets: list[str]) -> None:
    """Runs in the child: prints ``{"phase": seconds}`` as one JSON line."""
    t0 = time.perf_counter()
    out: dict[str, float] = {}

    def lap(name: str) -> None:
        nonlocal t0
        t = time.perf_counter()
        out[name] = round(t - t0, 3)
        t0 = t

    import jax
    import flax.nnx  # noqa: F401

    from irujax import io, mapping, pipeline, runtime
    from irujax.config import apply_overrides
    from irujax.io.reader import iter_chunks

    lap("import jax, flax, irujax")
    runtime.enable_compilation_cache()
    cfg = apply_overrides(pipeline.PipelineConfig(modality=modality), sets)
    nets = mapping.load_networks(cfg)
    lap("load the networks")
    (seq, *_) = io.open_dataset(Path(data_dir))
    records = [r for r in mapping.select_records(seq, cfg) if r.pointcloud_path is not None]
    size = nets.camera.input_size if cfg.uses_camera else None
    chunk, _ = next(iter_chunks(records, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                                image_size=size, load_images=size is not None))  # fmt: skip
    lap("index the dataset, read the first chunk")
    state = pipeline.initial_state(cfg)
    camera = nets.camera if cfg.uses_camera else None
    prog = pipeline.chunk_update_program
    entry = prog.specialize(state, chunk, camera, cfg=cfg)
    args = (state, chunk, camera)
    if entry is not None:
        n = prog.loaded
        lap("load the serialized chunk program" if n else "trace and export the chunk program")
        call, _ = entry
        args = tuple(jax.tree_util.tree_leaves(args))
        lowered = call.lower(*args)
        lap("lower its call")
    else:
        lowered = prog.jitted.trace(state, chunk, camera, cfg=cfg).lower()
        lap("trace and lower the chunk program (not serialized)")
    with runtime.count_compiles() as cc:
        compiled = lowered.compile()
    lap(f"compile it ({cc.state} cache)")
    jax.block_until_ready(compiled(*args))
    lap(f"run it ({chunk.points.shape[0]} frames)")
    print(json.dumps(out))


def phases(data_dir: Path, modality: str, work: Path, sets: list[str]) -> dict[str, float]:
    """``_phases_child`` in a fresh process with cache ``a`` (warm after ``measure``)."""
    env = dict(os.environ, IRUJAX_COMPILATION_CACHE=str(work / "cc-a"),
               XDG_CACHE_HOME=str(work / "xdg-a"))  # fmt: skip
    code = (f"from eval.startup import _phases_child; "
            f"_phases_child({str(data_dir)!r}, {modality!r}, {sets!r})")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       cwd=Path(__file__).resolve().parent.parent)  # fmt: skip
    if r.returncode != 0:
        sys.exit(f"eval.startup: phases failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def format_table(rows: list[dict]) -> str:
    lines = ["| run | process wall s | first frame s | mapping s | compilation cache |",
             "|---|---:|---:|---:|---|"]

    def f(v):
        return "-" if v is None else f"{v:.1f}"

    for r in rows:
        cc = r["cache"]
        cache = (f"{cc['state']} ({cc['hits']} loaded, {cc['misses']} compiled)"
                 if "state" in cc else "fills it")  # fmt: skip
        lines.append(f"| {r['run']} | {f(r['wall_s'])} | {f(r['first_frame_s'])} | "
                     f"{f(r['map_s'])} | {cache} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.startup", description=__doc__.split("\n")[0])
    p.add_argument("data_dir", type=Path)
    p.add_argument("--modality", choices=("camera", "lidar", "fusion"), default="fusion")
    p.add_argument("--out", type=Path, default=None, help="also write the rows as JSON here")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, passed to warmup and map alike")  # fmt: skip
    args = p.parse_args(argv)
    extra = [a for kv in args.set for a in ("--set", kv)]
    with tempfile.TemporaryDirectory(prefix="irujax-startup-") as work:
        rows = measure(args.data_dir, args.modality, Path(work), extra)
        warm = phases(args.data_dir.resolve(), args.modality, Path(work), args.set)
    print(format_table(rows))
    print("\n| warm start, one process | s |\n|---|---:|")
    for k, v in warm.items():
        print(f"| {k} | {v:.2f} |")
    if args.out is not None:
        args.out.write_text(json.dumps({"modality": args.modality, "rows": rows,
                                        "warm_start_phases_s": warm}, indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
