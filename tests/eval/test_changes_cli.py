"""``python -m eval.changes``: pipeline overrides reach every map; a bad one is a one-line error."""

import pytest

from eval import changes


def test_overrides_reach_the_mapper_config(tmp_path, monkeypatch):
    seen = {}

    def run(args):  # stands in for the evaluation: what would it map with?
        seen["cfg"] = changes.Mapper(tmp_path, args.image_size, args.cfg).cfg
        return {"summary": {"kinds": {}, "unchanged": {}}, "seconds": {}, "skipped_seeds": []}

    monkeypatch.setattr(changes, "run", run)
    out = tmp_path / "changes.json"
    assert changes.main(["--set", "paint.enabled=false", "--set", "camera.min_votes=3",
                         "--out", str(out)]) == 0  # fmt: skip
    assert seen["cfg"].paint.enabled is False and seen["cfg"].camera.min_votes == 3
    assert out.is_file()
    assert changes.Mapper(tmp_path, (64, 36)).cfg.paint.enabled is True


@pytest.mark.parametrize("item", ["paint.no_such_field=1", "camera.min_votes=0", "novalue"])
def test_a_bad_override_is_a_one_line_error_before_any_work(tmp_path, capsys, item):
    out = tmp_path / "changes.json"
    with pytest.raises(SystemExit) as e:
        changes.main(["--scenes", "1", "--set", item, "--out", str(out),
                      "--work", str(tmp_path / "work")])  # fmt: skip
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--set" in err[-1] and "Traceback" not in "\n".join(err)
    assert not out.exists() and not (tmp_path / "work").exists()
