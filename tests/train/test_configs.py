"""Every train/configs/*.py: get_config() is a valid SegNetConfig and the docstring opens with
the command that runs it."""

from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT
from train import segnet
from irujax.training.config import SegNetConfig

CONFIGS = sorted(p for p in (REPO_ROOT / "train" / "configs").glob("*.py")
                 if p.name != "__init__.py")


def test_there_are_configs():
    assert {"camera_default.py", "bev_default.py", "smoke.py"} <= {p.name for p in CONFIGS}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_config_file(path: Path):
    cfg = segnet.load_config_file(str(path))
    assert isinstance(cfg, SegNetConfig)
    import ast

    doc = ast.get_docstring(ast.parse(path.read_text()))
    assert doc.startswith(f"python -m train.segnet --config train/configs/{path.name}"), doc
    assert "Expected" in doc


def test_defaults_are_the_shipped_modalities():
    configs = REPO_ROOT / "train" / "configs"
    assert segnet.load_config_file(str(configs / "camera_default.py")).modality == "camera"
    assert segnet.load_config_file(str(configs / "bev_default.py")).modality == "bev"
