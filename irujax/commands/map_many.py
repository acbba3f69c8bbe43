"""Map many sequences, in this process or on a Ray cluster, and flag changed intersections.

ROOT_OR_MANIFEST is a folder of dataset directories (each an SPD / DAIR-V2X
infrastructure-side dataset, e.g. many 'irujax simulate' outputs), one dataset, or a
manifest: JSON (a list of paths or of {"path", "sequences" | "sequence", "name"} objects) or
text (one 'PATH [SEQUENCE_ID ...]' per line). Every sequence is mapped exactly as 'irujax map'
maps it (same flags, same files) into OUT/<intersection>_<sequence>/, atomically.

OUT and every OUT/<name>/ hold the marker file .irujax-output: --force replaces only
folders irujax wrote. OUT may not be, hold or lie inside an input dataset or --previous.
OUT/manifest.json records what was done: per sequence its status (done / skipped / failed),
output folder, element counts, seconds and error, and a 'failures' list. A rerun skips the
sequences already finished (a complete folder mapped with the same config) and retries the
rest; --force remaps everything. Failed tasks are retried (--retries) and then reported
without stopping the others; the exit status is 1 when any sequence failed.

With --previous DIR each new map is compared with DIR/<name>/map.geojson ('irujax diff'):
the manifest says 'changed: true/false' with counts per kind, and OUT/changes/<name>/ holds
changes.json and changes.png. Only confident changes set 'changed': a difference where one of
the two maps saw the place too little (fewer frames, occlusion; the coverage.npz beside each
map) is counted as 'unobserved' instead.

examples:
  irujax map-many sims/ --out maps/2026-06
  irujax map-many units.json --out maps/2026-07 --previous maps/2026-06
  irujax map-many units.txt --out maps/x --executor ray --address auto --num-gpus-per-task 1
  ray start --head --port 6379; irujax map-many sims/ --out maps/x --executor ray

SCALING.md says how to start a Ray cluster over several machines.
"""

import argparse
import logging
from pathlib import Path

from irujax.commands.map import add_pipeline_arguments, build_config, parse_origin, setup_runtime
from irujax.errors import ConfigError

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", type=Path, metavar="ROOT_OR_MANIFEST",
                   help="folder of dataset directories, one dataset, or a manifest file")
    p.add_argument("--out", type=Path, required=True, help="output root (one folder per sequence)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: this process (default); ray: a Ray cluster")  # fmt: skip
    p.add_argument("--address", default=None,
                   help="Ray cluster address ('auto', 'HEAD:6379', 'ray://HEAD:10001'); "
                        "default: RAY_ADDRESS or a new local cluster")  # fmt: skip
    p.add_argument("--num-gpus-per-task", type=float, default=None, metavar="X",
                   help="GPUs per Ray worker (default 1 when the cluster has GPUs, else 0; "
                        "0.5 puts two workers on a GPU)")  # fmt: skip
    p.add_argument("--num-cpus-per-task", type=float, default=1.0, metavar="X",
                   help="CPUs per Ray worker (default 1)")  # fmt: skip
    p.add_argument("--retries", type=int, default=2,
                   help="retries of a failed or crashed task (default 2)")  # fmt: skip
    p.add_argument("--previous", type=Path, default=None, metavar="DIR",
                   help="an earlier map-many output to compare each map with")  # fmt: skip
    p.add_argument("--threshold-m", type=float, default=0.5,
                   help="--previous: an element moved by at least this much has changed "
                        "(default 0.5 m)")  # fmt: skip
    p.add_argument("--match-radius-m", type=float, default=2.0,
                   help="--previous: same-class elements farther apart are removed + added, "
                        "not moved (default 2.0 m)")  # fmt: skip
    add_pipeline_arguments(p)
    p.add_argument("--origin", default=None, metavar="LAT,LON",
                   help="WGS84 origin of the sensor frames: RFC 7946 GeoJSON and Lanelet2 OSM")
    p.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    p.add_argument("--force", action="store_true",
                   help="remap and replace finished sequences too")  # fmt: skip


def _model(spec: str, flag: str, used: bool) -> str:
    """A checkpoint flag as the workers need it: 'default' or an absolute existing directory."""
    from irujax.mapping import DEFAULT_MODEL

    if spec == DEFAULT_MODEL or not used:
        return spec
    path = Path(spec).expanduser().absolute()
    if not path.is_dir():
        raise ConfigError("no such checkpoint directory", path=path, field=flag)
    return str(path)


def _summary_lines(manifest: dict) -> list[str]:
    c = manifest["counts"]
    lines = [f"{c['done']} mapped, {c['skipped']} already done, {c['failed']} failed"
             + (f", {c['changed']} changed" if "changed" in c else "")]  # fmt: skip
    for f in manifest["failures"]:
        lines.append(f"  failed: {f['name']}: {f['error']}")
    for r in manifest["sequences"]:
        if r.get("changed"):
            n = ", ".join(f"{v} {k}" for k, v in r["changes"].items() if v and k != "unchanged")
            lines.append(f"  changed: {r['name']}: {n}")
        elif r.get("changes_error"):
            lines.append(f"  not compared: {r['name']}: {r['changes_error']}")
    return lines


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from irujax import scale

    cfg = build_config(args)
    origin = parse_origin(args.origin)
    if args.retries < 0:
        raise ConfigError(f"must be >= 0, got {args.retries}", field="--retries")
    if args.address is not None and args.executor != "ray":
        raise ConfigError("--address needs --executor ray", field="--address")
    if args.executor == "ray":
        scale.import_ray()  # fail early, before reading every dataset
    diff_params = None
    if args.previous is not None:
        from irujax.changes import DiffParams

        try:
            diff_params = DiffParams(threshold_m=args.threshold_m,
                                     match_radius_m=args.match_radius_m)  # fmt: skip
        except ValueError as e:
            raise ConfigError(str(e), field="--threshold-m / --match-radius-m") from None
    networks = scale.NetworkSpec(
        camera=_model(args.camera_model, "--camera-model", cfg.uses_camera),
        bev=_model(args.bev_model, "--bev-model", cfg.uses_lidar),
    )
    from irujax import atomic

    atomic.check_writable(args.out)  # before every dataset is read, not after
    entries = scale.read_inputs(args.inputs)
    with tqdm(total=len(entries), unit="dataset", desc="reading", disable=args.quiet,
              leave=False) as bar:  # fmt: skip
        tasks, failures = scale.plan(entries, tolerance_ms=args.tolerance_ms,
                                     on_dataset=lambda _: bar.update(1),
                                     ignore_distortion=args.ignore_distortion,
                                     unpaired=args.unpaired)  # fmt: skip
    # the output root may not be, hold or lie inside any input (a --force would delete it)
    from irujax.commands.map import check_output_outside_inputs, run_inputs

    inputs = run_inputs(args, [t.sequence for t in tasks])
    roots = [t.dataset for t in tasks] + [e.path for e in entries]
    if args.previous is not None:  # an earlier output is read too: never written into
        roots.append(args.previous)
    check_output_outside_inputs(args.out, roots, inputs)
    if args.executor == "local":
        setup_runtime(args.device)
    job = scale.MapJob(out=args.out, cfg=cfg, networks=networks, origin_latlon=origin,
                       pictures=not args.no_pictures, force=args.force, device=args.device,
                       max_points=args.max_points)
    with tqdm(total=len(tasks) + len(failures), unit="seq", desc="mapping",
              disable=args.quiet) as bar:  # fmt: skip

        def on_result(rec: dict) -> None:
            bar.update(1)
            if rec["status"] == "failed":
                bar.write(f"failed: {rec['name']}: {rec['error']}")

        manifest = scale.map_many(
            tasks, job, executor=args.executor, retries=args.retries, address=args.address,
            num_gpus_per_task=args.num_gpus_per_task, num_cpus_per_task=args.num_cpus_per_task,
            previous=args.previous, diff_params=diff_params, planned_failures=failures,
            on_result=on_result,
        )  # fmt: skip
    if not args.quiet:
        print("\n".join(_summary_lines(manifest)))
        print(f"wrote {Path(args.out) / scale.MANIFEST_NAME}")
    return 1 if manifest["failures"] else 0
