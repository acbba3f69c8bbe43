"""Ensembles: the mean of the members' probabilities against a float64 reference, composite BEV
inputs, assembling and loading a checkpoint, starting a run from one member, the pipeline's
LiDAR branch with an ensemble, and the assembler's errors."""

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from irujax import models, pipeline, segment
from irujax.errors import ConfigError
from irujax.models.ensemble import Ensemble
from irujax.stages import bev, ring_contrast
from irujax.types import CLASS_NAMES, GridSpec
from tests.models.conftest import TINY_SIZES
from train import ensemble as assembler
from train.trainer import model_card

GRID = GridSpec(x_min=10.0, y_min=-3.2, cell=0.1, nx=64, ny=64)
SIZES = [dict(TINY_SIZES["unet"]), dict(TINY_SIZES["unet"], base=6)]
KINDS = ["intensity", "ring_contrast"]


def _member_meta(i: int) -> dict:
    return dict(architecture="unet", sizes=SIZES[i], modality="bev",
                in_channels=bev.input_channels(KINDS[i]), num_classes=4,
                class_names=list(CLASS_NAMES), input_size=[GRID.ny, GRID.nx],
                grid=dataclasses.asdict(GRID), bev_input=KINDS[i],
                preprocess="irujax.stages.bev.network_input",
                metrics={"miou": 0.5 + 0.1 * i, "iou": {}, "samples": 2, "split": "val"})


def _random_unet(i: int) -> nnx.Module:
    """Member ``i``: its structure without Flax's (slow) initialisation, every variable drawn
    on the host (scale 0.5, so the members differ markedly)."""
    rng = np.random.default_rng(10 + i)
    model = nnx.eval_shape(lambda: models.build(
        "unet", in_channels=bev.input_channels(KINDS[i]), num_classes=4, rngs=nnx.Rngs(i),
        **SIZES[i]))
    g, s = nnx.split(model)
    pure = jax.tree.map(lambda a: jnp.asarray(rng.normal(0, 0.5, a.shape), a.dtype),
                        nnx.to_pure_dict(s))
    nnx.replace_by_pure_dict(s, pure)
    return nnx.merge(g, s)


def _logits(model: nnx.Module, x) -> np.ndarray:
    """The model's logits, jitted (eager NNX calls compile every op)."""
    g, s = nnx.split(model)
    return np.asarray(jax.jit(lambda s, x: nnx.merge(g, s)(x))(s, jnp.asarray(x)))


@pytest.fixture(scope="module")
def members():
    return [_random_unet(i) for i in range(len(KINDS))]


@pytest.fixture(scope="module")
def member_dirs(members, tmp_path_factory):
    root = tmp_path_factory.mktemp("members")
    return [str(models.save(root / f"m{i}", m, _member_meta(i), store_dtype="float32"))
            for i, m in enumerate(members)]


def _softmax64(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, np.float64)
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def _reference_probabilities(members, x: np.ndarray) -> np.ndarray:
    """float64: each member's softmax on its channels, averaged."""
    out, start = [], 0
    for m, kind in zip(members, KINDS, strict=True):
        c = bev.input_channels(kind)
        out.append(_softmax64(_logits(m, x[..., start:start + c])))
        start += c
    return np.mean(out, axis=0)


def _ensemble(members) -> Ensemble:
    specs = [{"architecture": "unet", "sizes": SIZES[i],
              "in_channels": bev.input_channels(k)} for i, k in enumerate(KINDS)]
    ens = models.build("ensemble", in_channels=6, num_classes=4, rngs=nnx.Rngs(0),
                       members=specs)
    for i, m in enumerate(members):
        nnx.update(ens.members[i], nnx.state(m))
    return ens


def _check_mean_probability(members, x, logits):
    want = _reference_probabilities(members, x)
    got = _softmax64(np.asarray(logits))
    np.testing.assert_allclose(got, want, atol=2e-6)
    np.testing.assert_allclose(np.exp(np.asarray(logits, np.float64)).sum(-1), 1.0, atol=1e-5)
    # the members really differ, so the mean is not either member's answer
    p0 = _softmax64(_logits(members[0], x[..., :2]))
    assert np.abs(p0 - want).max() > 0.05


def test_log_of_the_mean_probability_matches_float64_jitted(members):
    ens = _ensemble(members)
    x = np.random.default_rng(3).normal(size=(2, 16, 16, 6)).astype(np.float32)
    g, s = nnx.split(ens)
    logits = jax.jit(lambda s, x: nnx.merge(g, s)(x))(s, jnp.asarray(x))
    _check_mean_probability(members, x, logits)


def test_log_of_the_mean_probability_matches_float64_eager():
    """Not jitted: op by op (one-level U-Nets, so that it stays quick)."""
    small = [dict(base=2, depth=1, max_width=4), dict(base=3, depth=1, max_width=6)]
    members = []
    for i, k in enumerate(KINDS):
        m = nnx.eval_shape(lambda i=i, k=k: models.build(
            "unet", in_channels=bev.input_channels(k), num_classes=4, rngs=nnx.Rngs(i),
            **small[i]))
        g, st = nnx.split(m)
        rng = np.random.default_rng(20 + i)
        nnx.replace_by_pure_dict(st, jax.tree.map(
            lambda a: jnp.asarray(rng.normal(0, 0.5, a.shape), a.dtype), nnx.to_pure_dict(st)))
        members.append(nnx.merge(g, st))
    ens = models.build("ensemble", in_channels=6, num_classes=4, rngs=nnx.Rngs(0), members=[
        {"architecture": "unet", "sizes": small[i], "in_channels": bev.input_channels(k)}
        for i, k in enumerate(KINDS)])
    for i, m in enumerate(members):
        nnx.update(ens.members[i], nnx.state(m))
    x = np.random.default_rng(4).normal(size=(1, 4, 4, 6)).astype(np.float32)
    _check_mean_probability(members, x, ens(jnp.asarray(x)))


def test_bad_ensembles_are_refused(members):
    spec = {"architecture": "unet", "sizes": SIZES[0], "in_channels": 2}
    with pytest.raises(ValueError, match="two or more"):
        Ensemble(in_channels=2, num_classes=4, rngs=nnx.Rngs(0), members=[spec])
    with pytest.raises(ValueError, match="2\\+2"):
        Ensemble(in_channels=5, num_classes=4, rngs=nnx.Rngs(0), members=[spec, spec])
    with pytest.raises(ValueError, match="cannot itself"):
        Ensemble(in_channels=4, num_classes=4, rngs=nnx.Rngs(0),
                 members=[spec, dict(spec, architecture="ensemble")])
    ens = _ensemble(members)
    with pytest.raises(ValueError, match="6 input channels"):
        ens(jnp.zeros((1, 16, 16, 5)))
    with pytest.raises(ValueError, match="not trained"):
        ens.heads(jnp.zeros((1, 16, 16, 6)), train=True)


def test_composite_input_is_the_parts_concatenated():
    rng = np.random.default_rng(5)
    count = rng.integers(0, 3, GRID.shape).astype(np.float32)
    stats = np.stack([rng.uniform(0, 1, GRID.shape) * (count > 0), count,
                      rng.normal(-1.6, 0.05, GRID.shape) * (count > 0)], -1).astype(np.float32)
    both = np.asarray(bev.network_input(stats, kind="intensity+ring_contrast", grid=GRID))
    a = np.asarray(bev.network_input(stats, kind="intensity", grid=GRID))
    b = np.asarray(bev.network_input(stats, kind="ring_contrast", grid=GRID))
    np.testing.assert_array_equal(both, np.concatenate([a, b], -1))
    assert bev.input_channels("intensity+ring_contrast") == 2 + ring_contrast.CHANNELS
    assert bev.input_parts("ring_contrast+intensity") == ("ring_contrast", "intensity")
    with pytest.raises(ValueError, match="intensity\\+lidar"):
        bev.input_channels("intensity+lidar")


def test_assembled_checkpoint_loads_as_one_network(members, member_dirs, tmp_path):
    out = assembler.assemble(member_dirs, tmp_path / "ens", command="python -m train.ensemble")
    net, meta = models.load(out)
    assert meta["architecture"] == "ensemble" and meta["bev_input"] == "intensity+ring_contrast"
    assert meta["in_channels"] == 6 and meta["stored_dtype"] == "float32"
    assert [m["bev_input"] for m in meta["member_meta"]] == KINDS
    assert meta["member_meta"][1]["sizes"] == SIZES[1]
    assert (out / "MODEL_CARD.md").read_text() == model_card(meta)
    assert "## Member 1: unet" in model_card(meta)
    x = np.random.default_rng(7).normal(size=(1, 16, 16, 6)).astype(np.float32)
    np.testing.assert_allclose(_softmax64(_logits(net, x)),
                               _reference_probabilities(members, x), atol=2e-6)


def test_lidar_branch_with_an_ensemble_is_the_mean_of_its_members(member_dirs, tmp_path):
    out = assembler.assemble(member_dirs, tmp_path / "ens")
    ens_net = segment.split_network(*models.load(out))
    assert ens_net.input_kind == "intensity+ring_contrast"
    rng = np.random.default_rng(11)
    count = (rng.uniform(size=GRID.shape) < 0.6) * rng.integers(1, 5, GRID.shape)
    state = bev.BevState(
        sum_intensity=jnp.asarray(count * rng.uniform(0, 1, GRID.shape), jnp.float32),
        count=jnp.asarray(count, jnp.int32),
        sum_dx=jnp.zeros(GRID.shape, jnp.float32), sum_dy=jnp.zeros(GRID.shape, jnp.float32),
        sum_z=jnp.asarray(count * rng.normal(-1.6, 0.03, GRID.shape), jnp.float32),
        votes=jnp.zeros(GRID.shape + (4,), jnp.int32))
    cfg = dataclasses.replace(pipeline.PipelineConfig(), grid=GRID,
                              lidar=segment.LidarParams(min_confidence=0.4))
    got = np.asarray(jax.jit(lambda s, n: pipeline.lidar_stage(s, n, cfg=cfg))(state, ens_net))
    # reference: each member on its own input, float64 mean, argmax, threshold, occupied cells
    stats = bev.cell_stats(state.sum_intensity, state.count, state.sum_z)
    probs = []
    for d in member_dirs:
        net = segment.split_network(*models.load(d))
        img = bev.network_input(stats, kind=net.input_kind, grid=GRID)
        logits = segment._apply(net, segment._pad_to(img[None], 32))[0, :GRID.nx, :GRID.ny]
        probs.append(_softmax64(np.asarray(logits)))
    p = np.mean(probs, axis=0)
    want = np.where(p.max(-1) >= 0.4, p.argmax(-1), 0) * (count > 0)
    close = np.abs(np.sort(p, -1)[..., -1] - np.sort(p, -1)[..., -2]) < 1e-5
    close |= np.abs(p.max(-1) - 0.4) < 1e-5  # float32 ties and threshold edges may go either way
    assert (got != want)[~close].sum() == 0
    assert len(np.unique(got)) > 1


def test_a_run_starts_from_the_matching_member(members, member_dirs, tmp_path):
    from irujax.training.config import SegNetConfig, UNetSize
    from irujax.training.steps import initial_model
    from train.trainer import init_provenance

    out = assembler.assemble(member_dirs, tmp_path / "ens")
    cfg = SegNetConfig(model="unet", modality="bev", bev_input="ring_contrast",
                       unet=UNetSize(**SIZES[1]), init_from=str(out))
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, grid=GRID))
    got = initial_model(cfg)
    for a, b in zip(jax.tree.leaves(nnx.state(got)), jax.tree.leaves(nnx.state(members[1])),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert init_provenance(cfg)["from"] == str(out)
    wrong = dataclasses.replace(cfg, bev_input="intensity")  # member 0 has other sizes
    with pytest.raises(ConfigError, match="no member"):
        initial_model(wrong)


def test_members_that_cannot_combine_are_named(member_dirs, tmp_path, capsys):
    meta = [json.loads((Path(d) / "meta.json").read_text()) for d in member_dirs]
    other = dict(meta[1], grid=dict(meta[1]["grid"], cell=0.2))
    with pytest.raises(ConfigError, match="grid") as e:
        assembler.ensemble_meta([meta[0], other], paths=["a", "b/m1"], command=None)
    assert "b/m1" in str(e.value)
    with pytest.raises(ConfigError, match="two or more"):
        assembler.ensemble_meta(meta[:1], paths=["a"], command=None)
    ens = assembler.assemble(member_dirs, tmp_path / "ens")
    rc = assembler.main(["--member", member_dirs[0], "--member", str(ens),
                         "--out", str(tmp_path / "nested")])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and "ensemble already" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "nested").exists()
    rc = assembler.main(["--member", member_dirs[0], "--member", member_dirs[1],
                         "--out", str(ens)])
    assert rc != 0 and "exists" in capsys.readouterr().err
    before = sorted(p.name for p in Path(member_dirs[1]).rglob("*"))
    rc = assembler.main(["--member", member_dirs[0], "--member", member_dirs[1],
                         "--out", member_dirs[1], "--force"])  # a member is never replaced
    assert rc != 0 and "member checkpoint" in capsys.readouterr().err
    assert sorted(p.name for p in Path(member_dirs[1]).rglob("*")) == before
    assert json.loads((Path(member_dirs[1]) / "meta.json").read_text())[
        "architecture"] == "unet"
