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


def test_irujax_imports_without_warp(tmp_path):
    """The Warp kernels are imported on first use: the training code, the simulator and the
    jnp backends import (and run) on a host where Warp is not installed."""
    import textwrap

    code = textwrap.dedent('''
        import builtins
        real = builtins.__import__
        def no_warp(name, *a, **k):
            if name == "warp" or name.startswith("warp."):
                raise ImportError("No module named 'warp'")
            return real(name, *a, **k)
        builtins.__import__ = no_warp
        import numpy as np
        import irujax.pipeline, irujax.sim.training, train.trainer, eval.segnet
        from irujax.stages import bev
        from irujax.types import GridSpec
        g = GridSpec(nx=4, ny=4, cell=1.0, x_min=0.0, y_min=0.0)
        s, n = bev.scatter_sum(np.array([[0.5, 0.5, 0.0]]), np.array([1.0]), np.array([True]),
                               grid=g, backend="jnp")
        assert int(n.sum()) == 1
        try:
            bev.scatter_sum(np.array([[0.5, 0.5, 0.0]]), np.array([1.0]), np.array([True]),
                            grid=g, backend="warp")
        except ImportError:
            print("ok")
    ''')
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=REPO_ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok"
