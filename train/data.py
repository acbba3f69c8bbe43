"""Training and validation samples for the segmentation networks, cached on disk.

Sources (``DataConfig.source``):
- ``"sim"``: ``irujax.sim.training.camera_samples(shard, count, size)`` (camera frames and
  their label images at ``size`` = (width, height)) and ``bev_samples(shard, count, grid,
  frames)`` (``irujax.stages.bev.cell_stats`` of ``frames`` accumulated LiDAR frames and the label
  raster on ``grid``), one call per shard; the simulator draws every scene from
  ``irujax.sim.suite.training_seed``. Scene seeds of the 7 benchmark intersections are refused
  (checked for every scene a shard uses, not assumed).
- ``"synthetic"``: stripes on noise (thin "dividers", bars as "stop lines", zebra blocks as
  "crossings") drawn with NumPy; a trivially learnable stand-in for tests and smoke runs.

Every shard is cached as ``<cache>/<modality>-<source>-<digest>.npz``; the digest covers the
shard, count, size / grid / frames and a fingerprint of the generator's source code (all of
``irujax/sim/*.py``), so a changed simulator never serves stale samples. Arrays: camera
inputs (N, H, W, 3) uint8; BEV inputs (N, nx, ny, 3) float16, the per-cell statistics of
``irujax.stages.bev.cell_stats`` (mean intensity, point count clipped to 2048, mean height; the
trainer computes the network's input from them after augmentation); labels (N, H, W) uint8 class ids
(255 = ignored). With ``data.bev_ignore_empty`` the BEV labels of cells without a LiDAR return
are set to 255 as the split loads (``observed_labels``; the cache keeps every label).

Order: the trainer draws batch ``s`` as ``irujax.training.steps.batch_indices(n, batch_size,
seed, s)``, a pure function of its arguments (an epoch-wise permutation drawn from ``(seed,
epoch)``), so the data position of a run is its step.
"""

import dataclasses
import hashlib
import inspect
import io
import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from irujax.atomic import write_bytes
from irujax.errors import MissingDataError
from irujax.types import GridSpec
from irujax.training.losses import IGNORE

log = logging.getLogger(__name__)

SPLITS = ("train", "val")
_MAX_STORED_COUNT = 2048  # BEV point counts are stored clipped here (float16 is exact below)


class SampleArrays(NamedTuple):
    """Samples of one split: ``inputs`` (N, H, W, C) and ``labels`` (N, H, W) uint8."""

    inputs: np.ndarray
    labels: np.ndarray

    def __len__(self) -> int:
        return int(self.labels.shape[0])


# --------------------------------------------------------------------------------------------
# Synthetic source: stripes on noise
# --------------------------------------------------------------------------------------------


def _draw_markings(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """(h, w) uint8 label raster: a zebra block, a stop bar and thin dividers."""
    lab = np.zeros((h, w), np.uint8)
    rows, cols = np.mgrid[0:h, 0:w]
    # crossing: a block of vertical stripes
    r0 = int(rng.integers(0, max(1, h // 2)))
    r1 = min(h, r0 + max(3, h // 5))
    period = max(4, w // 10)
    phase = int(rng.integers(0, period))
    zebra = ((cols + phase) % period) < period // 2
    lab[r0:r1][zebra[r0:r1]] = 3
    # stop line: a horizontal bar below the crossing
    b0 = min(h - 1, r1 + max(1, h // 16))
    b1 = min(h, b0 + max(2, h // 20))
    c0, c1 = sorted(rng.integers(0, w, 2))
    lab[b0:b1, c0:max(c1, c0 + w // 4)] = 2
    # dividers: thin slanted lines below the bar
    for _ in range(int(rng.integers(1, 4))):
        x0 = rng.uniform(0, w)
        slope = rng.uniform(-0.6, 0.6)
        width = max(1.0, w / 60)
        line = (np.abs(cols - (x0 + slope * (rows - b1))) < width) & (rows >= b1 + 1)
        lab[line & (lab == 0)] = 1
    return lab


def synthetic_camera_samples(seed: int, count: int, size: tuple[int, int]
                             ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` (image uint8 (h, w, 3), label uint8 (h, w)) pairs at ``size`` = (w, h)."""
    w, h = size
    rng = np.random.default_rng([seed, 7])
    imgs, labs = [], []
    colour = {0: (0.30, 0.30, 0.32), 1: (0.90, 0.90, 0.88), 2: (0.92, 0.85, 0.30),
              3: (0.85, 0.85, 0.85)}
    for _ in range(count):
        lab = _draw_markings(rng, h, w)
        img = np.zeros((h, w, 3), np.float32)
        for k, c in colour.items():
            img[lab == k] = c
        img *= rng.uniform(0.6, 1.3)
        img += rng.normal(0.0, 0.08, img.shape)
        imgs.append(np.clip(img * 255.0, 0, 255).astype(np.uint8))
        labs.append(lab)
    return np.stack(imgs), np.stack(labs)


def synthetic_bev_samples(seed: int, count: int, grid: GridSpec, frames: int
                          ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` (cell stats float32 (nx, ny, 3), label uint8 (nx, ny)) pairs in the layout of
    ``irujax.stages.bev.cell_stats`` (mean intensity, point count, mean height): paint bright,
    asphalt dark, occupancy falling with x like a roadside LiDAR's (more ``frames``,
    denser), a flat ground 1.7 m below the sensor."""
    rng = np.random.default_rng([seed, 11])
    bevs, labs = [], []
    for _ in range(count):
        lab = _draw_markings(rng, grid.nx, grid.ny)
        p = 1.0 - np.exp(-frames * 0.2 * np.exp(-3.0 * np.arange(grid.nx) / grid.nx))[:, None]
        occ = rng.uniform(size=(grid.nx, grid.ny)) < p
        inten = np.where(lab > 0, 0.7, 0.15) + rng.normal(0.0, 0.05, lab.shape)
        inten = np.where(occ, np.clip(inten, 0.0, 1.0), 0.0)
        count = occ * rng.integers(1, frames + 1, lab.shape)
        z = np.where(occ, -1.7 + rng.normal(0.0, 0.01, lab.shape), 0.0)
        bevs.append(np.stack([inten, count, z], -1).astype(np.float32))
        labs.append(lab)
    return np.stack(bevs), np.stack(labs)


# --------------------------------------------------------------------------------------------
# Simulator source
# --------------------------------------------------------------------------------------------


def _benchmark_seeds() -> set[int]:
    from irujax.sim import suite

    bench = suite.BENCHMARK
    items = bench.values() if isinstance(bench, dict) else bench
    seeds = set()
    for item in items:
        seed = item if isinstance(item, int) else getattr(item, "seed", None)
        if seed is None and isinstance(item, dict):
            seed = item.get("seed")
        if seed is None:
            raise RuntimeError(f"cannot read the seed of benchmark entry {item!r}")
        seeds.add(int(seed))
    return seeds


def shards(cfg, split: str) -> list[int]:
    """Shard indices of ``split`` ("train" or "val") (the generator's seeds)."""
    d = cfg.data
    if split == "train":
        return list(range(d.train_shards))
    return list(range(d.val_first, d.val_first + d.val_shards))


def shard_scene_seeds(cfg, shard: int, count: int) -> list[int]:
    """Scene seeds the simulator uses for ``count`` samples of ``shard`` (the documented rule
    of ``irujax.sim.training``: ``training_seed(shard * 2**20 + j // views_per_scene)``), each
    checked against the benchmark's seeds: a RuntimeError if one coincides (a training run
    must never see a benchmark intersection)."""
    from irujax.sim import suite

    d = cfg.data
    views = d.camera_views_per_scene if cfg.modality == "camera" else d.bev_views_per_scene
    seeds = [int(suite.training_seed(shard * 2**20 + k)) for k in range(-(-count // views))]
    clash = sorted(set(seeds) & _benchmark_seeds())
    if clash:
        raise RuntimeError(f"shard {shard}: scene seeds {clash} are benchmark intersections; "
                           f"refusing to train on them")
    return seeds


def _as_arrays(result: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``(inputs, labels)`` arrays from the generator's result (checked)."""
    if not (isinstance(result, tuple) and len(result) == 2):
        raise RuntimeError(f"{what} returned {type(result).__name__}, expected (inputs, labels)")
    return np.asarray(result[0]), np.asarray(result[1])


def _generator(cfg) -> tuple[Callable[[int, int], tuple[np.ndarray, np.ndarray]], str]:
    """(shard, count) -> (inputs, labels) for ``cfg``, and a fingerprint of its code."""
    d = cfg.data
    if d.source == "synthetic":
        fn = synthetic_camera_samples if cfg.modality == "camera" else synthetic_bev_samples
        code = inspect.getsource(_draw_markings) + inspect.getsource(fn)
        if cfg.modality == "camera":
            return (lambda shard, n: fn(shard, n, (d.image_width, d.image_height))), code
        return (lambda shard, n: fn(shard, n, d.grid, d.frames_of(shard))), code
    try:
        from irujax.sim import training
    except ImportError as e:
        raise MissingDataError(f"the simulator's training-sample module is not available "
                               f"({e}); use --set data.source=synthetic for a smoke run",
                               field="data.source") from None
    sim_dir = Path(training.__file__).parent
    code = "".join(p.read_text() for p in sorted(sim_dir.glob("*.py")))
    if cfg.modality == "camera":
        def camera(shard, n):
            shard_scene_seeds(cfg, shard, n)
            return _as_arrays(training.camera_samples(
                shard, n, (d.image_width, d.image_height), supersample=d.camera_supersample,
                views_per_scene=d.camera_views_per_scene), "camera_samples")
        return camera, code

    def bev(shard, n):
        shard_scene_seeds(cfg, shard, n)
        return _as_arrays(training.bev_samples(shard, n, d.grid, d.frames_of(shard),
                                               views_per_scene=d.bev_views_per_scene),
                          "bev_samples")
    return bev, code


def _check(inputs: np.ndarray, labels: np.ndarray, cfg, shard: int) -> tuple[np.ndarray,
                                                                           np.ndarray]:
    d = cfg.data
    hw = ((d.image_height, d.image_width) if cfg.modality == "camera"
          else (d.grid.nx, d.grid.ny))
    c = 3  # RGB, or irujax.stages.bev.cell_stats (mean intensity, count, mean height)
    if inputs.shape[1:] != (*hw, c) or labels.shape[1:] != hw or len(inputs) != len(labels):
        raise RuntimeError(f"shard {shard}: generator returned inputs {inputs.shape} and labels "
                           f"{labels.shape}; expected (n, {hw[0]}, {hw[1]}, {c}) and "
                           f"(n, {hw[0]}, {hw[1]})")
    labels = np.asarray(labels)
    bad = (labels > 3) & (labels != 255)
    if bad.any():
        raise RuntimeError(f"shard {shard}: label values {np.unique(labels[bad])[:5]} are not "
                           f"class ids 0-3 or 255")
    if cfg.modality == "camera":
        if inputs.dtype != np.uint8:
            raise RuntimeError(f"shard {shard}: camera images must be uint8, got {inputs.dtype}")
        return inputs, labels.astype(np.uint8)
    stats = np.asarray(inputs, np.float32).copy()
    stats[..., 1] = np.minimum(stats[..., 1], _MAX_STORED_COUNT)  # float16 counts exactly
    return stats.astype(np.float16), labels.astype(np.uint8)


def _shard_key(cfg, shard: int, count: int, code: str) -> str:
    d = cfg.data
    desc = {"modality": cfg.modality, "source": d.source, "shard": shard, "count": count,
            "code": hashlib.sha1(code.encode()).hexdigest()}
    if cfg.modality == "camera":
        desc.update(size=[d.image_width, d.image_height], views=d.camera_views_per_scene,
                    supersample=d.camera_supersample)
    else:
        desc.update(grid=dataclasses.asdict(d.grid), frames=d.frames_of(shard),
                    views=d.bev_views_per_scene, stored="cell_stats")
    digest = hashlib.sha1(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:16]
    return f"{cfg.modality}-{d.source}-{digest}"


def _write_shard(cfg, shard: int, count: int, path: Path) -> bool:
    """Generates shard ``shard`` (``count`` samples) and writes it to ``path`` atomically,
    unless another process has claimed it (returns False then; see ``_claim``)."""
    if path.is_file():
        return True
    claim = _claim(path)
    if claim is None:
        return False
    if path.is_file():  # written (and its claim released) between the two checks
        claim.unlink(missing_ok=True)
        return True
    try:
        gen, _ = _generator(cfg)
        x, y = _check(*gen(shard, count), cfg, shard)
        buf = io.BytesIO()
        np.savez(buf, inputs=x, labels=y)
        write_bytes(path, buf.getvalue())
    finally:
        claim.unlink(missing_ok=True)
    return True


def _claim(path: Path) -> "Path | None":
    """Claims the generation of the shard at ``path`` for this process: creates
    ``<path>.claim`` exclusively, holding this host's name and process id (several
    generators sharing a cache directory, on one host or a shared disk, then never generate
    the same shard twice). None when another live process holds the claim; a claim left by
    a process of this host that no longer runs (killed, out of memory) is taken over."""
    import os
    import socket

    claim = path.with_name(path.name + ".claim")
    for _ in range(2):
        try:
            fd = os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if not claim_is_stale(claim):
                return None
            log.warning("taking over %s: the process that claimed it is gone", claim)
            claim.unlink(missing_ok=True)
            continue
        os.write(fd, f"{socket.gethostname()} {os.getpid()}\n".encode())
        os.close(fd)
        return claim
    return None


def claim_is_stale(claim: Path) -> bool:
    """True for a claim written by a process of this host that is no longer running. A claim
    of another host, an empty one (being written) or an unreadable one is never stale: its
    owner may still be at work."""
    import os
    import socket

    try:
        host, pid = claim.read_text().split()
        pid = int(pid)
    except (OSError, ValueError):
        return False
    if host != socket.gethostname() or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def _wait_for(cfg, shard: int, count: int, path: Path, timeout_s: float = 3600.0) -> None:
    """Waits for a shard another process claimed; generates it here if that claim goes away
    without the shard appearing (the other process failed or was stopped)."""
    t0 = time.monotonic()
    while not path.is_file():
        claim = path.with_name(path.name + ".claim")
        if (not claim.exists() or claim_is_stale(claim)) and _write_shard(cfg, shard, count,
                                                                          path):
            return
        if time.monotonic() - t0 > timeout_s:
            raise RuntimeError(f"shard {shard}: claimed by another process and not written "
                               f"within {timeout_s:.0f} s ({path}.claim)")
        time.sleep(1.0)


def _worker_init() -> None:
    """A generator process: JAX on the host CPU only (the parent keeps the accelerator), one
    BLAS/XLA thread (the processes are the parallelism)."""
    import os
    import sys

    os.environ["JAX_PLATFORMS"] = "cpu"
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_cpu_multi_thread_eigen=false").strip()
    if "jax" in sys.modules:  # imported with the main module: its platform is read already
        sys.modules["jax"].config.update("jax_platforms", "cpu")
    from irujax.runtime import enable_compilation_cache

    enable_compilation_cache()  # the simulator's programs compile once for all the workers


def _device_worker_init() -> None:
    """A generator process that keeps JAX's default device (the renderer runs on the
    accelerator; many such processes share it, so none preallocates its memory)."""
    import os

    os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
    from irujax.runtime import enable_compilation_cache

    enable_compilation_cache()


def _generate_missing(cfg, missing: list[tuple[int, Path]], count: int,
                      done: Callable[[], None]) -> None:
    """Writes the shards of ``missing`` ((shard, path) pairs), ``cfg.data.workers`` at once
    in spawned CPU processes (or here, when one worker, one shard and no device workers),
    plus ``cfg.data.device_workers`` spawned processes on the default device. Shards that
    another process sharing the cache directory has claimed are waited for instead."""
    workers = min(cfg.data.workers, len(missing))
    device_workers = min(cfg.data.device_workers, len(missing))
    if workers > 1 or device_workers:
        pools = [(workers, _worker_init)] + ([(device_workers, _device_worker_init)]
                                             if device_workers else [])
        deferred = _generate_in_pools(cfg, missing, count, done, pools)
    else:
        deferred = []
        for shard, path in missing:
            log.info("generating %s shard %d (%d samples)", cfg.modality, shard, count)
            if _write_shard(cfg, shard, count, path):
                done()
            else:
                deferred.append((shard, path))
    for shard, path in deferred:
        log.info("waiting for %s shard %d (claimed by another process)", cfg.modality, shard)
        _wait_for(cfg, shard, count, path)
        done()


def _generate_in_pools(cfg, missing: list[tuple[int, Path]], count: int,
                       done: Callable[[], None], pools: list[tuple[int, Callable[[], None]]]
                       ) -> list[tuple[int, Path]]:  # fmt: skip
    """Offers every missing shard, in order, to each pool of spawned processes (``(processes,
    initializer)`` pairs). The first process to claim a shard writes it; another pool's task
    for it finds it claimed or written, so each shard is generated once, by whichever pool is
    free first, and ``done`` is called once per shard written here. Returns the shards that
    processes outside these pools had claimed, to be waited for."""
    import concurrent.futures
    import contextlib
    import multiprocessing

    log.info("generating %d %s shards in %s processes", len(missing), cfg.modality,
             " + ".join(str(n) for n, _ in pools))
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that holds JAX threads
    counted: set[int] = set()
    deferred: dict[int, Path] = {}
    with contextlib.ExitStack() as stack:
        executors = [stack.enter_context(concurrent.futures.ProcessPoolExecutor(
            n, mp_context=ctx, initializer=init)) for n, init in pools]
        futures = {ex.submit(_write_shard, cfg, shard, count, path): (shard, path)
                   for shard, path in missing for ex in executors}
        try:
            for f in concurrent.futures.as_completed(futures):
                shard, path = futures[f]
                if f.result() and path.is_file():  # a failed shard raises here
                    if shard not in counted:
                        counted.add(shard)
                        done()
                    deferred.pop(shard, None)
                elif shard not in counted:
                    deferred[shard] = path
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return sorted(deferred.items())


def _prepare(cfg, split: str, cache_dir: str | Path,
             progress: Callable[[int, int], None] | None):
    """Generates the missing shards of ``split``; returns their paths, the generated ones and
    the progress tick for the shards still to be read."""
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {SPLITS}, got {split!r}")
    count = cfg.data.samples_per_shard if split == "train" else cfg.data.val_samples_per_shard
    ids = shards(cfg, split)
    _, code = _generator(cfg)
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    paths = [cache / f"{_shard_key(cfg, shard, count, code)}.npz" for shard in ids]
    missing = [(shard, path) for shard, path in zip(ids, paths) if not path.is_file()]
    done = [0]

    def tick() -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0], len(ids))

    if missing:
        if cfg.data.source == "sim":
            for shard, _ in missing:  # refuse a benchmark scene before any work starts
                shard_scene_seeds(cfg, shard, count)
        _generate_missing(cfg, missing, count, tick)
    return paths, {path for _, path in missing}, tick


def prepare_split(cfg, split: str, cache_dir: str | Path, *,
                  progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """Generates the missing shards of ``split`` into ``cache_dir`` without loading them
    (``python -m train.segnet --data-only``: samples made ahead of training, by several
    processes or hosts sharing the directory); returns the shard paths."""
    paths, _, _ = _prepare(cfg, split, cache_dir, progress)
    return paths


def load_split(cfg, split: str, cache_dir: str | Path, *,
               progress: Callable[[int, int], None] | None = None) -> SampleArrays:
    """All samples of ``split`` ("train" / "val"), generated once per shard and cached.

    Missing shards are generated first (``cfg.data.workers`` processes at once; every shard
    is a pure function of the config and its index, so the cache is the same however many
    worker processes wrote it), then all shards are read in order.

    Args:
      cfg: the ``SegNetConfig``.
      split: "train" or "val".
      cache_dir: where shard npz files live.
      progress: called ``progress(done_shards, total_shards)`` after each shard generated
        or read.
    """
    paths, generated, tick = _prepare(cfg, split, cache_dir, progress)
    ins, labs = [], []
    for path in paths:
        with np.load(path) as z:
            ins.append(z["inputs"])
            labs.append(z["labels"])
        if path not in generated:
            tick()
    inputs, labels = np.concatenate(ins), np.concatenate(labs)
    if cfg.modality == "bev" and cfg.data.bev_ignore_empty:
        labels = observed_labels(inputs, labels)
    return SampleArrays(inputs, labels)


def observed_labels(inputs: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """BEV labels with every cell that holds no LiDAR return (``cell_stats`` count, channel 1,
    zero) ignored: the mapping pipeline takes the BEV network's class only where there are
    returns."""
    return np.where(np.asarray(inputs)[..., 1] > 0, labels, IGNORE).astype(np.uint8)


def pad_batches(n: int, batch_size: int) -> Sequence[np.ndarray]:
    """Index batches covering ``range(n)`` in order; the last is padded with ``-1`` (the
    evaluator gives padded slots the ignore label) so every batch has ``batch_size``."""
    out = []
    for s in range(0, n, batch_size):
        idx = np.arange(s, min(n, s + batch_size))
        out.append(np.concatenate([idx, -np.ones(batch_size - len(idx), np.int64)]))
    return out
