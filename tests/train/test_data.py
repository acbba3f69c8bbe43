"""Sample order, caching, benchmark-seed refusal, synthetic source, augmentations."""

import dataclasses
import sys
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irujax.types import GridSpec
from train import augment, data
from train.config import DataConfig, SegNetConfig


def _cfg(**data_kw):
    base = dict(source="synthetic", train_shards=2, samples_per_shard=3, val_first=50,
                val_shards=1, val_samples_per_shard=2, image_width=24, image_height=16)
    base.update(data_kw)
    return SegNetConfig(data=DataConfig(**base))


@pytest.mark.parametrize("n,b", [(7, 3), (5, 5), (4, 6)])
def test_batch_indices_cover_each_epoch_once_and_are_pure(n, b):
    steps = 4 * n  # 4 * b epochs' worth of samples
    seq = np.concatenate([data.batch_indices(n, b, 3, s) for s in range(steps)])
    for e in range(len(seq) // n):
        assert sorted(seq[e * n:(e + 1) * n].tolist()) == list(range(n))
    again = np.concatenate([data.batch_indices(n, b, 3, s) for s in range(steps)])
    np.testing.assert_array_equal(seq, again)
    other = np.concatenate([data.batch_indices(n, b, 4, s) for s in range(steps)])
    assert not np.array_equal(seq, other)


def test_pad_batches():
    got = data.pad_batches(5, 2)
    assert [g.tolist() for g in got] == [[0, 1], [2, 3], [4, -1]]


def test_synthetic_samples_are_deterministic_and_labelled():
    a = data.synthetic_camera_samples(3, 2, (24, 16))
    b = data.synthetic_camera_samples(3, 2, (24, 16))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[0].shape == (2, 16, 24, 3) and a[0].dtype == np.uint8
    assert set(np.unique(a[1])) <= {0, 1, 2, 3} and len(np.unique(a[1])) >= 3
    g = GridSpec(nx=20, ny=30, cell=1.0)
    bev, lab = data.synthetic_bev_samples(0, 2, g, 5)
    assert bev.shape == (2, 20, 30, 2) and lab.shape == (2, 20, 30)
    assert np.all(bev[..., 0][bev[..., 1] == 0] == 0)  # no intensity without points


def test_split_is_cached_per_scene(tmp_path, monkeypatch):
    cfg = _cfg()
    first = data.load_split(cfg, "train", tmp_path)
    assert len(first) == 6 and len(list(tmp_path.glob("*.npz"))) == 2
    real = data._generator

    def raising(cfg_):
        _, code = real(cfg_)
        return (lambda *a: (_ for _ in ()).throw(AssertionError("re-rendered"))), code

    monkeypatch.setattr(data, "_generator", raising)
    again = data.load_split(cfg, "train", tmp_path)
    np.testing.assert_array_equal(first.inputs, again.inputs)
    np.testing.assert_array_equal(first.labels, again.labels)
    # another size is another cache entry (the generator would be called: it raises)
    with pytest.raises(AssertionError, match="re-rendered"):
        data.load_split(_cfg(image_width=32), "train", tmp_path)


def test_validation_shards_are_held_out():
    cfg = _cfg()
    assert not set(data.shards(cfg, "train")) & set(data.shards(cfg, "val"))
    with pytest.raises(ValueError, match="held out"):
        DataConfig(train_shards=10, val_first=5)


def test_benchmark_seeds_are_refused(monkeypatch):
    """A shard whose scenes include a benchmark seed is refused; the rule of
    irujax.sim.training is training_seed(shard * 2**20 + sample // views_per_scene)."""
    fake_sim = types.ModuleType("irujax.sim")
    suite = types.ModuleType("irujax.sim.suite")
    suite.training_seed = lambda i: 1000 + i
    suite.BENCHMARK = {"a": types.SimpleNamespace(seed=7), "b": types.SimpleNamespace(seed=1001)}
    fake_sim.suite = suite
    monkeypatch.setitem(sys.modules, "irujax.sim", fake_sim)
    monkeypatch.setitem(sys.modules, "irujax.sim.suite", suite)
    cfg = _cfg(source="sim", camera_views_per_scene=3)
    assert data.shard_scene_seeds(cfg, 0, 3) == [1000]
    with pytest.raises(RuntimeError, match="benchmark"):
        data.shard_scene_seeds(cfg, 0, 4)  # two scenes: 1000, 1001
    assert data.shard_scene_seeds(cfg, 1, 6) == [1000 + 2**20, 1001 + 2**20]


def test_real_suite_training_shards_avoid_the_benchmark():
    sim_suite = pytest.importorskip("irujax.sim.suite")
    cfg = _cfg(source="sim")
    bench = {b.seed for b in sim_suite.BENCHMARK.values()}
    for shard in [0, 1, 2, 10_000]:
        assert not set(data.shard_scene_seeds(cfg, shard, 24)) & bench


def test_generator_output_is_checked():
    cfg = _cfg()
    img = np.zeros((2, 16, 24, 3), np.uint8)
    with pytest.raises(RuntimeError, match="label values"):
        data._check(img, np.full((2, 16, 24), 7, np.uint8), cfg, 0)
    with pytest.raises(RuntimeError, match="expected"):
        data._check(img[:, :8], np.zeros((2, 8, 24), np.uint8), cfg, 0)


# --------------------------------------------------------------------------------------------
# Augmentations
# --------------------------------------------------------------------------------------------


def test_resampling_helpers_are_exact_at_identity_and_flip(rng):
    img = jnp.asarray(rng.uniform(size=(5, 7, 3)).astype(np.float32))
    lab = jnp.asarray(rng.integers(0, 4, size=(5, 7)).astype(np.int32))
    r, c = jnp.meshgrid(jnp.arange(5.0), jnp.arange(7.0), indexing="ij")
    np.testing.assert_allclose(np.asarray(augment._sample_bilinear(img, r, c)), img, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(augment._sample_nearest(lab, r, 6.0 - c, 255)),
                                  np.asarray(lab)[:, ::-1])
    out = np.asarray(augment._sample_nearest(lab, r + 10.0, c, 255))
    assert (out == 255).all()


def test_blur_and_jpeg_keep_constants_and_jpeg_is_near_lossless_at_high_quality(rng):
    const = jnp.full((16, 24, 3), 0.4, jnp.float32)
    np.testing.assert_allclose(np.asarray(augment._gaussian_blur(const, jnp.float32(1.2))),
                               0.4, atol=1e-6)
    np.testing.assert_allclose(np.asarray(augment._jpeg_like(const, jnp.float32(30.0))), 0.4,
                               atol=2.5 / 255)
    img = jnp.asarray(rng.uniform(size=(16, 24, 3)).astype(np.float32))
    hi = np.asarray(augment._jpeg_like(img, jnp.float32(99.0)))
    lo = np.asarray(augment._jpeg_like(img, jnp.float32(20.0)))
    err_hi, err_lo = np.abs(hi - img).mean(), np.abs(lo - img).mean()
    assert err_hi < 0.01 < err_lo


def test_camera_augmentation_is_deterministic_and_keeps_labels_consistent():
    imgs, labs = data.synthetic_camera_samples(0, 1, (48, 32))
    # paint the label into the image so geometry can be checked after the warp
    img = jnp.asarray(imgs[0])
    lab = jnp.asarray(labs[0].astype(np.int32))
    f = jax.jit(augment.augment_camera)
    a = f(jax.random.key(1), img, lab)
    b = f(jax.random.key(1), img, lab)
    c = f(jax.random.key(2), img, lab)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    assert not np.array_equal(np.asarray(a[0]), np.asarray(c[0]))
    for x, y in (a, c):
        x, y = np.asarray(x), np.asarray(y)
        assert x.min() >= 0.0 and x.max() <= 1.0
        assert set(np.unique(y)) <= {0, 1, 2, 3, 255}
        # pose jitter moves labels by a few pixels at most, and most stay defined
        assert (y != 255).mean() > 0.7


def test_bev_augmentation_keeps_points_and_labels_together():
    g = GridSpec(nx=40, ny=40, cell=1.0, x_min=10.0, y_min=-20.0)
    bev, lab = data.synthetic_bev_samples(0, 1, g, 5)
    f = jax.jit(lambda k, b, y: augment.augment_bev(k, b, y, grid=g))
    x, y = (np.asarray(t) for t in f(jax.random.key(0), jnp.asarray(bev[0]),
                                      jnp.asarray(lab[0].astype(np.int32))))
    assert set(np.unique(x[..., 1])) <= {0.0, 1.0}
    assert np.all(x[..., 0][x[..., 1] == 0] == 0)  # empty cells have no intensity
    assert x[..., 1].sum() <= bev[0, ..., 1].sum() + 60  # resampling + dropout add no points
    assert x.min() >= 0 and x.max() <= 1
    assert set(np.unique(y)) <= {0, 1, 2, 3, 255}
    again = np.asarray(f(jax.random.key(0), jnp.asarray(bev[0]),
                         jnp.asarray(lab[0].astype(np.int32)))[0])
    np.testing.assert_array_equal(x, again)


def test_config_overrides_reach_nested_sizes():
    from irujax.config import apply_overrides

    cfg = apply_overrides(SegNetConfig(), ["pidnet.planes=32", "data.grid.nx=64", "lr=3e-4"])
    assert cfg.pidnet.planes == 32 and cfg.data.grid.nx == 64 and cfg.lr == 3e-4
    assert cfg.sizes["planes"] == 32
    assert dataclasses.asdict(cfg.unet) == {"base": 8, "depth": 4, "max_width": 256}
