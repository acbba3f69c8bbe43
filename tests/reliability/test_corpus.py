"""Every corpus case through ``irujax info`` and through the reader of its kind of file.

- ``error`` cases: exit status 2, exactly one line on stderr, ``irujax: error: <file>:
  <field>: ...`` naming the damaged file and field, no traceback, nothing on stdout; the
  reader raises an ``IrujaxError`` whose text starts the same way.
- ``repaired`` cases: exit status 0, nothing on stderr, and the report (``--json``) holds the
  repair note; the reader returns and its warnings hold the same note.
- ``ok`` cases: exit status 0, nothing on stderr; the reader returns.
- In every case, nothing under the test's directory is created, changed or removed.
"""

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from irujax.cli import main
from irujax.errors import IrujaxError, one_line
from irujax.io import index_dataset, read_calibration, read_image, read_pcd, read_v2x_map
from irujax.io.calib import read_extrinsic
from tests.reliability.corpus import (
    CASES,
    INTRINSIC,
    TO_CAMERA,
    TO_WORLD,
    Case,
    base_dataset,
    build_case,
)


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    return base_dataset(tmp_path_factory.mktemp("template") / "V2X-Seq-SPD")


def snapshot(top: Path) -> dict[str, tuple]:
    """Every entry under ``top``: links by target, files by size + SHA-256, dirs by name."""
    out: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(top):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(top))
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                out[rel] = ("dir",)
            else:
                data = p.read_bytes()
                out[rel] = ("file", len(data), hashlib.sha256(data).hexdigest())
    return out


def reader_warnings(case: Case, root: Path) -> list[str]:
    """Runs the reader of ``case.reader`` on the damaged dataset; returns its warnings."""
    target = root / case.target
    if case.reader == "pcd":
        pc = read_pcd(target)
        assert pc.points.dtype == np.float32 and np.all(np.isfinite(pc.points))
        assert np.all(np.abs(pc.points) <= 1000.0)
        assert np.all((pc.intensity >= 0) & (pc.intensity <= 1))
        return list(pc.warnings)
    if case.reader == "calibration":
        notes: list[str] = []
        read_calibration(root / INTRINSIC, root / TO_CAMERA, root / TO_WORLD, image_size=(64, 48),
                         notes=notes)
        return notes
    if case.reader == "image":
        notes = []
        image = read_image(target, expected_size=(64, 48), notes=notes)
        assert image.shape == (48, 64, 3) and image.dtype == np.uint8
        return notes
    if case.reader == "map":
        T = read_extrinsic(root / TO_WORLD).T
        world = read_v2x_map(target)
        local = read_v2x_map(target, T_world_lidar=T)
        assert len(local.elements) == len(world.elements)
        assert all(np.all(np.isfinite(e.points)) for e in local.elements)
        return list(world.meta["warnings"])
    if case.reader == "dataset":
        idx = index_dataset(root)
        return list(idx.warnings) + [w for s in idx.sequences for w in s.warnings]
    raise AssertionError(case.reader)


def report_warnings(report: dict) -> list[str]:
    out = list(report["warnings"])
    for s in report["sequences"]:
        out += s["warnings"]
        if s["map"] is not None:
            out += s["map"]["warnings"]
    return out


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_cli_info(case, template, tmp_path, capsys):
    root = build_case(case, template, tmp_path / "V2X-Seq-SPD")
    before = snapshot(tmp_path)
    rc = main(["info", str(root), "--all", "--json"])
    out, err = capsys.readouterr()
    assert snapshot(tmp_path) == before, "the command created, changed or removed files"
    assert "Traceback" not in err
    if case.kind == "error":
        assert rc == 2, (rc, err)
        assert out == ""
        lines = err.splitlines()
        assert len(lines) == 1 and err.endswith("\n"), err
        prefix = f"irujax: error: {root}/{case.target}: {case.field}: "
        assert lines[0].startswith(prefix), (lines[0], prefix)
        assert case.says in lines[0], (case.says, lines[0])
        return
    assert rc == 0, err
    assert err == ""
    report = json.loads(out)
    assert report["num_frames"] >= 2
    if case.kind == "repaired":
        notes = report_warnings(report)
        assert any(case.field in n for n in notes), notes


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_reader(case, template, tmp_path):
    root = build_case(case, template, tmp_path / "V2X-Seq-SPD")
    before = snapshot(tmp_path)
    if case.kind == "error":
        with pytest.raises(IrujaxError) as e:
            reader_warnings(case, root)
        text = str(e.value)
        assert text.startswith(f"{root}/{case.target}: {case.field}: "), text
        assert case.says in text, (case.says, text)
        assert one_line(e.value.field) == case.field
        assert len(text.splitlines()) == 1 and "\n" not in text
    else:
        notes = reader_warnings(case, root)
        if case.kind == "repaired":
            assert any(case.field in n for n in notes), notes
        elif case.reader in ("pcd", "image", "map"):  # the base calibration has its own notes
            assert not notes, notes
    assert snapshot(tmp_path) == before


def test_corpus_covers_every_class():
    """At least 30 cases, each reader and each outcome represented."""
    assert len(CASES) >= 30
    kinds = {(c.reader, c.kind) for c in CASES}
    for reader in ("pcd", "calibration", "image", "dataset", "map"):
        assert (reader, "error") in kinds, reader
    for reader in ("pcd", "calibration", "image", "dataset", "map"):
        assert (reader, "repaired") in kinds or (reader, "ok") in kinds, reader
