"""``irujax simulate``: listing, argument errors (one line, exit 2, nothing written), a run."""

import json

import pytest

from irujax.cli import main


def test_list(capsys):
    assert main(["simulate", "--list"]) == 0
    out = capsys.readouterr().out
    assert "cross-wide-4lane" in out and "t-junction-4lane" in out and "training scenes use seeds" in out
    assert len([ln for ln in out.splitlines() if ln.startswith(("cross", "t-"))]) == 7


@pytest.mark.parametrize("argv, field", [
    (["--seed", "1"], "--out"),
    (["--out", "OUT"], "--scene"),
    (["--out", "OUT", "--scene", "nowhere"], "--scene"),
    (["--out", "OUT", "--seed", "1", "--image-size", "12x"], "--image-size"),
    (["--out", "OUT", "--seed", "1", "--image-size", "8x8"], "--image-size"),
    (["--out", "OUT", "--seed", "1", "--frames", "0"], "--frames"),
    (["--out", "OUT", "--seed", "-3"], "--seed"),
    (["--out", "OUT", "--seed", "1", "--busy", "2"], "--busy"),
    (["--out", "OUT", "--scene", "cross-wide-4lane", "--randomize"], "--randomize"),
])
def test_bad_arguments(tmp_path, capsys, argv, field):
    argv = [str(tmp_path / "o") if a == "OUT" else a for a in argv]
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("irujax: error:") and field in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # a full 300-line LiDAR and fresh compiles: ~35 s on 2 cores
def test_run_and_refuse_to_overwrite(tmp_path, capsys):
    out = tmp_path / "ds"
    argv = ["simulate", "--out", str(out), "--seed", "11", "--frames", "2", "--image-size", "96x54", "--busy", "0.3"]
    assert main(argv) == 0
    side = out / "infrastructure-side"
    assert len(list((side / "image").glob("*.jpg"))) == 2
    assert len(list((side / "label" / "camera_seg").glob("*.png"))) == 2
    info = json.loads((side / "data_info.json").read_text())
    assert [e["frame_id"] for e in info] == ["000000", "000001"]
    assert (out / "ground_truth" / "scene.json").exists() and list((out / "maps").glob("*.json"))
    capsys.readouterr()
    before = sorted(p.name for p in out.rglob("*"))
    assert main(argv) == 2  # exists, no --force
    assert "--force" in capsys.readouterr().err
    assert sorted(p.name for p in out.rglob("*")) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left
