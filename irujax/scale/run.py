"""A whole ``irujax map-many`` run: ``map_many`` skips finished sequences (``finished``: a
complete ``OUT/<name>/`` mapped with the same config, so a rerun resumes), maps the rest with
an executor, compares each map with a previous run's, and keeps ``OUT/manifest.json`` up to
date after every sequence.
"""

import collections
import contextlib
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from irujax import atomic
from irujax.config import to_dict
from irujax.errors import (
    ConfigError,
    DataFormatError,
    IrujaxError,
    MissingDataError,
    OutputExistsError,
)
from irujax.pipeline import PipelineConfig
from irujax.scale.executors import run_local, run_ray
from irujax.scale.inputs import CHANGES_DIR, MANIFEST_NAME, SequenceTask
from irujax.scale.task import MapJob, one_line

EXECUTORS: tuple[str, ...] = ("local", "ray")
MANIFEST_VERSION = 1


def _record(task: SequenceTask) -> dict:
    return {"name": task.name, "dataset": str(task.dataset),
            "sequence_id": task.sequence.sequence_id, "intersection": task.sequence.intersection,
            "status": "pending", "output": None, "elements": None, "seconds": None,
            "attempts": 0, "error": None}  # fmt: skip


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def finished(out_dir: Path, cfg: PipelineConfig) -> dict | None:
    """The summary of a complete output in ``out_dir`` mapped with ``cfg``, or None if there is
    no complete output.

    A complete output has its ``summary.json`` (written last, inside an atomic directory).

    Raises:
      ConfigError: the output was mapped with another configuration (names the fields).
    """
    summary_path = out_dir / "summary.json"
    if not summary_path.is_file():
        return None
    try:
        summary = json.loads(summary_path.read_text())
        stored = json.loads((out_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataFormatError(f"unreadable finished output ({e}); pass --force to remap",
                              path=out_dir) from None  # fmt: skip
    want = json.loads(json.dumps(to_dict(cfg)))
    if stored != want and cfg.modality == "fusion" and stored.get("modality") != "fusion":
        # map_sequence falls back to one branch when a sensor is missing: that is the same run
        fallback = dataclasses.replace(cfg, modality=stored["modality"])
        want = json.loads(json.dumps(to_dict(fallback)))
    if stored != want:
        a, b = _flat(stored), _flat(want)
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise ConfigError(f"mapped with another configuration (differs in {', '.join(diff[:5])}); "
                          "pass --force to remap", path=out_dir / "config.json", field="config")
    return summary


def _diff_previous(name: str, out: Path, previous: Path, params) -> dict:
    """Compares ``out/<name>/map.geojson`` with ``previous/<name>/map.geojson``, each weighed
    by the ``coverage.npz`` beside it (a map without one counts as having seen everything)."""
    from irujax import changes
    from irujax.export import read_map

    old_path = previous / name / "map.geojson"
    new_path = out / name / "map.geojson"
    if not old_path.is_file():
        return {"changed": None, "changes_error": f"{old_path}: no previous map"}
    try:
        from irujax import evidence

        old, new = read_map(old_path), read_map(new_path)
        d = changes.diff_maps(old, new, params=params, old_coverage=evidence.read_beside(old_path),
                              new_coverage=evidence.read_beside(new_path))  # fmt: skip
        target = out / CHANGES_DIR / name
        with atomic.output_directory(target, force=True, marker=True) as tmp:
            changes.write_diff(tmp, old, new, d, old_path=old_path, new_path=new_path,
                               title=name)  # fmt: skip
    except (IrujaxError, ValueError) as e:
        return {"changed": None, "changes_error": one_line(e)}
    return {"changed": d.changed, "changes": d.counts(), "changes_report": str(target)}


def map_many(
    tasks: list[SequenceTask],
    job: MapJob,
    *,
    executor: str = "local",
    retries: int = 2,
    address: str | None = None,
    num_gpus_per_task: float | None = None,
    num_cpus_per_task: float = 1.0,
    previous: str | Path | None = None,
    diff_params: Any = None,
    planned_failures: list[dict] | tuple = (),
    on_result: Callable[[dict], None] | None = None,
) -> dict:
    """Maps every task (skipping finished ones) and writes ``job.out/manifest.json``.

    Args:
      tasks: from ``plan``.
      job: what the tasks share (output root, config, networks, export options).
      executor: ``"local"`` (this process) or ``"ray"`` (a Ray cluster: the one this process
        is connected to, else ``address``, else ``RAY_ADDRESS`` or a new local one).
      retries: resubmissions of a task that failed with an unexpected exception, and Ray's
        ``max_task_retries`` for a task whose worker process died.
      address: Ray cluster address (``"auto"``, ``"ray://head:10001"``, ``"head:6379"``).
      num_gpus_per_task: GPUs per Ray actor (default: 1 when the cluster has GPUs, else 0).
      num_cpus_per_task: CPUs per Ray actor.
      previous: a former ``map-many`` output: compare each map with ``previous/<name>/``.
      diff_params: ``irujax.changes.DiffParams`` for the comparison.
      planned_failures: failure records from ``plan``; they go into the manifest as they are.
      on_result: called with each sequence's manifest record when it is final.

    Returns:
      The manifest: ``sequences`` (per sequence: ``name``, ``dataset``, ``sequence_id``,
      ``intersection``, ``status`` done / skipped / failed, ``output``, ``elements``,
      ``seconds``, ``attempts``, ``error``, and with ``previous`` ``changed`` + ``changes``),
      ``failures`` (name, dataset, error), ``counts``, ``config``, ``executor``.

    Raises:
      OutputExistsError: ``job.out`` holds other files and no manifest (without ``force``).
      ConfigError: a bad executor option, Ray missing, or networks that cannot be loaded.
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"expected one of {EXECUTORS}, got {executor!r}", field="--executor")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"must be an integer >= 0, got {retries!r}", field="--retries")
    out = Path(job.out).absolute()
    if out.exists() and not out.is_dir():
        raise OutputExistsError("exists and is not a directory", path=out, field="--out")
    foreign = out.is_dir() and any(out.iterdir()) and not (out / MANIFEST_NAME).is_file()
    if foreign and not job.force:
        raise OutputExistsError("exists and holds no map-many manifest; pass --force to map "
                                "into it", path=out, field="--out")  # fmt: skip
    previous = None if previous is None else Path(previous).absolute()
    if previous is not None and not previous.is_dir():
        raise MissingDataError("no such directory", path=previous, field="--previous")
    if previous is not None and previous.resolve() == out.resolve():
        raise ConfigError("must be an earlier output, not --out itself", path=previous,
                          field="--previous")  # fmt: skip
    if diff_params is None and previous is not None:
        from irujax.changes import DiffParams

        diff_params = DiffParams()
    job = dataclasses.replace(job, out=out)
    try:
        fresh = not out.exists() or not any(out.iterdir())
        out.mkdir(parents=True, exist_ok=True)
        if fresh:  # only a root map-many made is marked as irujax's (not a user's folder)
            atomic.write_text(out / atomic.MARKER, "written by irujax map-many\n")
    except OSError as e:
        raise IrujaxError(f"cannot create the output root ({e.strerror or e})", path=out,
                          field="--out") from None

    records = {t.name: _record(t) for t in tasks}
    failed_early = [dict(f) for f in planned_failures]
    manifest: dict[str, Any] = {
        "version": MANIFEST_VERSION,
        "executor": executor,
        "out": str(out),
        "previous": None if previous is None else str(previous),
        "config": to_dict(job.cfg),
        "sequences": [],
        "failures": [],
        "counts": {},
    }

    def save():
        seqs = list(records.values()) + failed_early
        manifest["sequences"] = seqs
        manifest["failures"] = [{"name": r["name"], "dataset": r["dataset"], "error": r["error"]}
                                for r in seqs if r["status"] == "failed"]  # fmt: skip
        counts = collections.Counter(r["status"] for r in seqs)
        manifest["counts"] = {k: counts.get(k, 0) for k in ("done", "skipped", "failed", "pending")}
        if previous is not None:
            manifest["counts"]["changed"] = sum(r.get("changed") is True for r in seqs)
        atomic.write_json(out / MANIFEST_NAME, manifest)

    def finish(rec: dict) -> None:
        if previous is not None and rec["status"] in ("done", "skipped"):
            rec.update(_diff_previous(rec["name"], out, previous, diff_params))
        elif previous is not None:
            rec.update(changed=None, changes_error="not mapped")
        save()
        if on_result is not None:
            on_result(rec)

    todo: list[SequenceTask] = []
    save()
    for rec in failed_early:
        finish(rec)
    for t in tasks:
        rec = records[t.name]
        if job.force:
            todo.append(t)
            continue
        try:
            summary = finished(out / t.name, job.cfg)
        except IrujaxError as e:
            rec.update(status="failed", error=one_line(e))
            finish(rec)
            continue
        if summary is None:
            todo.append(t)
            continue
        rec.update(status="skipped", output=str(out / t.name), elements=summary.get("elements"),
                   seconds=summary.get("seconds_total"))  # fmt: skip
        finish(rec)

    if not todo:
        results = run_local([], job, retries)
    elif executor == "local":
        results = run_local(todo, job, retries)
    else:
        results = run_ray(todo, job, retries, address=address,
                           num_gpus_per_task=num_gpus_per_task,
                           num_cpus_per_task=num_cpus_per_task)  # fmt: skip
    try:
        with contextlib.closing(results):
            for task, res in results:
                rec = records[task.name]
                rec.update(status=res["status"], elements=res["elements"],
                           seconds=res["seconds"], attempts=res["attempts"], error=res["error"],
                           output=str(out / task.name) if res["status"] == "done" else None)
                if res["status"] == "done":
                    rec["modality"] = res["modality"]
                    rec["host"] = res["host"]
                finish(rec)
                if res["fatal"]:
                    raise ConfigError(f"{res['error']} (every task would fail alike; "
                                      "stopped)")  # fmt: skip
    finally:
        save()
    return manifest
