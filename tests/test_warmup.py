"""The persistent compilation cache's location, compile counting, and ``irujax warmup``.

The fast tests compile nothing of the pipeline: where the cache goes (environment, off,
refused values), which chunk shapes a sequence needs (against its clouds read one by one and
chunked by hand), and the command's refusals. The slow ones run fresh processes with a
temporary cache: ``irujax warmup`` fills it, then ``irujax map`` finds every program there.
"""

import dataclasses
import json
import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import jaxlib
import numpy as np
import pytest

from irujax import io, pipeline, runtime, warmup
from irujax.errors import ConfigError
from irujax.io.reader import frame_slots
from tests.test_map_command import _tiny_checkpoints, write_dataset

KEY = f"jax-{jax.__version__}-jaxlib-{jaxlib.__version__}-cpu"


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    """No cache variable of the user's leaks in; HOME is a temporary folder."""
    monkeypatch.delenv(runtime.CACHE_ENV, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    return monkeypatch


def test_cache_dir_follows_xdg_and_home_per_version(clean_env, tmp_path):
    assert runtime.cache_key("cpu") == KEY
    assert runtime.compilation_cache_dir("cpu") == tmp_path / "home/.cache/irujax/jax-cc" / KEY
    clean_env.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert runtime.compilation_cache_dir("cpu") == tmp_path / "xdg/irujax/jax-cc" / KEY
    assert runtime.compilation_cache_dir("gpu").name.endswith("-gpu")


def test_cache_env_relocates_or_turns_off(clean_env, tmp_path):
    clean_env.setenv(runtime.CACHE_ENV, str(tmp_path / "cc"))
    assert runtime.compilation_cache_dir("cpu") == tmp_path / "cc" / KEY
    for off in ("off", "OFF", "0", "false", "none", "No"):
        clean_env.setenv(runtime.CACHE_ENV, off)
        assert runtime.compilation_cache_dir("cpu") is None
        before = jax.config.jax_compilation_cache_dir
        assert runtime.enable_compilation_cache(platform="cpu") is None
        assert jax.config.jax_compilation_cache_dir == before  # the process's cache untouched
    for bad in ("", "relative/cc"):
        clean_env.setenv(runtime.CACHE_ENV, bad)
        with pytest.raises(ConfigError, match=runtime.CACHE_ENV):
            runtime.compilation_cache_dir("cpu")


def test_a_cache_the_process_configured_is_kept(clean_env, tmp_path):
    configured = jax.config.jax_compilation_cache_dir  # the suite's (tests/conftest.py)
    assert configured and runtime.enable_compilation_cache(platform="cpu") == Path(configured)
    assert jax.config.jax_compilation_cache_dir == configured
    assert not (tmp_path / "home").exists()  # nothing made in the user's cache


def test_uncreatable_cache_dir_leaves_the_cache_off(clean_env, tmp_path, caplog):
    # a CLI run earlier in this process may have left the root logger at ERROR (-q)
    caplog.set_level(logging.WARNING)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    before = jax.config.jax_compilation_cache_dir
    assert runtime.enable_compilation_cache(blocker / "cc") is None
    assert jax.config.jax_compilation_cache_dir == before
    assert "compilation cache off" in caplog.text


def test_compile_counts_state():
    c = runtime.CompileCounts
    assert c(cache_dir=None, misses=3).state == "off"
    assert c(cache_dir="/c").state == "none"
    assert c(cache_dir="/c", misses=2).state == "cold"
    assert c(cache_dir="/c", hits=2).state == "warm"
    assert c(cache_dir="/c", hits=1, misses=1).state == "partly warm"
    assert c(cache_dir="/c", hits=4).describe() == "warm (4 programs from the cache, 0 compiled)"


def test_count_compiles_counts_each_new_program_once(rng):
    shape = (int(rng.integers(1000, 100_000)), 3)  # a shape no other test compiles

    @jax.jit
    def f(x):
        return x * 2.0 + 1.0

    x = np.zeros(shape, np.float32)
    with runtime.count_compiles() as first:
        f(x).block_until_ready()
    with runtime.count_compiles() as again:
        f(x).block_until_ready()  # this process's own jit cache: nothing compiles
    assert first.hits + first.misses == 1  # a hit when an earlier run of the suite cached it
    assert first.cache_dir == jax.config.jax_compilation_cache_dir
    assert (again.hits, again.misses) == (0, 0) and again.state == "none"


def test_slot_counts_and_capacity_match_the_reader():
    for chunk in (1, 3, 8, 10, 16):
        assert warmup.slot_counts(chunk) == sorted({frame_slots(f, chunk)
                                                    for f in range(1, chunk + 1)})
    assert warmup.slot_counts(10) == [1, 2, 4, 8, 10]
    assert [warmup.capacity(n, 4096) for n in (0, 1, 4096, 4097, 77606)] == [
        4096, 4096, 4096, 8192, 77824]
    cfg = pipeline.PipelineConfig(chunk_size=4, point_bucket=1000)
    assert warmup.shapes_for_points([2500, 2999, 100], cfg) == [
        warmup.ChunkShape(b, n) for n in (1000, 3000) for b in (1, 2, 4)]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("spd"), frames=3)


def test_shapes_for_records_are_the_chunks_map_runs(dataset):
    (seq,) = io.open_dataset(dataset)
    counts = [len(io.read_pcd(r.pointcloud_path)) for r in seq.records]
    cfg = pipeline.PipelineConfig(chunk_size=2, point_bucket=500)
    groups = [counts[:2], counts[2:]]  # chunks of 2 frames, in time order
    want = sorted({warmup.ChunkShape(frame_slots(len(g), 2), -(-max(g) // 500) * 500)
                   for g in groups})  # fmt: skip
    assert warmup.shapes_for_records(seq.records, cfg, workers=1) == want
    # a frame without its point cloud is not chunked, as irujax map reads it
    first = dataclasses.replace(seq.records[0], pointcloud_path=None)
    got = warmup.shapes_for_records([first, *seq.records[1:]], cfg, workers=1)
    assert got == [warmup.ChunkShape(2, -(-max(counts[1:]) // 500) * 500)]


def test_zero_chunk_has_the_reader_dtypes():
    c = warmup.zero_chunk(warmup.ChunkShape(2, 8), (5, 3))
    assert c.points.shape == (2, 8, 3) and c.points.dtype == np.float32
    assert c.valid.dtype == bool and not c.valid.any() and not c.has_image.any()
    assert c.images.shape == (2, 3, 5, 3) and c.images.dtype == np.uint8
    assert warmup.zero_chunk(warmup.ChunkShape(1, 8), None).images.shape == (1, 1, 1, 3)


@pytest.mark.parametrize("flags, field", [
    (["--modality", "fusion,radar"], "--modality"),
    (["--labelled-capacities", "4096,5000"], "--labelled-capacities"),
    (["--points", "0"], "--points"),
])  # fmt: skip
def test_warmup_refuses_bad_flags_in_one_line(flags, field, capsys):
    from irujax.cli import main

    assert main(["warmup", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("irujax: error: ") and field in err and "\n" not in err


def test_relative_cache_env_is_refused_before_anything_compiles(clean_env, capsys):
    from irujax.cli import main

    clean_env.setenv(runtime.CACHE_ENV, "cache-here")
    assert main(["warmup", "--modality", "lidar"]) == 2
    err = capsys.readouterr().err
    assert runtime.CACHE_ENV in err and err.count("\n") == 1


# --------------------------------------------------------------------------------------------
# fresh processes with a temporary cache
# --------------------------------------------------------------------------------------------

TINY = ["--set", "grid.nx=400", "--set", "grid.ny=160", "--set", "grid.y_min=-8.0",
        "--set", "chunk_size=2"]  # fmt: skip


def _cli(args: list[str], cache: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env[runtime.CACHE_ENV] = str(cache)
    env["XDG_CACHE_HOME"] = str(cache.parent / "xdg")  # Warp's and matplotlib's caches
    r = subprocess.run([sys.executable, "-m", "irujax", *args], env=env, capture_output=True,
                       text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return r


@pytest.mark.slow
def test_warmup_fills_a_cache_that_a_second_process_maps_from(dataset, tmp_path):
    ck = _tiny_checkpoints(tmp_path / "ck")
    nets = ["--camera-model", str(ck["camera"]), "--bev-model", str(ck["bev"])]
    cache = tmp_path / "cc"
    r = _cli(["warmup", str(dataset), "--modality", "fusion,lidar", *nets, *TINY,
              "--labelled-capacities", "4096,8192"], cache)  # fmt: skip
    # an empty cache: every program compiled, except those both modalities share
    compiled = re.search(r"compilation cache (cold|partly warm) \((\d+) programs from the "
                         r"cache, (\d+) compiled\)", r.stdout)  # fmt: skip
    assert compiled and int(compiled[3]) > int(compiled[2]), r.stdout
    (folder,) = cache.iterdir()
    assert folder.name == KEY
    names = {p.name.split("-")[0] for p in folder.iterdir()}
    assert {"jit_chunk_update", "jit_finish", "jit_denoise_and_cluster"} <= names
    # 3 frames in chunks of 2: a 2-slot and a 1-slot chunk, per modality
    assert sum(p.name.startswith("jit_chunk_update") and p.name.endswith("-cache")
               for p in folder.iterdir()) == 4  # fmt: skip
    for modality in ("fusion", "lidar"):
        out = tmp_path / f"map-{modality}"
        _cli(["map", str(dataset), "--out", str(out), "--modality", modality, *nets, *TINY,
              "--no-pictures", "--no-view", "-q"], cache)  # fmt: skip
        startup = json.loads((out / "summary.json").read_text())["startup"]
        cc = startup["compilation_cache"]
        assert cc["state"] == "warm" and cc["misses"] == 0 and cc["hits"] > 3, cc
        assert cc["dir"] == str(folder)
        assert 0 < startup["seconds_to_first_frame"] < 600
