"""``python -m eval.benchmark``: the report's tables, and (slow) a run on a hand-written dataset."""

import json

import pytest

from eval import benchmark
from irujax.models.checkpoint import default_path

SHIPPED = all((default_path(b) / "meta.json").is_file() for b in ("camera", "bev"))
C = benchmark.CLASSES


def _row(v):
    return {"mIoU": v, "mAP": v, "IoU": {c: v for c in C}, "AP": {c: None for c in C},
            "CD_pred": {c: 0.25 for c in C}}  # fmt: skip


def _res():
    return {
        "command": "python -m eval.benchmark --quick", "device": "cpu: test",
        "sequences": ["a/0000"], "frames_simulated": 20, "image_size": [960, 540],
        "networks": {"default": ("pidnet", "pidnet")}, "table1_frames": 20,
        "table1": {m: _row(v) for m, v in (("camera", 0.5), ("lidar", 0.4), ("fusion", 0.625))},
        "table2": {"fusion/pidnet (shipped)": _row(0.625), "fusion/unet": _row(0.125)},
        "table4": [{"frames": 1, "mIoU": 0.3, "seconds": 0.5, "IoU": {}},
                   {"frames": 7, "mIoU": 0.4, "seconds": 1.5, "IoU": {}}],
        "table5": {"density_1": {"15-25": 40.0}, "density_n": {"15-25": 41.5},
                   "miou": {"15-25": 0.875, "55-65": None}},
        "ablations": {"x": _row(0.5)}, "seconds_total": 12.0,
    }  # fmt: skip


def test_markdown_puts_the_papers_numbers_beside_ours():
    md = benchmark.markdown(_res())
    lines = md.splitlines()
    fusion = next(l for l in lines if l.startswith("| fusion | 0.625 |"))
    assert "| 0.592 |" in fusion  # paper Table 1 fusion
    shipped = next(l for l in lines if l.startswith("| fusion | pidnet (shipped) |"))
    assert shipped.endswith("| 0.368 / 0.389 / 0.356 |")  # paper Table 2 PIDNet multimodal row
    unet = next(l for l in lines if l.startswith("| fusion | unet |"))
    assert unet.endswith("| 0.386 / 0.325 / 0.102 |")
    assert any(l.startswith("| 1 | 0.300 | 0.50 | 0.268 | 0.321 |") for l in lines)
    assert any(l.startswith("| 7 | 0.400 | 1.50 | - | - |") for l in lines)  # no paper row
    band = next(l for l in lines if l.startswith("| 15-25 |"))
    assert band == "| 15-25 | 40.0 | 41.5 | 54 | 0.875 | 0.891 |"
    assert next(l for l in lines if l.startswith("| 55-65 |")).split(" | ")[4] == "-"
    assert "nan" not in md.lower()


def test_table2_names_each_modality_by_the_network_it_ran():
    names = benchmark.shipped_names("pidnet", "unet")
    assert names == {"camera": "pidnet", "lidar": "unet", "fusion": "pidnet + unet"}
    assert benchmark.shipped_names("unet", "unet")["fusion"] == "unet"
    res = _res()
    res["table2"] = {f"{m}/{n} (shipped)": _row(0.5) for m, n in names.items()}
    lines = benchmark.markdown(res).splitlines()
    lidar = next(l for l in lines if l.startswith("| lidar | unet (shipped) |"))
    assert lidar.endswith("| 0.206 / 0.103 / 0.265 |")  # the paper's U-Net LiDAR row
    camera = next(l for l in lines if l.startswith("| camera | pidnet (shipped) |"))
    assert camera.endswith("| 0.348 / 0.324 / 0.532 |")  # the paper's PIDNet camera row
    mixed = next(l for l in lines if l.startswith("| fusion | pidnet + unet (shipped) |"))
    assert mixed.endswith("| - |")  # no paper row pairs two architectures


def test_plots_write_a_png(tmp_path):
    benchmark.plots(_res(), tmp_path)
    assert (tmp_path / "benchmark.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints in this checkout")
def test_benchmark_on_a_dataset_irujax_did_not_simulate(tmp_path, capsys):
    from tests.test_map_command import write_dataset

    write_dataset(tmp_path / "data" / "handmade", frames=2)
    out = tmp_path / "bench"
    assert benchmark.main(["--data", str(tmp_path / "data"), "--no-simulate", "--out", str(out)]) == 0
    res = json.loads((out / "benchmark.json").read_text())
    assert res["frames_simulated"] == 2 and len(res["sequences"]) == 1
    assert set(res["table1"]) == {"camera", "lidar", "fusion"}
    assert [r["frames"] for r in res["table4"]] == [1]
    for m, r in res["table1"].items():
        assert r["mIoU"] is None or 0.0 <= r["mIoU"] <= 1.0, m
    assert (out / "benchmark.md").read_text().startswith("# irujax benchmark")
    assert (out / "benchmark.png").is_file()


def test_bad_image_size_is_a_one_line_error(tmp_path, capsys):
    out = tmp_path / "bench"
    assert benchmark.main(["--image-size", "960by540", "--data", str(tmp_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--image-size" in err
    assert not out.exists()


# -- the independent suite --------------------------------------------------------------------


def _one_line_error(capsys, rc, *needles):
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)


def _independent_root(tmp_path, frames=3):
    """A root as tests/data/independent/README.md describes it: one hand-written scene whose
    second image and second scan do not pair (60 ms), a scene without a map, other files."""
    from tests.test_map_unpaired import _retime
    from tests.test_map_command import write_dataset

    root = tmp_path / "independent"
    _retime(write_dataset(root / "handmade", frames=frames), (12, 60, 12)[:frames])
    nomap = write_dataset(root / "nomap", frames=1)
    (nomap / "maps" / "handmade01.json").unlink()
    (root / "notes").mkdir()
    (root / "notes" / "x.txt").write_text("not a scene\n")
    (root / "README.md").write_text("scenes\n")
    return root


def test_the_default_root_is_the_checkouts_tests_data_independent():
    from tests.conftest import DATA_DIR

    assert benchmark.DEFAULT_INDEPENDENT_ROOT == DATA_DIR / "independent"
    readme = (benchmark.DEFAULT_INDEPENDENT_ROOT / "README.md").read_text()
    assert "written by a program other" in readme and "never train" in readme


def test_independent_root_without_a_scene_is_one_line(tmp_path, capsys):
    root = tmp_path / "empty"
    (root / "notes").mkdir(parents=True)
    (root / "README.md").write_text("nothing yet\n")
    out = tmp_path / "out"
    rc = benchmark.main(["--suite", "independent", "--root", str(root), "--out", str(out)])
    _one_line_error(capsys, rc, str(root), "--root", "no SPD sequence with a V2X-Seq map")
    rc = benchmark.main(["--suite", "independent", "--root", str(tmp_path / "nowhere"),
                         "--out", str(out)])  # fmt: skip
    _one_line_error(capsys, rc, "--root", "not a directory")
    assert not out.exists()


@pytest.mark.parametrize("args,flag", [
    (["--suite", "independent", "--quick"], "--quick"),
    (["--suite", "independent", "--data", "x"], "--data"),
    (["--suite", "independent", "--frames", "5"], "--frames"),
    (["--root", "x"], "--root"),
])
def test_flags_of_the_other_suite_are_one_line(tmp_path, capsys, args, flag):
    out = tmp_path / "out"
    _one_line_error(capsys, benchmark.main([*args, "--out", str(out)]), flag)
    assert not out.exists()


def test_independent_sequences_take_scenes_with_maps_and_pass_other_folders(tmp_path):
    from irujax.errors import DataFormatError

    root = _independent_root(tmp_path)
    seqs = benchmark.independent_sequences(root)
    assert [(s.intersection, s.sequence_id, len(s)) for s in seqs] == [("handmade01", "0042", 4)]
    (only,) = benchmark.pairs_only_sequences(seqs)
    assert len(only) == 2 and only.sequence_id == "0042"
    (root / "broken" / "infrastructure-side").mkdir(parents=True)
    (root / "broken" / "infrastructure-side" / "data_info.json").write_text("{")
    with pytest.raises(DataFormatError):  # a scene that cannot be read is an error
        benchmark.independent_sequences(root)


def test_independent_tables_on_a_tiny_scene(tmp_path):
    """Tables 1, 2, 4, 5 and the ablations of the suite, with the fixed-weight networks of the
    pipeline tests on the small grid: what each modality used, and runs that must agree."""
    from irujax import mapping, pipeline
    from tests import pipeline_scene as scene

    seqs = benchmark.independent_sequences(_independent_root(tmp_path))
    nets = {"default": mapping.Networks(*scene.networks(scene.calibration()))}
    base = pipeline.PipelineConfig(grid=scene.GRID, chunk_size=2, point_bucket=4096)
    assert benchmark._has_unpaired(seqs)
    res = benchmark.tables(benchmark.Runner(seqs, nets), nets, [], table1_frames=None,
                           table4_frames=[1, None], base=base,
                           pairs_only=benchmark.Runner(benchmark.pairs_only_sequences(seqs), nets))
    t1 = res["table1"]
    frames = {m: t1[m]["frames"] for m in t1}
    keys = ("used", "pointclouds_used", "images_on_lidar_ground", "images_by_ipm",
            "unpaired_pointclouds_used", "unpaired_images_used")
    assert tuple(frames["lidar"][k] for k in keys) == (3, 3, 0, 0, 1, 0)
    assert tuple(frames["camera"][k] for k in keys) == (3, 2, 2, 1, 0, 1)
    assert tuple(frames["fusion"][k] for k in keys) == (4, 3, 2, 1, 1, 1)
    for m, r in t1.items():
        assert r["mIoU"] is not None and 0.0 <= r["mIoU"] <= 1.0, m
    assert t1["lidar"]["mIoU"] > 0.3  # the fixed networks see the scene's paint
    # Table 4's "all" row is Table 1's fusion run; its 1-frame row maps one frame
    one, every = res["table4"]
    assert (one["frames"], every["frames"], every["label"]) == (1, 4, "all (4)")
    assert one["frames_used"]["used"] == 1 and every["mIoU"] == t1["fusion"]["mIoU"]
    assert set(res["table5"]["density_n"]) == {"15-25", "25-35", "35-45", "45-55", "55-65"}
    ab = res["ablations"]
    assert ab["fusion (default: LiDAR-gated union of points)"] == t1["fusion"]
    assert ab["lidar, pairs only (unpaired frames dropped, as before)"]["frames"]["used"] == 2
    assert ab["fusion, pairs only (unpaired frames dropped, as before)"]["frames"]["used"] == 2
    assert list(res["table2"]) == ["camera/default (shipped)", "lidar/default (shipped)",
                                   "fusion/default (shipped)"]
    md = benchmark.markdown({**_res(), **res, "suite": "independent", "root": "R",
                             "sequences": ["handmade01/0042"], "frames_per_sequence": [4],
                             "table1_frames": "all"})  # fmt: skip
    lines = md.splitlines()
    assert lines[0] == "# irujax benchmark: independent suite"
    assert "Sequences: handmade01/0042 (4 frames)" in md and "(all frames)" in md
    assert any(l.startswith("| all (4) |") for l in lines)
    lidar = next(l for l in lines if l.startswith("| lidar |"))
    assert lidar.endswith("| 3 (3 / 0 / 0; unpaired 1 / 0) |")


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints in this checkout")
def test_independent_suite_end_to_end(tmp_path, capsys):
    root = _independent_root(tmp_path, frames=2)
    out = tmp_path / "bench"
    assert benchmark.main(["--suite", "independent", "--root", str(root), "--out", str(out)]) == 0
    res = json.loads((out / "benchmark.json").read_text())
    assert res["suite"] == "independent" and res["sequences"] == ["handmade01/0042"]
    assert [r["frames"] for r in res["table4"]] == [1, 3]
    assert (out / "benchmark.md").read_text().startswith("# irujax benchmark: independent suite")
    assert (out / "benchmark.png").is_file()


def test_given_networks_are_named_as_given_and_a_missing_one_is_one_line(tmp_path, capsys):
    res = _res()
    res["table2"] = {"fusion/pidnet (given)": _row(0.5)}
    res["models"] = {"camera": "default", "bev": "runs/bev/model"}
    md = benchmark.markdown(res)
    assert "Default pair replaced: camera default, BEV runs/bev/model" in md
    given = next(l for l in md.splitlines() if l.startswith("| fusion | pidnet (given) |"))
    assert given.endswith("| 0.368 / 0.389 / 0.356 |")  # still beside the paper's row
    root = _independent_root(tmp_path)
    out = tmp_path / "out"
    rc = benchmark.main(["--suite", "independent", "--root", str(root), "--out", str(out),
                         "--bev-model", str(tmp_path / "nowhere")])  # fmt: skip
    _one_line_error(capsys, rc, str(tmp_path / "nowhere"), "no such checkpoint directory")
    assert not out.exists()
