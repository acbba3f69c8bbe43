"""Test-wide settings.

- JAX's persistent compilation cache and Warp's kernel cache live outside the checkout, so a
  second run (and CI's second process) skips most compiles.
- The suite runs in two processes (pytest-xdist, whole files per process: module fixtures
  are built once); ``-n 0`` runs it in this one.
- Serialized programs (``irujax.programs``) are off by default (``IRUJAX_EXPORTED_PROGRAMS``,
  inherited by the CLI subprocesses): exporting each of the suite's hundreds of program
  shapes would only add time; ``tests/test_programs.py`` and the pipeline's serialized-program
  test turn them on where they are checked.
- Strict dtype promotion and rank promotion errors catch silent float64 and broadcasting bugs.
- ``device``: every device-parametrised test runs on each JAX device present (CPU in CI; the
  GPU too on a CUDA host). Its GPU cases carry the ``gpu`` marker (added in
  ``pytest_collection_modifyitems``), which pyproject's addopts deselect by default:
  ``pytest -m gpu`` runs them.
"""

import os
from pathlib import Path

import jax
import pytest

_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "irujax"
jax.config.update("jax_compilation_cache_dir", str(_CACHE / "jax-cc-tests"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
jax.config.update("jax_numpy_dtype_promotion", "strict")
os.environ.setdefault("IRUJAX_EXPORTED_PROGRAMS", "off")
jax.config.update("jax_numpy_rank_promotion", "raise")

REPO_ROOT = Path(__file__).resolve().parent.parent
DATA_DIR = Path(__file__).resolve().parent / "data"


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject's addopts): two test processes at most. Each holds a JAX
    runtime of 1-2 GB that uses every core for its own work, and most of a test's time is
    single-threaded compilation, so two overlap well on any machine; ``-n 0`` runs one."""
    return min(2, os.cpu_count() or 1)


def _devices():
    devs = list(jax.devices("cpu"))
    try:
        devs += list(jax.devices("gpu"))
    except RuntimeError:
        pass
    return devs


@pytest.fixture(params=_devices(), ids=lambda d: f"{d.platform}{d.id}")
def device(request):
    """Each JAX device present; the test body runs with it as the default device."""
    with jax.default_device(request.param):
        yield request.param


GPU_PLATFORMS = frozenset({"gpu", "cuda", "rocm"})
"""JAX platform names of an accelerator the ``gpu`` marker stands for."""


def is_gpu_device(value) -> bool:
    """Whether a ``device`` parameter is a GPU: a JAX device whose platform is a GPU's, or a
    device name such as ``"cuda"``, ``"gpu"`` or ``"cuda:0"``."""
    platform = getattr(value, "platform", value)
    return isinstance(platform, str) and platform.split(":")[0].lower() in GPU_PLATFORMS


def mark_gpu_items(items) -> int:
    """Adds ``pytest.mark.gpu`` to every item parametrised over a GPU ``device`` (through the
    ``device`` fixture or a ``device`` argument); returns how many it marked."""
    marked = 0
    for item in items:
        callspec = getattr(item, "callspec", None)
        if callspec is not None and is_gpu_device(callspec.params.get("device")):
            item.add_marker(pytest.mark.gpu)
            marked += 1
    return marked


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Marks the GPU cases before ``-m`` deselects (``tryfirst``: ahead of pytest's own
    marker selection, which runs in this hook too)."""
    mark_gpu_items(items)


@pytest.fixture
def rng():
    """A seeded NumPy generator (tests must be deterministic)."""
    import numpy as np

    return np.random.default_rng(0)
