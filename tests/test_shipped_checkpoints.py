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


def _trained(branch: str) -> list[dict]:
    """The trained networks' meta.json contents of a shipped checkpoint: itself, or each
    member of an ensemble (``python -m train.ensemble``)."""
    meta = json.loads((default_path(branch) / "meta.json").read_text())
    return meta["member_meta"] if meta["architecture"] == "ensemble" else [meta]


def _config_of(member: dict) -> str:
    """The ``--config`` file a trained network's recorded command names."""
    cmd = member["training"]["command"].split()
    return cmd[cmd.index("--config") + 1]


@pytest.mark.parametrize("branch", BRANCHES)
def test_meta_records_provenance_and_matches_the_weights(branch):
    meta = json.loads((default_path(branch) / "meta.json").read_text())
    assert meta["modality"] == branch
    assert tuple(meta["class_names"]) == tuple(CLASS_NAMES)
    card = (default_path(branch) / "MODEL_CARD.md").read_text()
    assert card == model_card(meta)  # the card is what the trainer renders from meta.json
    for member in _trained(branch):
        assert member["modality"] == branch
        tr = member["training"]
        assert tr["command"].startswith("python -m train.segnet")
        assert _config_of(member).startswith(f"train/configs/{branch}_")
        for k in ("seed", "steps", "device"):
            assert tr[k] not in (None, ""), k
        assert tr["steps"] >= 100
        assert tr["command"] in card
        ignored = tr["config"]["data"].get("bev_ignore_empty", False)
        assert ("cells without a LiDAR return are ignored" in card) == (branch == "bev"
                                                                         and ignored)
    if meta["architecture"] == "ensemble":
        assert meta["assembled"]["command"].startswith("python -m train.ensemble")
        assert meta["bev_input"] == "+".join(m.get("bev_input") or "intensity"
                                             for m in meta["member_meta"])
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
             "data.workers", "data.device_workers"}


@pytest.mark.parametrize("branch", BRANCHES)
def test_configs_describe_the_shipped_networks(branch):
    """The ``train/configs/*.py`` file each shipped network's command names is its recipe: the
    same architecture, sizes, data, loss and optimiser as the config recorded in its meta.json
    (keys the record predates are skipped); ``<branch>_default.py`` is among them."""
    members = _trained(branch)
    assert f"train/configs/{branch}_default.py" in [_config_of(m) for m in members]
    for member in members:
        cfg = segnet.load_config_file(str(REPO_ROOT / _config_of(member)))
        ours = _flat(cfglib.to_dict(cfg))  # as the trainer writes config.json
        recorded = _flat(member["training"]["config"])
        if branch == "bev":  # a network recorded before bev_input existed took the intensity
            recorded.setdefault("bev_input", "intensity")
        assert recorded["model"] == cfg.model
        differ = {k: (ours[k], recorded[k]) for k in ours.keys() & recorded.keys() - _RUN_KEYS
                  if ours[k] != recorded[k]}
        assert not differ, (_config_of(member), differ)
