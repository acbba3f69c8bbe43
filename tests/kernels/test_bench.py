"""``python -m eval.bench kernels`` runs end to end with tiny options and writes its JSON."""

import json

from eval import bench


def test_kernels_bench_tiny(tmp_path, capsys):
    out = tmp_path / "bench.json"
    argv = ["kernels", "--frames", "1", "--points", "2000", "--repeats", "1", "--out", str(out)]
    rc = bench.main(argv)
    assert rc == 0
    data = json.loads(out.read_text())
    rows = data["rows"]
    stages = {r["stage"] for r in rows}
    assert stages == set(bench.STAGES)
    assert {r["frames"] for r in rows} == {1}
    for r in rows:
        assert r["reference_s"] is not None and r["reference_s"] > 0
        if r["steady_s"] is not None:  # None only for the O(N^2) jnp k-NN skipped on CPU
            assert 0 < r["steady_s"] and 0 < r["first_s"]
        assert r["points"] > 0
    assert "steady" in capsys.readouterr().out
