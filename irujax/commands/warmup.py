"""Compile irujax map's programs into the persistent compilation cache, ahead of a run.

A fresh irujax process loads its compiled programs from the user's cache directory
($XDG_CACHE_HOME/irujax/jax-cc, or ~/.cache/irujax/jax-cc; IRUJAX_COMPILATION_CACHE names
another directory, or 'off'), so that only the first process to need a program compiles it.
warmup compiles them once, up front, for the given config and networks:

- with DATA_DIR: exactly the chunk shapes mapping its sequences will run (their point clouds
  are read to size the chunks; images are not decoded);
- without: clouds of --points points (default 100,000), at every frame count a chunk can
  hold. A chunk's capacity is its largest cloud rounded up to point_bucket (4096 points by
  default), so 100,000 warms chunks whose largest cloud has 98,305-102,400 points; clouds of
  other sizes still compile on first use (once: then they are cached too).

Each modality of --modality (default fusion and lidar) compiles programs of its own.
Programs of frames without a point cloud (inverse perspective mapping) are not warmed.

examples:
  irujax warmup                               # the default config, 100k-point clouds
  irujax warmup data/V2X-Seq-SPD              # what mapping this dataset needs
  irujax warmup --points 60000,110000 --modality lidar
"""

import argparse
from pathlib import Path

from irujax.commands.map import (
    DEFAULT_MAX_POINTS,
    add_network_and_config_arguments,
    build_config,
    open_sequences,
    setup_runtime,
)
from irujax.errors import ConfigError

MODALITIES = ("camera", "lidar", "fusion")
DEFAULT_POINTS = 100_000
"""Cloud size warmed without DATA_DIR (one point capacity at the default ``point_bucket``)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data_dir", type=Path, nargs="?", default=None,
                   help="dataset root or infrastructure-side folder to size the chunks from "
                        "(default: clouds of --points points)")  # fmt: skip
    p.add_argument("--sequence", default=None, help="only this sequence of DATA_DIR")
    p.add_argument("--modality", default="fusion,lidar",
                   help="comma-separated modalities to compile for (default fusion,lidar)")
    p.add_argument("--fusion", choices=("points", "vectors"), default="points",
                   help="result-level fusion, as for irujax map (default: points)")  # fmt: skip
    p.add_argument("--points", default=None, metavar="N[,N...]",
                   help=f"points per cloud to compile for without DATA_DIR (default "
                        f"{DEFAULT_POINTS}); with DATA_DIR, added to its sizes")  # fmt: skip
    p.add_argument("--labelled-capacities", default="4096,8192", metavar="C[,C...]",
                   help="labelled-point capacities of the SOR + clustering program, powers of "
                        "two (default 4096,8192: maps of up to 8192 cells per class)")  # fmt: skip
    add_network_and_config_arguments(p)
    p.add_argument("--max-points", type=int, default=None, metavar="N",
                   help=f"most points one point cloud may declare (default "
                        f"{DEFAULT_MAX_POINTS:,})")  # fmt: skip


def _ints(text: str, field: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"expected comma-separated integers, got {text!r}", field=field) from None
    if not values or min(values) < 1:
        raise ConfigError(f"expected integers >= 1, got {text!r}", field=field)
    return values


def _modalities(text: str) -> list[str]:
    mods = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in mods if m not in MODALITIES]
    if not mods or bad:
        raise ConfigError(f"expected a comma-separated list of {', '.join(MODALITIES)}, got "
                          f"{text!r}", field="--modality")  # fmt: skip
    return list(dict.fromkeys(mods))


def run(args: argparse.Namespace) -> int:
    import time

    from irujax import cli, mapping, runtime, warmup
    from irujax.io import pcd

    mods = _modalities(args.modality)
    points = _ints(args.points, "--points") if args.points is not None else []
    caps = _ints(args.labelled_capacities, "--labelled-capacities")
    if any(c & (c - 1) for c in caps):
        raise ConfigError(f"capacities must be powers of two, got {args.labelled_capacities!r}",
                          field="--labelled-capacities")  # fmt: skip
    configs = {m: build_config(argparse.Namespace(**{**vars(args), "modality": m}))
               for m in mods}  # fmt: skip
    seqs = []
    if args.data_dir is not None:
        _, seqs = open_sequences(args.data_dir, args.sequence, args.tolerance_ms)
    elif not points:
        points = [DEFAULT_POINTS]
    say = (lambda m: None) if args.quiet else (lambda m: print(f"compiling {m} ...", flush=True))
    with pcd.point_limit(args.max_points), runtime.count_compiles() as compiles:
        cache = setup_runtime(args.device)
        if cache is None and not args.quiet:
            print(f"note: the compilation cache is off ({runtime.CACHE_ENV}): nothing is kept "
                  "for the next process")  # fmt: skip
        done = []
        for m, cfg in configs.items():
            nets = mapping.load_networks(cfg, args.camera_model, args.bev_model)
            shapes = set(warmup.shapes_for_points(points, cfg))
            for seq in seqs:
                shapes |= set(warmup.shapes_for_records(mapping.select_records(seq, cfg), cfg))
            done += warmup.warm(cfg, nets.camera, nets.bev, shapes,
                                labelled_capacities=[c for c in caps
                                                     if c >= cfg.min_labelled_capacity],
                                progress=say)  # fmt: skip
    if not args.quiet:
        for c in done:
            print(f"  {c.modality:6s} {c.program:20s} {c.shape:28s} {c.seconds:6.1f} s")
        where = cache if cache is not None else "nowhere (cache off)"
        print(f"{len(done)} compile steps in {time.perf_counter() - cli.STARTED:.1f} s, compilation "
              f"cache {compiles.describe()}: {where}")
    return 0
