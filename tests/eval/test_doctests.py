"""Runs the doctests of the ``eval`` modules (pytest's --doctest-modules covers ``irujax`` only)."""

import doctest
import importlib

import pytest

MODULES = ["eval.rasterize", "eval.distance", "eval.ap", "eval.maptr", "eval.bands", "eval.metrics"]


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(name)
    failed, attempted = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert failed == 0
    if name != "eval.metrics":
        assert attempted > 0
