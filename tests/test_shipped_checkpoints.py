"""The camera and BEV networks shipped in ``irujax/checkpoints``: complete, small, traceable."""

import json

import jax
import numpy as np
import pytest

from flax import nnx

from irujax import config as cfglib
from irujax import models
from irujax.models.checkpoint import default_path
from irujax.types import CLASS_NAMES
from tests.conftest import REPO_ROOT
from train import segnet
from train.trainer import model_card

BRANCHES = ("camera", "bev")
pytestmark = pytest.mark.skipif(
    not all((default_path(b) / "meta.json").is_file() for b in BRANCHES),
    reason="no shipped checkpoints in this checkout")  # fmt: skip


def _size(path):
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def test_together_under_15_mb():
    assert sum(_size(default_path(b)) for b in BRANCHES) < 15 * 1024 * 1024


@pytest.mark.parametrize("branch", BRANCHES)
def test_meta_records_provenance_and_matches_the_weights(branch):
    meta = json.loads((default_path(branch) / "meta.json").read_text())
    assert meta["modality"] == branch
    assert tuple(meta["class_names"]) == tuple(CLASS_NAMES)
    tr = meta["training"]
    assert tr["command"].startswith("python -m train.segnet")
    assert f"{branch}_default.py" in tr["command"]
    for k in ("seed", "steps", "device"):
        assert tr[k] not in (None, ""), k
    assert tr["steps"] >= 100
    card = (default_path(branch) / "MODEL_CARD.md").read_text()
    assert tr["command"] in card
    assert card == model_card(meta)  # the card is what the trainer renders from meta.json
    ignored = tr["config"]["data"].get("bev_ignore_empty", False)
    assert ("cells without a LiDAR return are ignored" in card) == (branch == "bev" and ignored)
    model, meta2 = models.load_default(branch)
    assert meta2 == meta
    leaves = jax.tree.leaves(nnx.state(model, nnx.Param))
    assert leaves and all(np.isfinite(np.asarray(v)).all() for v in leaves)


def _flat(d: dict, prefix: str = "") -> dict:
    """``{"data": {"grid": {"nx": 600}}}`` -> ``{"data.grid.nx": 600}``."""
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


# what a run sets for itself (time budget, machine, cache) rather than what the network is
_RUN_KEYS = {"steps", "eval_every", "checkpoint_every", "batch_size", "data.cache_dir",
             "data.workers"}


@pytest.mark.parametrize("branch", BRANCHES)
def test_default_config_describes_the_shipped_network(branch):
    """``train/configs/<branch>_default.py`` is the recipe of the shipped network: the same
    architecture, sizes, data, loss and optimiser as the config recorded in its meta.json
    (keys the record predates are skipped)."""
    cfg = segnet.load_config_file(str(REPO_ROOT / "train" / "configs" / f"{branch}_default.py"))
    ours = _flat(cfglib.to_dict(cfg))  # as the trainer writes config.json
    recorded = _flat(json.loads((default_path(branch) / "meta.json").read_text())
                     ["training"]["config"])
    if branch == "bev":  # a network recorded before bev_input existed took the intensity image
        recorded.setdefault("bev_input", "intensity")
    assert recorded["model"] == cfg.model
    differ = {k: (ours[k], recorded[k]) for k in ours.keys() & recorded.keys() - _RUN_KEYS
              if ours[k] != recorded[k]}
    assert not differ, differ
