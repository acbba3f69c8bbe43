"""Shared inputs of the mapping reliability tests (``test_map_*.py``).

- ``map_dataset`` (4 frames) and ``long_dataset`` (16 frames): the hand-written SPD directory
  of ``tests/test_map_command.py`` (analytic scene, literal JSON, independent PCD writer).
- ``tiny_checkpoints``: untrained 2-level U-Nets saved by ``irujax.models.save``, as the CLI
  loads them (``--camera-model`` / ``--bev-model``).
- ``cli_cache``: a fresh ``XDG_CACHE_HOME`` for ``python -m irujax`` subprocesses.
  ``reference_run`` is the first subprocess to use it (cold: every program compiled);
  ``warm_cache`` is the same folder after it, for every other subprocess test.
"""

import hashlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_map_command import _tiny_checkpoints, write_dataset

# the small grid of tests/pipeline_scene.py (the scene spans x 12..45 m, |y| < 6 m)
GRID_FLAGS = ["--set", "grid.nx=400", "--set", "grid.ny=160", "--set", "grid.y_min=-8.0"]


@pytest.fixture(scope="session")
def map_dataset(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("map_dataset") / "spd", frames=4)


@pytest.fixture(scope="session")
def long_dataset(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("long_dataset") / "spd", frames=16)


@pytest.fixture(scope="session")
def tiny_checkpoints(tmp_path_factory) -> dict[str, Path]:
    return _tiny_checkpoints(tmp_path_factory.mktemp("checkpoints"))


@pytest.fixture(scope="session")
def cli_cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("xdg_cache")


def map_args(data: Path, out: Path, ck: dict[str, Path], *extra: str) -> list[str]:
    """``irujax map`` arguments with the tiny checkpoints and the small grid."""
    return ["map", str(data), "--out", str(out), "--camera-model", str(ck["camera"]),
            "--bev-model", str(ck["bev"]), "--origin", "39.79,116.49", *GRID_FLAGS, *extra]


def cli_env(cache: Path) -> dict[str, str]:
    env = dict(os.environ, XDG_CACHE_HOME=str(cache), PYTHONUNBUFFERED="1")
    env.pop("IRUJAX_COMPILATION_CACHE", None)  # a user's setting would move the cache out
    return env


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_cli(args: list[str], cache: Path, cwd: Path | None = None) -> subprocess.Popen:
    """``python -m irujax ARGS`` in a fresh process (fresh JAX and Warp state)."""
    # a test run started with SIGINT ignored (nohup, a background job of a non-interactive
    # shell) passes that on, and irujax rightly keeps it ignored: undo it for the child
    # (only then: preexec_fn forces a fork, which JAX warns about)
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    return subprocess.Popen([sys.executable, "-m", "irujax", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=cli_env(cache),
                            preexec_fn=_default_sigint if ignored else None)


def run_cli(args: list[str], cache: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    p = start_cli(args, cache)
    out, err = p.communicate(timeout=timeout)
    return subprocess.CompletedProcess(p.args, p.returncode, out.decode(), err.decode())


def snapshot(top: Path) -> dict[str, tuple]:
    """Every entry under ``top`` (``top`` itself as ``"."``): links by target, files by mode,
    size and SHA-256, directories by mode."""
    out: dict[str, tuple] = {}
    if not os.path.lexists(top):
        return out
    entries = [top] + sorted(top.rglob("*")) if top.is_dir() and not top.is_symlink() else [top]
    for p in entries:
        rel = "." if p == top else str(p.relative_to(top))
        st = p.lstat()
        if p.is_symlink():
            out[rel] = ("link", os.readlink(p))
        elif p.is_dir():
            out[rel] = ("dir", st.st_mode)
        else:
            data = p.read_bytes()
            out[rel] = ("file", st.st_mode, len(data), hashlib.sha256(data).hexdigest())
    return out


@pytest.fixture(scope="session")
def reference_run(long_dataset, tiny_checkpoints, cli_cache, tmp_path_factory) -> Path:
    """The session's first ``irujax map`` subprocess (so its compilation cache is cold): the
    16-frame dataset mapped with the tiny checkpoints. Every later subprocess test depends
    on it and finds a warm cache."""
    assert not any(cli_cache.rglob("*")), "the reference run must start with an empty cache"
    out = tmp_path_factory.mktemp("reference") / "out"
    r = run_cli(map_args(long_dataset, out, tiny_checkpoints), cli_cache)
    assert r.returncode == 0, r.stderr
    assert any((cli_cache / "irujax" / "jax-cc").iterdir())  # it filled the cache
    return out


@pytest.fixture(scope="session")
def warm_cache(reference_run, cli_cache) -> Path:
    """``cli_cache`` after the reference run filled it (use this, not ``cli_cache``)."""
    return cli_cache
