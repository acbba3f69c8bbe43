"""Serialized programs (irujax.programs): the same results as jax.jit, loaded without tracing,
keyed by what they depend on, and a plain jit wherever exporting cannot work."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irujax import programs


class Pair(NamedTuple):
    a: jax.Array
    b: jax.Array


TRACES = {"n": 0}


def _affine(p: Pair, w: dict, *, scale: float) -> tuple[Pair, jax.Array]:
    TRACES["n"] += 1  # runs once per trace, never when a serialized program runs
    y = jnp.tanh(p.a @ w["m"] + w["c"][None, :]) * scale
    return Pair(y, p.b + jnp.sum(y, axis=1)), jnp.max(y)


def _reference(p: Pair, w: dict, scale: float):
    a, b = np.asarray(p.a, np.float64), np.asarray(p.b, np.float64)
    y = np.tanh(a @ np.asarray(w["m"], np.float64) + np.asarray(w["c"], np.float64)) * scale
    return y, b + y.sum(axis=1), y.max()


def _inputs(seed: int, n: int = 7):
    rng = np.random.default_rng(seed)
    p = Pair(jnp.asarray(rng.normal(size=(n, 5)), jnp.float32),
             jnp.asarray(rng.normal(size=n), jnp.float32))
    w = {"m": jnp.asarray(rng.normal(size=(5, 3)), jnp.float32),
         "c": jnp.asarray(rng.normal(size=3), jnp.float32)}
    return p, w


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "exported"
    monkeypatch.setattr(programs, "exported_dir", lambda: folder)
    return folder


def _check(out, p, w, scale):
    y, b, m = _reference(p, w, scale)
    (q, mx) = out
    assert isinstance(q, Pair)
    np.testing.assert_allclose(np.asarray(q.a), y, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(q.b), b, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(float(mx), m, rtol=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_serialized_program_matches_jit_and_reference_and_loads_without_tracing(cache, seed):
    p, w = _inputs(seed)
    prog = programs.Program("affine", _affine, ("scale",))
    out = prog(p, w, scale=1.5)
    assert prog.exported == 1 and prog.fallbacks == 0
    _check(out, p, w, 1.5)
    jitted = jax.jit(_affine, static_argnames=("scale",))(p, w, scale=1.5)
    for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert len(list(cache.glob("affine-*.bin"))) == 1

    # a new process's Program: read from disk, the Python function never runs
    fresh = programs.Program("affine", _affine, ("scale",))
    before = TRACES["n"]
    again = fresh(p, w, scale=1.5)
    assert TRACES["n"] == before and fresh.loaded == 1 and fresh.exported == 0
    for x, y in zip(jax.tree.leaves(again), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # other inputs of the same shapes reuse the program
    p2, w2 = _inputs(seed + 100)
    _check(fresh(p2, w2, scale=1.5), p2, w2, 1.5)
    assert fresh.loaded == 1 and TRACES["n"] == before


def test_static_arguments_and_shapes_make_their_own_entries(cache):
    prog = programs.Program("affine", _affine, ("scale",))
    p, w = _inputs(3)
    _check(prog(p, w, scale=1.0), p, w, 1.0)
    _check(prog(p, w, scale=2.0), p, w, 2.0)
    q, _ = _inputs(4, n=11)
    _check(prog(q, w, scale=1.0), q, w, 1.0)
    assert prog.exported == 3 and len(list(cache.glob("affine-*.bin"))) == 3
    # the same specialisation again: from the process's memo, nothing new
    _check(prog(p, w, scale=2.0), p, w, 2.0)
    assert prog.exported == 3 and prog.loaded == 0


def test_a_corrupt_entry_is_exported_again(cache):
    p, w = _inputs(5)
    programs.Program("affine", _affine, ("scale",))(p, w, scale=1.0)
    (entry,) = cache.glob("affine-*.bin")
    entry.write_bytes(b"truncated")
    prog = programs.Program("affine", _affine, ("scale",))
    _check(prog(p, w, scale=1.0), p, w, 1.0)
    assert prog.exported == 1 and entry.read_bytes() != b"truncated"


def _with_callback(x: jax.Array, *, k: int) -> jax.Array:
    host = jax.pure_callback(lambda v: np.asarray(v) * k, jax.ShapeDtypeStruct(x.shape, x.dtype),
                             x)  # fmt: skip
    return host + 1.0


def test_a_program_that_cannot_be_exported_runs_as_jit_and_is_not_tried_again(cache,
                                                                              monkeypatch):
    x = jnp.arange(6, dtype=jnp.float32)
    prog = programs.Program("callback", _with_callback, ("k",))
    np.testing.assert_array_equal(np.asarray(prog(x, k=3)), np.arange(6) * 3 + 1.0)
    assert prog.fallbacks == 1 and prog.exported == 0
    (marker,) = cache.glob("callback-*.jit")
    assert marker.read_text()  # says why
    assert not list(cache.glob("callback-*.bin"))

    def no_export(*a, **k):
        raise AssertionError("tried to export again")

    monkeypatch.setattr(jax.export, "export", no_export)
    fresh = programs.Program("callback", _with_callback, ("k",))
    np.testing.assert_array_equal(np.asarray(fresh(x, k=3)), np.arange(6) * 3 + 1.0)
    assert fresh.fallbacks == 1


def test_without_a_cache_it_is_plain_jit(monkeypatch):
    monkeypatch.setattr(programs, "exported_dir", lambda: None)
    prog = programs.Program("affine", _affine, ("scale",))
    p, w = _inputs(6)
    _check(prog(p, w, scale=0.5), p, w, 0.5)
    prog.compile(p, w, scale=0.5)
    assert prog.exported == 0 and prog.loaded == 0 and prog.fallbacks == 1


def test_compile_prepares_without_running(cache):
    p, w = _inputs(7)
    prog = programs.Program("affine", _affine, ("scale",))
    prog.compile(p, w, scale=3.0)
    assert prog.exported == 1
    fresh = programs.Program("affine", _affine, ("scale",))
    _check(fresh(p, w, scale=3.0), p, w, 3.0)
    assert fresh.loaded == 1


def test_the_key_ignores_function_addresses_and_follows_the_source(monkeypatch):
    prog = programs.Program("affine", _affine, ("scale",))
    p, w = _inputs(8)
    leaves, tree = jax.tree_util.tree_flatten((p, w))
    specs = tuple(programs._leaf_spec(x) for x in leaves)
    key = prog._key(tree, specs, {"scale": 1.0})
    assert key == prog._key(tree, specs, {"scale": 1.0})
    assert key != prog._key(tree, specs, {"scale": 2.0})
    monkeypatch.setattr(programs, "_source_digest", "another source")
    assert key != prog._key(tree, specs, {"scale": 1.0})


def test_the_environment_switch_turns_serialized_programs_off(monkeypatch):
    root = jax.config.jax_compilation_cache_dir  # the suite's (tests/conftest.py)
    assert root
    monkeypatch.delenv(programs.EXPORT_ENV, raising=False)
    assert programs.exported_dir() == programs.Path(root) / "exported"
    for value in ("off", "0", "FALSE", " no "):
        monkeypatch.setenv(programs.EXPORT_ENV, value)
        assert programs.exported_dir() is None
    monkeypatch.setenv(programs.EXPORT_ENV, "on")
    assert programs.exported_dir() == programs.Path(root) / "exported"


def test_the_program_is_exported_for_the_device_its_arguments_live_on(cache):
    cpu = jax.devices("cpu")[0]
    on_cpu = jax.device_put(jnp.ones(3), cpu)
    assert programs._device_of([np.zeros(2), on_cpu]) == cpu
    with jax.default_device(cpu):  # what --device cpu sets
        assert programs._device_of([np.zeros(2)]) == cpu
    p, w = _inputs(9)
    prog = programs.Program("affine", _affine, ("scale",))
    _check(prog(Pair(jax.device_put(p.a, cpu), p.b), w, scale=1.0), p, w, 1.0)
    assert prog.exported == 1


class _FakeClient(NamedTuple):
    platform_version: str


class _FakeDevice(NamedTuple):
    platform: str
    client: _FakeClient


@pytest.mark.parametrize("platform, version, expected", [
    ("cpu", "<unknown>", "cpu"),
    ("gpu", "PJRT C API\ncuda 12080", "cuda"),
    ("gpu", "PJRT C API\nrocm 60300", "rocm"),
    ("tpu", "PJRT C API", "tpu"),
])
def test_the_export_names_the_lowering_platform_jax_export_accepts(platform, version, expected):
    # a CUDA device calls itself "gpu"; jax.export refuses to call a program exported for
    # "gpu" there (it found the H100 profile broken), so the export must name "cuda"
    dev = _FakeDevice(platform, _FakeClient(version))
    assert programs.lowering_platform(dev) == expected
    assert programs.lowering_platform(jax.devices("cpu")[0]) == "cpu"
