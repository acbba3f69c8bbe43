"""The camera and BEV networks shipped in ``irujax/checkpoints``: complete, small, traceable."""

import json

import jax
import numpy as np
import pytest

from flax import nnx

from irujax import models
from irujax.models.checkpoint import default_path
from irujax.types import CLASS_NAMES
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
