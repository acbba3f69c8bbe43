"""The distribution installs our packages, not PyPI's namesakes, and exposes the CLI."""

import importlib
import subprocess
import sys

import pytest

from tests.conftest import REPO_ROOT


@pytest.mark.parametrize("name", ["irujax", "kernels", "train", "eval"])
def test_package_is_ours(name):
    module = importlib.import_module(name)
    assert REPO_ROOT in __import__("pathlib").Path(module.__file__).resolve().parents


def test_cli_help_lists_commands():
    out = subprocess.run(
        [sys.executable, "-m", "irujax", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "irujax" in out and "COMMAND" in out


def test_cli_without_command_exits_nonzero():
    from irujax.cli import main

    assert main([]) == 2
