"""Inputs and tasks of ``irujax map-many``: datasets to sequences, named output folders.

``read_inputs(path)`` turns a folder of dataset directories (or one dataset), or a manifest
listing them (JSON or text), into ``DatasetEntry`` s; ``plan(entries)`` opens every dataset
(``irujax.io.open_dataset``) and makes one ``SequenceTask`` per sequence, named like
``irujax map`` names its per-sequence folders (``task_name``); datasets that cannot be opened
become failure records of the manifest.
"""

import dataclasses
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from irujax.errors import ConfigError, DataFormatError, IrujaxError, MissingDataError
from irujax.io.names import MAX_NAME_CHARS, safe_component
from irujax.types import Sequence

MANIFEST_NAME = "manifest.json"
"""The record of a run, in ``OUT``."""
CHANGES_DIR = "changes"
"""``OUT/changes/<name>/``: the change reports against ``previous``."""

_SIDE_NAMES = ("infrastructure-side", "single-infrastructure-side")
_SAFE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")
_RESERVED = {MANIFEST_NAME, CHANGES_DIR}

@dataclasses.dataclass(frozen=True)
class DatasetEntry:
    """One dataset to map.

    Attributes:
      path: the dataset directory (an SPD / DAIR-V2X root or side folder).
      sequences: the sequence ids to map, or None for all of them.
      name: the output folder name; only for an entry that maps exactly one sequence.
    """

    path: Path
    sequences: tuple[str, ...] | None = None
    name: str | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class SequenceTask:
    """One sequence to map into ``OUT/<name>/``."""

    name: str
    dataset: Path
    sequence: Sequence


def _is_dataset(path: Path) -> bool:
    """Whether ``path`` itself is a dataset (its data_info.json here or in a side folder)."""
    return (path / "data_info.json").is_file() or any(
        (path / s / "data_info.json").is_file() for s in _SIDE_NAMES
    )


def _manifest_entry(item: Any, i: int, where: Path) -> DatasetEntry:
    field = f"[{i}]"
    if isinstance(item, str):
        item = {"path": item}
    if not isinstance(item, dict):
        raise DataFormatError("expected a path or an object with 'path'", path=where, field=field)
    unknown = sorted(set(item) - {"path", "sequence", "sequences", "name"})
    if unknown:
        raise DataFormatError(f"unknown keys {unknown}; expected path, sequence(s), name",
                              path=where, field=field)  # fmt: skip
    path = item.get("path")
    if not isinstance(path, str) or not path:
        raise DataFormatError("expected a non-empty string", path=where, field=f"{field}.path")
    if "sequence" in item and "sequences" in item:
        raise DataFormatError("give 'sequence' or 'sequences', not both", path=where, field=field)
    seqs = item.get("sequences", [item["sequence"]] if "sequence" in item else None)
    if seqs is not None and (
        not isinstance(seqs, list) or not seqs or not all(isinstance(s, str) and s for s in seqs)
    ):
        raise DataFormatError("expected a non-empty list of sequence id strings", path=where,
                              field=f"{field}.sequences")  # fmt: skip
    name = item.get("name")
    if name is not None:
        if not isinstance(name, str):
            raise DataFormatError("expected a string", path=where, field=f"{field}.name")
        check_name(name, where=where, field=f"{field}.name")
        if seqs is not None and len(seqs) != 1:
            raise DataFormatError("'name' needs exactly one sequence", path=where,
                                  field=f"{field}.name")  # fmt: skip
    p = Path(path).expanduser()
    return DatasetEntry(
        path=(p if p.is_absolute() else where.parent / p).absolute(),
        sequences=None if seqs is None else tuple(seqs),
        name=name,
    )


def read_manifest(path: str | Path) -> list[DatasetEntry]:
    """Reads a manifest of datasets: JSON or text; relative paths are relative to its folder.

    JSON: a list (or ``{"datasets": [...]}``) whose items are a path string or an object
    ``{"path": ..., "sequences": [ids] | "sequence": id, "name": folder}``. Text: one dataset
    per line, ``PATH [SEQUENCE_ID ...]`` separated by whitespace; ``#`` starts a comment.

    Raises:
      MissingDataError: no such file.
      DataFormatError: malformed (names the item and key).
    """
    path = Path(path).absolute()
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissingDataError("no such file", path=path, field="ROOT_OR_MANIFEST") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataFormatError(f"cannot read: {e}", path=path, field="ROOT_OR_MANIFEST") from None
    if text.lstrip().startswith(("[", "{")):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as e:
            raise DataFormatError(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}",
                                  path=path) from None  # fmt: skip
        if isinstance(obj, dict):
            if "datasets" not in obj:
                raise DataFormatError("expected a list or an object with 'datasets'", path=path,
                                      field="datasets")  # fmt: skip
            obj = obj["datasets"]
        if not isinstance(obj, list):
            raise DataFormatError("expected a list of datasets", path=path, field="datasets")
        entries = [_manifest_entry(item, i, path) for i, item in enumerate(obj)]
    else:
        entries = []
        for lineno, line in enumerate(text.splitlines(), 1):
            words = line.split("#", 1)[0].split()
            if not words:
                continue
            item: dict[str, Any] = {"path": words[0]}
            if len(words) > 1:
                item["sequences"] = words[1:]
            entries.append(_manifest_entry(item, lineno, path))
    if not entries:
        raise DataFormatError("lists no datasets", path=path, field="datasets")
    return entries


def read_inputs(path: str | Path) -> list[DatasetEntry]:
    """``ROOT_OR_MANIFEST`` -> datasets: a manifest file, one dataset, or a folder of them.

    A folder that is itself a dataset (``data_info.json`` in it or in its
    ``infrastructure-side/``) is one entry; otherwise each of its visible sub-folders is one
    (sorted by name), whether or not it turns out to be readable.

    Raises:
      MissingDataError: no such path, or a folder without sub-folders.
    """
    path = Path(path).expanduser().absolute()
    if not path.exists():
        raise MissingDataError("no such file or directory", path=path, field="ROOT_OR_MANIFEST")
    if path.is_file():
        return read_manifest(path)
    if _is_dataset(path):
        return [DatasetEntry(path)]
    subs = sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not subs:
        raise MissingDataError("no dataset directories in this folder", path=path,
                               field="ROOT_OR_MANIFEST")  # fmt: skip
    return [DatasetEntry(p) for p in subs]


def check_name(name: str, *, where: Path | None = None, field: str = "name") -> str:
    """``name`` if it is a usable output folder name (letters, digits, ``_ . -``)."""
    if not _SAFE.fullmatch(name) or name in _RESERVED or len(name) > MAX_NAME_CHARS:
        raise ConfigError(f"{name!r} is not a usable folder name (letters, digits, '_', '.', "
                          f"'-'; at most {MAX_NAME_CHARS} characters; not "
                          f"{sorted(_RESERVED)})", path=where, field=field)  # fmt: skip
    return name


def task_name(seq: Sequence) -> str:
    """The output folder of a sequence: ``irujax map``'s ``<intersection>_<sequence>``, with
    characters outside letters, digits, ``_ . -`` replaced by ``_``."""
    from irujax.io.names import sequence_dirname

    name = sequence_dirname(seq)  # portable and at most MAX_NAME_CHARS (io.names)
    if not name[0].isalnum() or name in _RESERVED:
        name = safe_component("seq_" + name)
    return name


def plan(entries: list[DatasetEntry], *, tolerance_ms: float = 50.0,
         on_dataset: Callable[[DatasetEntry], None] | None = None,
         ignore_distortion: bool = False, unpaired: str = "keep",
         ) -> tuple[list[SequenceTask], list[dict]]:  # fmt: skip
    """Opens every dataset and makes one task per sequence.

    A dataset whose calibration has a non-zero ``cam_D`` fails (as in ``irujax map``) unless
    ``ignore_distortion``. ``unpaired``: what becomes of images and point clouds that no
    partner paired with (``io.index_dataset``: ``"keep"`` them as one-sensor frames, or
    ``"drop"`` them).

    Returns:
      ``(tasks, failures)``: the tasks in input order; failures are manifest records (status
      ``failed``) of datasets that could not be opened or sequence ids that are not there.

    Raises:
      ConfigError: two sequences would write to the same output folder (give them names in a
        JSON manifest), or a manifest ``name`` on a dataset with several sequences.
    """
    from irujax import io

    tasks: list[SequenceTask] = []
    failures: list[dict] = []
    for entry in entries:
        label = entry.name or entry.path.name
        try:
            seqs = io.open_dataset(entry.path, tolerance_ms=tolerance_ms,
                                   missing_sensor_files="skip", unpaired=unpaired,
                                   distortion="ignore" if ignore_distortion else "error")
            if not seqs:
                raise MissingDataError("no sequences found", path=entry.path,
                                       field="data_info.json")  # fmt: skip
        except IrujaxError as e:
            failures.append(_failed_record(label, entry.path, str(e)))
            if on_dataset is not None:
                on_dataset(entry)
            continue
        if entry.sequences is not None:
            by_id = {s.sequence_id: s for s in seqs}
            chosen = []
            for sid in entry.sequences:
                if sid in by_id:
                    chosen.append(by_id[sid])
                else:
                    failures.append(_failed_record(
                        entry.name or f"{entry.path.name}_{sid}", entry.path,
                        str(MissingDataError(f"no sequence {sid!r}", path=entry.path,
                                             field="sequence")),
                        sequence_id=sid))  # fmt: skip
            seqs = chosen
        if entry.name is not None and len(seqs) > 1:
            raise ConfigError(f"'name' {entry.name!r} given for a dataset with {len(seqs)} "
                              "sequences; pick one with 'sequence'", path=entry.path,
                              field="name")  # fmt: skip
        for s in seqs:
            tasks.append(SequenceTask(entry.name or task_name(s), entry.path, s))
        if on_dataset is not None:
            on_dataset(entry)
    seen: dict[str, SequenceTask] = {}
    for t in tasks:
        if t.name in seen:
            raise ConfigError(
                f"two sequences map into {t.name!r} ({seen[t.name].dataset} and {t.dataset}); "
                "give them distinct names in a JSON manifest", path=t.dataset, field="name")
        seen[t.name] = t
    return tasks, failures

def _failed_record(name: str, dataset: Path, error: str, *, sequence_id: str | None = None) -> dict:
    return {"name": name, "dataset": str(dataset), "sequence_id": sequence_id,
            "intersection": None, "status": "failed", "output": None, "elements": None,
            "seconds": None, "attempts": 0, "error": error}  # fmt: skip
