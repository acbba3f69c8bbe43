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
