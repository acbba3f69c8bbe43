"""Peak resident memory of mapping against the number of frames: ``python -m eval.memory``.

    python -m eval.memory DATA_DIR                       # 100 and 1000 frames, fusion
    python -m eval.memory DATA_DIR --frames 10,100,1000 --modality lidar --out mem.json

Each frame count is mapped in a fresh Python process (``irujax.mapping.map_sequence`` with the
shipped networks, outputs written to a temporary directory and discarded), and that process
reports its own peak resident set size (``getrusage(RUSAGE_SELF).ru_maxrss``), so one count's
allocations never hide another's. When the sequence has fewer frames than asked, its records
are read over again in order (frame ``i`` is record ``i mod len``): the reader decodes every
file anew and the pipeline cannot tell a repeated frame from a new one, so the memory
behaviour is that of a longer sequence, though the map is not (the report says how many
distinct frames there were).

What a streaming mapper must show: the peak for 1000 frames close to the one for 100 (the
BEV state, the class votes and the reader's prefetch queue have fixed sizes; nothing grows
per frame but the counters). The issue's target is a ratio of at most 1.5.
"""

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def _child(data_dir: str, sequence: str | None, frames: int, modality: str) -> dict:
    import resource
    import time

    from irujax import io, mapping, runtime
    from irujax.pipeline import PipelineConfig

    runtime.enable_compilation_cache()
    seqs = io.open_dataset(Path(data_dir), missing_sensor_files="skip")
    seq = next(s for s in seqs if sequence in (None, s.sequence_id))
    n = len(seq.records)
    records = tuple(seq.records[i % n] for i in range(frames))
    seq = dataclasses.replace(seq, records=records)
    cfg = PipelineConfig(modality=modality, max_frames=frames)
    nets = mapping.load_networks(cfg)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    smap = mapping.map_sequence(seq, cfg, nets)
    with tempfile.TemporaryDirectory() as tmp:
        mapping.write_outputs(Path(tmp) / "map", smap)
    secs = time.perf_counter() - t
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return {"frames": frames, "distinct_frames": min(n, frames), "modality": modality,
            "frames_read": smap.read.frames, "elements": len(smap.vector_map.elements),
            "peak_rss_mib": peak_kib / 1024, "rss_before_mapping_mib": rss_before / 1024,
            "seconds": secs}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.memory", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("data_dir", help="dataset root or infrastructure-side folder")
    ap.add_argument("--sequence", default=None, help="sequence id (default: the first)")
    ap.add_argument("--frames", default="100,1000", help="comma-separated frame counts")
    ap.add_argument("--modality", default="fusion", choices=("camera", "lidar", "fusion"))
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    try:
        counts = [int(v) for v in args.frames.split(",")]
        if not counts or min(counts) < 1:
            raise ValueError
    except ValueError:
        print(f"eval.memory: error: --frames: expected positive integers, got {args.frames!r}",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.child:
        print(json.dumps(_child(args.data_dir, args.sequence, counts[0], args.modality)))
        return 0
    rows = []
    for n in counts:
        cmd = [sys.executable, "-m", "eval.memory", args.data_dir, "--frames", str(n),
               "--modality", args.modality, "--child"]  # fmt: skip
        if args.sequence:
            cmd += ["--sequence", args.sequence]
        p = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
        if p.returncode != 0:
            tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
            print(f"eval.memory: error: mapping {n} frames failed: {tail}", file=sys.stderr)
            return 1
        row = json.loads(p.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(f"{n:5d} frames ({row['distinct_frames']} distinct): peak RSS "
              f"{row['peak_rss_mib']:.0f} MiB (before mapping {row['rss_before_mapping_mib']:.0f}"
              f" MiB), {row['seconds']:.1f} s", flush=True)  # fmt: skip
    if len(rows) > 1:
        ratio = rows[-1]["peak_rss_mib"] / rows[0]["peak_rss_mib"]
        print(f"peak ratio {rows[-1]['frames']} / {rows[0]['frames']} frames: {ratio:.2f}")
    if args.out is not None:
        from irujax.atomic import write_json
        from irujax.profiling import device_description

        write_json(args.out, {"command": "python -m eval.memory " + " ".join(argv or sys.argv[1:]),
                              "device": device_description(), "rows": rows})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
