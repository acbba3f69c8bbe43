"""``irujax profile``: per-stage medians, the NumPy reference, files written."""

import json

import pytest

from irujax import io, mapping, pipeline, profiling
from tests import pipeline_scene as scene
from tests.test_map_command import _tiny_checkpoints, write_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("spd"), frames=3)


def test_profile_rows_have_every_stage(dataset):
    (seq,) = io.open_dataset(dataset)
    cfg = pipeline.PipelineConfig(grid=scene.GRID, chunk_size=2, point_bucket=4096)
    nets = mapping.Networks(*scene.networks(seq.records[0].calibration))
    rows = profiling.profile_sequence(seq, cfg, nets, [1, 3], repeats=1, workers=2)
    assert [r.frames for r in rows] == [1, 3]
    for r in rows:
        for k in profiling.STAGES:
            assert r.seconds[k] >= 0.0, k
        assert r.seconds["from_files"] == pytest.approx(r.seconds["read"] + r.seconds["fused"])
        assert r.seconds["streamed"] > 0.0
        assert r.reference_geometric > 0 and r.miou is not None
        assert r.compile_cache["state"] in ("cold", "warm", "partly warm", "none")
        assert r.compile_cache["dir"] is not None
    # the analytic scene with its exact networks maps well from a single frame
    assert rows[-1].per_class_iou["lane_divider"] > 0.8
    table = profiling.format_table(rows)
    assert table.count("\n|") >= 3 and "Paper Table 4" in table and "| cache |" in table


def test_profile_cli_writes_json_table_and_plot(dataset, tmp_path):
    from irujax.cli import main

    ck = _tiny_checkpoints(tmp_path)
    out = tmp_path / "prof"
    assert main(["profile", str(dataset), "--out", str(out), "--frames", "1,2", "--repeats", "1",
                 "--no-reference",
                 "--camera-model", str(ck["camera"]), "--bev-model", str(ck["bev"]),
                 "--set", "grid.nx=400", "--set", "grid.ny=160", "--set", "grid.y_min=-8.0",
                 "-q"]) == 0  # fmt: skip
    data = json.loads((out / "profile.json").read_text())
    assert [r["frames"] for r in data["rows"]] == [1, 2]
    assert data["paper_table4"]["seconds"][-1] == 33.459
    assert (out / "profile.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["profile", str(dataset), "--out", str(out), "--frames", "0"]) == 2


def test_profile_refuses_an_out_inside_the_dataset(dataset):
    from irujax.cli import main

    before = sorted(p.relative_to(dataset) for p in dataset.rglob("*"))
    assert main(["profile", str(dataset), "--out", str(dataset / "maps"), "--force", "-q"]) == 2
    assert sorted(p.relative_to(dataset) for p in dataset.rglob("*")) == before
