"""Determinism of ``irujax map`` on CPU.

- Across processes: the same inputs, config and seed give byte-identical exports in two
  separate ``python -m irujax map`` processes (fresh JAX and Warp state), the first with an
  empty compilation cache (cold: every program compiled), the second with the cache the first
  left (warm: programs loaded). Only ``summary.json``'s timings may differ (and its
  ``startup``, which says the first was cold and the second found every program).
- Across the ways of running that should not matter: reader threads, the point capacity
  bucket (padding) and the chunk size. The integer statistics (counts, camera votes) and every
  cell class are identical; the float32 sums of the BEV grid (intensity, centroid offsets,
  heights) are summed in another order when the chunking changes, so they agree to float32
  rounding, not bit for bit, and the exported coordinates with them (to 1e-6 m, see
  RELIABILITY.md "Determinism").
"""

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from irujax import atomic, io, mapping, pipeline
from irujax.config import apply_overrides
from tests.reliability.conftest import GRID_FLAGS, map_args, run_cli, snapshot

TIMING_KEYS = ("seconds", "seconds_total", "startup")
EXPORTS = ("map.geojson", "map_maptr.json", "map_v2x.json", "map.osm", "config.json",
           "evaluation.json", "bev.png", "camera.png", "summary.json")


def _without_timings(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


def test_two_processes_cold_and_warm_cache_write_identical_bytes(
    reference_run, long_dataset, tiny_checkpoints, cli_cache, tmp_path
):
    a = reference_run
    b = tmp_path / "out"
    r = run_cli(map_args(long_dataset, b, tiny_checkpoints), cli_cache)
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in a.iterdir())
    assert set(EXPORTS) | {atomic.MARKER} <= set(names)  # and whatever else map writes
    assert sorted(p.name for p in b.iterdir()) == names
    sa, sb = snapshot(a), snapshot(b)
    differ = sorted(k for k in sa if sa[k][1:] != sb[k][1:])
    assert differ in ([], ["summary.json"])  # nothing but the summary, and there only timings:
    ja = json.loads((a / "summary.json").read_text())
    jb = json.loads((b / "summary.json").read_text())
    assert _without_timings(ja) == _without_timings(jb)
    assert ja["frames"]["used"] == 16 and ja["modality"] == "fusion"
    # the first process compiled every program, the second loaded every one from the cache
    cold, warm = ja["startup"]["compilation_cache"], jb["startup"]["compilation_cache"]
    assert cold["state"] == "cold" and cold["misses"] > 0, cold
    assert warm["state"] == "warm" and warm["hits"] == cold["misses"], warm
    # and the timings are the only keys that can hold run-dependent values
    assert set(ja) - set(_without_timings(ja)) == set(TIMING_KEYS)


# -- in one process: reader threads, padding, chunking ---------------------------------------


@pytest.fixture(scope="module")
def sequence_and_nets(long_dataset, tiny_checkpoints):
    (seq,) = io.open_dataset(long_dataset)
    cfg = apply_overrides(pipeline.PipelineConfig(), GRID_FLAGS[1::2])  # as the CLI's --set
    nets = mapping.load_networks(cfg, tiny_checkpoints["camera"], tiny_checkpoints["bev"])
    return seq, cfg, nets


def _run(seq, cfg, nets, out: Path, *, workers: int = 4, **changes):
    import dataclasses

    cfg = dataclasses.replace(cfg, **changes)
    smap = mapping.map_sequence(seq, cfg, nets, workers=workers)
    mapping.write_outputs(out, smap, origin_latlon=(39.79, 116.49), pictures=False)
    return smap


def _same_state_and_labels(a, b, *, exact_floats: bool) -> None:
    sa, sb = jax.device_get(a.result.state), jax.device_get(b.result.state)
    np.testing.assert_array_equal(sa.count, sb.count)
    np.testing.assert_array_equal(sa.votes, sb.votes)
    for name in ("sum_intensity", "sum_dx", "sum_dy", "sum_z"):
        x, y = np.asarray(getattr(sa, name)), np.asarray(getattr(sb, name))
        if exact_floats:
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:  # another summation order: float32 rounding of a sum of up to 16 terms
            np.testing.assert_allclose(x, y, rtol=2e-6, atol=1e-6, err_msg=name)
    la, lb = jax.device_get(a.result.labels), jax.device_get(b.result.labels)
    for name in ("camera", "lidar", "selected", "counts"):
        np.testing.assert_array_equal(getattr(la, name), getattr(lb, name), err_msg=name)
    if exact_floats:
        np.testing.assert_array_equal(a.result.planes, b.result.planes)
    else:  # the chunk's point capacity (its largest cloud, bucketed) sets the refits' sum order
        np.testing.assert_allclose(a.result.planes, b.result.planes, rtol=0, atol=1e-6)


def _same_elements(a, b, *, atol: float) -> None:
    ea_, eb_ = a.vector_map.elements, b.vector_map.elements
    assert len(ea_) > 0
    assert [(e.cls, e.points.shape, e.attributes.get("style")) for e in ea_] == \
        [(e.cls, e.points.shape, e.attributes.get("style")) for e in eb_]
    for ea, eb in zip(ea_, eb_, strict=True):
        np.testing.assert_allclose(ea.points, eb.points, rtol=0, atol=atol)
        assert abs(ea.confidence - eb.confidence) <= 1e-6


@pytest.mark.slow
def test_reader_threads_and_padding_change_no_byte(sequence_and_nets, tmp_path):
    seq, cfg, nets = sequence_and_nets
    ref = _run(seq, cfg, nets, tmp_path / "ref", workers=4, chunk_size=4)
    one = _run(seq, cfg, nets, tmp_path / "one", workers=1, chunk_size=4)
    # a point capacity bucket 4x larger: each frame padded with ~100k more invalid points
    pad = _run(seq, cfg, nets, tmp_path / "pad", workers=4, chunk_size=4,
               point_bucket=4 * cfg.point_bucket)
    _same_state_and_labels(ref, one, exact_floats=True)
    _same_state_and_labels(ref, pad, exact_floats=True)
    # only summary.json (wall-clock timings) may differ; map.osm numbers its ids per file
    # (see test_osm_ids_do_not_depend_on_earlier_exports_of_the_process)
    sr, so = snapshot(tmp_path / "ref"), snapshot(tmp_path / "one")
    assert "map.osm" in sr
    assert sorted(k for k in sr if sr[k] != so[k]) == ["summary.json"]
    assert _without_timings(json.loads((tmp_path / "ref" / "summary.json").read_text())) == \
        _without_timings(json.loads((tmp_path / "one" / "summary.json").read_text()))
    # the padded run differs only in the recorded point_bucket of config.json (and the same
    # config embedded in the map files' metadata)
    _same_elements(ref, pad, atol=0.0)
    for name in ("map_v2x.json", "evaluation.json"):  # these files hold no config
        assert (tmp_path / "ref" / name).read_bytes() == (tmp_path / "pad" / name).read_bytes()


@pytest.mark.slow
def test_chunk_size_changes_only_float32_rounding(sequence_and_nets, tmp_path):
    seq, cfg, nets = sequence_and_nets
    runs = {b: _run(seq, cfg, nets, tmp_path / f"c{b}", chunk_size=b) for b in (1, 5, 16)}
    for b in (1, 5):
        _same_state_and_labels(runs[16], runs[b], exact_floats=False)
        _same_elements(runs[16], runs[b], atol=1e-6)
        for name in ("summary.json",):
            ja = _without_timings(json.loads((tmp_path / "c16" / name).read_text()))
            jb = _without_timings(json.loads((tmp_path / f"c{b}" / name).read_text()))
            assert ja == jb


def test_osm_ids_do_not_depend_on_earlier_exports_of_the_process(tmp_path):
    from irujax.export import write_lanelet2_osm
    from irujax.types import MapElement, VectorMap

    vmap = VectorMap((MapElement(1, [[12.0, 1.75], [45.0, 1.75]], source="fusion"),
                      MapElement(3, [[20.0, -3.0], [24.0, -3.0], [24.0, 3.0], [20.0, 3.0]],
                                 source="fusion")), frame="virtual_lidar")
    a = write_lanelet2_osm(tmp_path / "a.osm", vmap, origin_latlon=(39.79, 116.49))
    b = write_lanelet2_osm(tmp_path / "b.osm", vmap, origin_latlon=(39.79, 116.49))
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("cores,want", [(None, 4), (1, 4), (2, 4), (12, 12), (64, 16)])
def test_default_reader_threads_follow_the_host(monkeypatch, cores, want):
    from irujax.io import reader

    monkeypatch.setattr(reader.os, "cpu_count", lambda: cores)
    assert reader.default_workers() == want
