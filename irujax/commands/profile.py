"""Time mapping per stage against the number of frames (the paper's Table 4).

For each frame count the first N frames of the sequence are mapped after a warm-up, several
times, and the median seconds of every stage are reported with the mIoU against the
sequence's ground-truth map (when it has one), the paper's Table 4 beside them, and the
speed-up of irujax's geometric path over a NumPy/SciPy reference of the same steps. Writes
profile.json, profile.md and profile.png into --out.

examples:
  irujax profile sim/bench-a --out prof --frames 1,10,20,50,100
  irujax profile sim/bench-a --out prof --frames 1,10 --repeats 5 --device gpu
"""

import argparse
from pathlib import Path

from irujax.commands.map import (
    add_pipeline_arguments,
    build_config,
    check_output_outside_inputs,
    open_sequences,
    run_inputs,
    setup_runtime,
)
from irujax.errors import ConfigError


def _counts(text: str) -> list[int]:
    try:
        counts = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"expected comma-separated frame counts, got {text!r}",
                          field="--frames") from None  # fmt: skip
    if not counts or min(counts) < 1:
        raise ConfigError(f"frame counts must be >= 1, got {text!r}", field="--frames")
    return counts


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data_dir", type=Path, help="dataset root or infrastructure-side folder")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--sequence", default=None, help="profile this sequence (default: the first)")
    add_pipeline_arguments(p, frames=False)
    p.add_argument("--frames", dest="frame_counts", default="1,10,20,50,100",
                   help="comma-separated frame counts (default 1,10,20,50,100)")  # fmt: skip
    p.add_argument("--repeats", type=int, default=3, help="timed runs per frame count (median)")
    p.add_argument("--no-reference", action="store_true",
                   help="skip the NumPy/SciPy reference of the geometric path")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing output directory")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from irujax import atomic, mapping, profiling
    from irujax.io import pcd

    counts = _counts(args.frame_counts)
    if args.repeats < 1:
        raise ConfigError("must be >= 1", field="--repeats")
    cfg = build_config(args)
    atomic.check_writable(args.out)  # before the dataset is read
    root, seqs = open_sequences(args.data_dir, args.sequence, args.tolerance_ms, args.unpaired,
                                ignore_distortion=args.ignore_distortion)
    seq = seqs[0]
    check_output_outside_inputs(args.out, [root, args.data_dir], run_inputs(args, [seq]))
    cfg = dataclasses.replace(cfg, max_frames=None)
    with pcd.point_limit(args.max_points), \
            atomic.output_directory(args.out, force=args.force, marker=True) as tmp:
        setup_runtime(args.device)
        nets = mapping.load_networks(cfg, args.camera_model, args.bev_model)
        say = None if args.quiet else (lambda m: print(f"profiling {m} ...", flush=True))
        rows = profiling.profile_sequence(seq, cfg, nets, counts, repeats=args.repeats,
                                          reference=not args.no_reference, progress=say)  # fmt: skip
        table = profiling.format_table(rows)
        extra = {"sequence": {"id": seq.sequence_id, "intersection": seq.intersection,
                              "frames": len(seq)}, "repeats": args.repeats}  # fmt: skip
        atomic.write_json(tmp / "profile.json", profiling.rows_to_json(rows, cfg, extra))
        atomic.write_text(tmp / "profile.md", f"Device: {profiling.device_description()}\n\n{table}\n")
        profiling.plot(rows, tmp / "profile.png")
    if not args.quiet:
        print(f"Device: {profiling.device_description()}")
        print(table)
        print(f"wrote {args.out}")
    return 0
