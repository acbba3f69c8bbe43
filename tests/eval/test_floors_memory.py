"""``python -m eval.floors`` and ``python -m eval.memory`` on small inputs."""

import json
import math

import jax
import pytest

from eval import floors, memory
from irujax import mapping
from irujax.pipeline import PipelineConfig
from irujax.models.checkpoint import default_path

SHIPPED = all((default_path(b) / "meta.json").is_file() for b in ("camera", "bev"))


def test_measured_device_numbers_are_physical():
    bw, fl = floors.measure_bandwidth_gbs(mib=16), floors.measure_gflops(n=256)
    assert 0.1 < bw < 1e5 and 0.1 < fl < 1e7


@pytest.mark.slow  # a whole profile run (18 s of CI) for a benchmark tool
@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints in this checkout")
def test_floors_of_a_profile(tmp_path, capsys):
    prof = {"rows": [{"frames": f, "seconds": {"projection+lookup": 0.01 * f, "ground": 0.1 * f,
                                               "camera_net": 0.2 * f, "bev_net": 0.05,
                                               "vectorization": 0.3, "fused": 1.0}}
                     for f in (1, 4)]}  # fmt: skip
    p = tmp_path / "profile.json"
    p.write_text(json.dumps(prof))
    rc = floors.main([str(p), "--points", "1000", "--bandwidth-gbs", "10", "--gflops", "100",
                      "--out", str(tmp_path / "floors.json")])  # fmt: skip
    assert rc == 0
    out = json.loads((tmp_path / "floors.json").read_text())
    assert out["device_numbers"] == "given"
    rows = {(r["frames"], r["stage"]): r for r in out["rows"]}
    assert ("fused" not in {s for _, s in rows})
    proj = rows[(4, "projection+lookup")]  # 4000 points: 17 B each at 10 GB/s vs 30 flops at 100
    assert proj["floor_s"] == pytest.approx(max(4000 * 17 / 10e9, 4000 * 30 / 100e9))
    assert proj["ratio"] == pytest.approx(0.04 / proj["floor_s"])
    ground = rows[(4, "ground")]  # one scoring pass + 2 refits over 16 B points vs 256 x 6 flops
    assert ground["floor_s"] == pytest.approx(max(3 * 4000 * 16 / 10e9, 256 * 4000 * 6 / 100e9))
    assert ground["bound"] == "compute"
    cam1, cam4 = rows[(1, "camera_net")], rows[(4, "camera_net")]
    assert cam4["floor_s"] == pytest.approx(4 * cam1["floor_s"])  # once per frame
    assert rows[(1, "bev_net")]["floor_s"] == pytest.approx(rows[(4, "bev_net")]["floor_s"])
    assert out["networks"]["camera"]["flops"] > 1e6
    # the shipped BEV network is an ensemble reading its own input channels: costed on them
    bev = mapping.load_network(mapping.DEFAULT_MODEL, "bev")
    g = PipelineConfig().grid
    weights = sum(v.nbytes for v in jax.tree.leaves(bev.state))
    assert out["networks"]["bev"]["flops"] > 1e6
    assert out["networks"]["bev"]["bytes"] == g.nx * g.ny * int(bev.meta["in_channels"]) * 4 + weights
    assert "floor_s" not in rows[(1, "vectorization")]


def test_floors_refuses_a_file_that_is_not_a_profile(tmp_path, capsys):
    p = tmp_path / "x.json"
    p.write_text("[1, 2]")
    assert floors.main([str(p), "--bandwidth-gbs", "1", "--gflops", "1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and str(p) in err


def test_memory_refuses_bad_frame_counts(capsys):
    assert memory.main(["somewhere", "--frames", "10,0"]) == 2
    assert "--frames" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints in this checkout")
def test_memory_cycles_the_records_and_reports_peaks(tmp_path, capsys):
    from tests.test_map_command import write_dataset

    write_dataset(tmp_path / "data", frames=3)
    out = tmp_path / "mem.json"
    assert memory.main([str(tmp_path / "data"), "--frames", "2,7", "--modality", "lidar",
                        "--out", str(out)]) == 0  # fmt: skip
    rows = json.loads(out.read_text())["rows"]
    assert [(r["frames"], r["distinct_frames"], r["frames_read"]) for r in rows] == \
        [(2, 2, 2), (7, 3, 7)]
    for r in rows:
        assert math.isfinite(r["peak_rss_mib"]) and r["peak_rss_mib"] >= r["rss_before_mapping_mib"]
