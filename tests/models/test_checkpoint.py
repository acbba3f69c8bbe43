"""Inference checkpoints: round trips, stored dtypes, errors that name the field, defaults."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from irujax import models
from irujax.errors import DataFormatError, MissingDataError
from irujax.models import checkpoint
from tests.models.conftest import TINY_SIZES

META = dict(architecture="unet", sizes=TINY_SIZES["unet"], modality="camera", in_channels=3,
            num_classes=4, class_names=["background", "lane_divider", "stop_line",
                                        "ped_crossing"], input_size=[32, 24])


def _leaves(model):
    return [np.asarray(x) for x in jax.tree.leaves(nnx.state(model))]


@pytest.mark.parametrize("dtype", ["float32", "float16"])
def test_round_trip(tiny_models, tmp_path, dtype):
    model = tiny_models["unet"]
    models.save(tmp_path / "ck", model, META, store_dtype=dtype, files={"NOTE.md": "hi"})
    loaded, meta = models.load(tmp_path / "ck")
    assert meta["stored_dtype"] == dtype and meta["architecture"] == "unet"
    assert (tmp_path / "ck" / "NOTE.md").read_text() == "hi"
    for a, b in zip(_leaves(model), _leaves(loaded), strict=True):
        assert b.dtype == np.float32
        want = a.astype(dtype).astype(np.float32)  # exactly the rounded values
        np.testing.assert_array_equal(b, want)
    x = jnp.ones((1, 24, 32, 3), jnp.float32)
    g, s = nnx.split(loaded)
    y = jax.jit(lambda s, x: nnx.merge(g, s)(x))(s, x)
    assert y.shape == (1, 24, 32, 4)


def test_existing_checkpoint_is_not_overwritten(tiny_models, tmp_path):
    from irujax.errors import OutputExistsError

    models.save(tmp_path / "ck", tiny_models["unet"], META)
    with pytest.raises(OutputExistsError):
        models.save(tmp_path / "ck", tiny_models["unet"], META)
    models.save(tmp_path / "ck", tiny_models["unet"], META, force=True)


@pytest.mark.parametrize("field,value,match", [
    ("modality", "radar", "modality"),
    ("input_size", [32], "input_size"),
    ("class_names", ["bg", "a", "b", "c"], "class_names"),
    ("architecture", "deeplab", "architecture"),
    ("format", "other/9", "format"),
])
def test_bad_meta_names_the_field(tiny_models, tmp_path, field, value, match):
    models.save(tmp_path / "ck", tiny_models["unet"], META)
    path = tmp_path / "ck" / "meta.json"
    meta = json.loads(path.read_text())
    meta[field] = value
    path.write_text(json.dumps(meta))
    with pytest.raises(DataFormatError, match=match) as e:
        models.load(tmp_path / "ck")
    assert str(path) in str(e.value)


def test_missing_pieces(tiny_models, tmp_path):
    with pytest.raises(MissingDataError, match="no such checkpoint"):
        models.load(tmp_path / "nope")
    models.save(tmp_path / "ck", tiny_models["unet"], META)
    meta = json.loads((tmp_path / "ck" / "meta.json").read_text())
    del meta["sizes"]
    (tmp_path / "ck" / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DataFormatError, match="sizes"):
        models.load(tmp_path / "ck")


def test_weights_that_do_not_fit_are_a_format_error(tiny_models, tmp_path):
    models.save(tmp_path / "ck", tiny_models["unet"], META)
    meta = json.loads((tmp_path / "ck" / "meta.json").read_text())
    meta["sizes"] = dict(TINY_SIZES["unet"], base=8)
    (tmp_path / "ck" / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DataFormatError, match="do not fit"):
        models.load(tmp_path / "ck")


def test_load_default_explains_a_missing_default(monkeypatch, tmp_path):
    with pytest.raises(ValueError):
        checkpoint.default_path("lidar")
    assert checkpoint.default_path("bev").parts[-2:] == ("checkpoints", "bev")
    monkeypatch.setattr(checkpoint, "default_path", lambda branch: tmp_path / branch)
    with pytest.raises(MissingDataError, match="train one with"):
        models.load_default("camera")


def test_shipped_defaults_load_if_present():
    """Whatever ships in irujax/checkpoints/ loads and describes itself correctly."""
    for branch in models.MODALITIES:
        if not (checkpoint.default_path(branch) / "meta.json").is_file():
            continue
        model, meta = models.load_default(branch)
        assert meta["modality"] == branch
        from irujax.stages import bev

        kind = meta.get("bev_input") or "intensity"
        assert meta["in_channels"] == (3 if branch == "camera" else bev.input_channels(kind))


def test_preprocess_camera_matches_numpy(rng):
    img = rng.integers(0, 256, size=(2, 6, 8, 3), dtype=np.uint8)
    got = np.asarray(models.preprocess_camera(img))
    want = (img / 255.0 - np.array(models.CAMERA_MEAN)) / np.array(models.CAMERA_STD)
    np.testing.assert_allclose(got, want, atol=1e-5)
    small = np.asarray(models.preprocess_camera(img, size=(4, 3)))
    assert small.shape == (2, 3, 4, 3)
    # an antialiased 2x reduction of a constant image is that constant
    const = np.full((6, 8, 3), 77, np.uint8)
    np.testing.assert_allclose(np.asarray(models.preprocess_camera(const, size=(4, 3))),
                               np.asarray(models.preprocess_camera(const))[:3, :4], atol=1e-5)


def test_tuple_sizes_survive_json(tiny_models, tmp_path):
    """ViT-Adapter's pos_grid is a tuple; meta.json stores a list; load rebuilds the tuple."""
    meta = dict(META, architecture="vit_adapter", sizes=TINY_SIZES["vit_adapter"])
    models.save(tmp_path / "ck", tiny_models["vit_adapter"], meta)
    assert json.loads((tmp_path / "ck" / "meta.json").read_text())["sizes"]["pos_grid"] == [4, 4]
    loaded, _ = models.load(tmp_path / "ck")
    assert loaded.pos_grid == (4, 4)
    for a, b in zip(_leaves(tiny_models["vit_adapter"]), _leaves(loaded), strict=True):
        np.testing.assert_array_equal(a, b)


def test_structure_cache_gives_the_same_network_without_tracing(tiny_models, tmp_path,
                                                                monkeypatch):
    """With the compilation cache on, the first load stores the abstract model's structure
    and later loads read it instead of tracing the construction; the network they give
    computes exactly what an uncached load gives. A corrupt entry is ignored and replaced;
    other sizes get another key."""
    cache = tmp_path / "cc"
    monkeypatch.setattr(checkpoint, "structure_cache_dir", lambda: cache)
    monkeypatch.setattr(checkpoint, "_restored_entry", lambda path, meta: None)  # next test's
    models.save(tmp_path / "ck", tiny_models["unet"], META)
    x = jax.random.normal(jax.random.key(0), (2, 24, 32, 3))

    def run(model):
        g, s = nnx.split(model)
        return np.asarray(jax.jit(lambda s, x: nnx.merge(g, s)(x))(s, x))

    first, _ = models.load(tmp_path / "ck")  # traces, stores
    entries = sorted(cache.glob("*.pkl"))
    assert len(entries) == 1 and entries[0].name.startswith("unet-")
    real_eval_shape = checkpoint.nnx.eval_shape

    def no_tracing(*a, **k):
        raise AssertionError("traced the construction although the structure is cached")

    monkeypatch.setattr(checkpoint.nnx, "eval_shape", no_tracing)
    cached, _ = models.load(tmp_path / "ck")
    monkeypatch.setattr(checkpoint.nnx, "eval_shape", real_eval_shape)
    monkeypatch.setattr(checkpoint, "structure_cache_dir", lambda: None)
    uncached, _ = models.load(tmp_path / "ck")
    np.testing.assert_array_equal(run(cached), run(uncached))
    np.testing.assert_array_equal(run(first), run(uncached))
    monkeypatch.setattr(checkpoint, "structure_cache_dir", lambda: cache)
    entries[0].write_bytes(b"not a pickle")
    again, _ = models.load(tmp_path / "ck")
    np.testing.assert_array_equal(run(again), run(uncached))
    assert entries[0].read_bytes() != b"not a pickle"  # rewritten
    wider = dict(META, sizes={**META["sizes"], "base": META["sizes"]["base"] * 2})
    assert checkpoint.structure_cache_key(wider) != checkpoint.structure_cache_key(META)
    assert checkpoint.structure_cache_key(dict(META)) == checkpoint.structure_cache_key(META)


def test_restored_network_cache_skips_orbax_and_gives_the_same_network(tiny_models, tmp_path,
                                                                      monkeypatch):
    """With the cache on, the first load keeps the restored network; a later load of the same
    checkpoint reads it without orbax, and gives the same variables bit for bit and the same
    outputs as an uncached load. A corrupt entry is ignored and rewritten; a changed
    checkpoint (meta or any params file) gets another entry."""
    import shutil

    import orbax.checkpoint as ocp

    structures = tmp_path / "cc" / "network-structures"
    monkeypatch.setattr(checkpoint, "structure_cache_dir", lambda: structures)
    models.save(tmp_path / "ck", tiny_models["unet"], META)
    x = jax.random.normal(jax.random.key(1), (1, 24, 32, 3))

    def run(model):
        g, s = nnx.split(model)
        return np.asarray(jax.jit(lambda s, x: nnx.merge(g, s)(x))(s, x))

    first, meta = models.load(tmp_path / "ck")
    entry = checkpoint._restored_entry((tmp_path / "ck").absolute(), meta)
    assert entry.parent == tmp_path / "cc" / "networks" and entry.is_file()

    class NoOrbax:
        def __init__(self, *a, **k):
            raise AssertionError("restored with orbax although the network is cached")

    monkeypatch.setattr(ocp, "StandardCheckpointer", NoOrbax)
    cached, _ = models.load(tmp_path / "ck")
    monkeypatch.undo()
    monkeypatch.setattr(checkpoint, "structure_cache_dir", lambda: None)
    uncached, _ = models.load(tmp_path / "ck")
    for a, b in zip(_leaves(cached), _leaves(uncached), strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(run(cached), run(uncached))
    np.testing.assert_array_equal(run(first), run(uncached))

    monkeypatch.setattr(checkpoint, "structure_cache_dir", lambda: structures)
    entry.write_bytes(b"not a pickle")
    again, _ = models.load(tmp_path / "ck")
    np.testing.assert_array_equal(run(again), run(uncached))
    assert entry.read_bytes() != b"not a pickle"  # rewritten

    shutil.copytree(tmp_path / "ck", tmp_path / "ck2")
    edited = json.loads((tmp_path / "ck2" / "meta.json").read_text())
    (tmp_path / "ck2" / "meta.json").write_text(json.dumps(dict(edited, note="retrained")))
    assert checkpoint._restored_entry(tmp_path / "ck2", edited) != entry
    shutil.copytree(tmp_path / "ck", tmp_path / "ck3")
    f = next(p for p in sorted((tmp_path / "ck3" / "params").rglob("*")) if p.is_file())
    f.write_bytes(f.read_bytes() + b"\0")
    assert checkpoint._restored_entry(tmp_path / "ck3", meta) != entry
    assert checkpoint._restored_entry(tmp_path / "ck", meta) == entry
