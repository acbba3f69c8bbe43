"""``irujax demo``: refusals without simulating anything, and (slow) the whole run on a tiny scene."""

import json

import pytest

from irujax import io
from irujax.cli import main
from irujax.models.checkpoint import default_path

SHIPPED = all((default_path(b) / "meta.json").is_file() for b in ("camera", "bev"))


def test_existing_output_is_refused_and_kept(tmp_path, capsys):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    rc = main(["demo", "--out", str(out), "--frames", "1"])
    err = capsys.readouterr().err
    assert rc != 0
    assert len(err.strip().splitlines()) == 1 and str(out) in err and "--force" in err
    assert (out / "mine.txt").read_text() == "keep me"
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]


@pytest.mark.parametrize("argv, field", [
    (["--scene", "no-such-scene"], "--scene"),
    (["--frames", "0"], "--frames"),
    (["--origin", "91,0"], "origin"),
])  # fmt: skip
def test_bad_arguments_give_one_line_errors(tmp_path, capsys, argv, field):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and field in err
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints in this checkout")
def test_demo_maps_and_evaluates_a_small_scene(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--frames", "3", "--image-size", "640x360", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    summ = json.loads((out / "map" / "summary.json").read_text())
    assert summ["frames"]["used"] == 3
    ev = json.loads((out / "map" / "evaluation.json").read_text())
    assert set(ev["per_class"]) == {"lane_divider", "stop_line", "ped_crossing"}
    for name in ("map.geojson", "map_maptr.json", "map_v2x.json", "map.osm", "bev.png",
                 "camera.png", "config.json"):  # fmt: skip
        assert (out / "map" / name).stat().st_size > 0, name
    (seq,) = io.open_dataset(out / "data")  # the simulated sequence is a readable SPD dataset
    assert len(seq) == 3 and seq.map_path is not None
