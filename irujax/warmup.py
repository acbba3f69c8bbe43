"""Compiles ``irujax map``'s programs ahead of a run, into the persistent compilation cache.

A fresh process otherwise spends most of a short ``irujax map`` compiling (``irujax.runtime``
explains the cache). What ``map_chunks`` compiles depends on static shapes only:

- ``chunk_update``, once per chunk shape: frame slots ``B`` (``reader.frame_slots``: the chunk
  size, and the powers of two below it for a short last chunk) x point capacity ``N`` (the
  chunk's largest cloud rounded up to ``point_bucket``) x modality (the camera network runs
  inside it, on images at its class map's size, ``pipeline.camera_image_size``);
- ``finish``, once per modality (the grid and the BEV network fix its shapes);
- ``denoise_and_cluster``, once per labelled-point capacity (``pipeline.labelled_capacity``:
  a power of two, 4096 at the default config unless a class labels more cells);
- a few dozen small programs of the host-side glue, the same for every run.

``chunk_shapes`` lists the chunk shapes a sequence will need (its point clouds read, its
images not), or those of given cloud sizes; ``warm`` compiles them with zero-filled inputs of
those shapes: one real run of the smallest chunk through ``map_chunks`` (which compiles
``finish``, the smallest ``denoise_and_cluster`` and the glue exactly as a map does),
``lower().compile()`` of every other chunk shape (compiled without running), and a run of
``denoise_and_cluster`` on that empty grid at each other labelled capacity. Each is traced as
a fresh ``irujax map`` process traces it (``restart_warp_call_ids``), so that its cache key is
the one that process will look up.
"""

import dataclasses
import logging
import time
from collections.abc import Callable, Iterable

import numpy as np

from irujax import pipeline, segment
from irujax.io.reader import frame_slots, iter_chunks
from irujax.timing import block
from irujax.types import FrameRecord

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True, order=True)
class ChunkShape:
    """The static shape of one chunk: ``frames`` slots of ``points`` capacity."""

    frames: int
    points: int


def slot_counts(chunk_size: int) -> list[int]:
    """Every frame-slot count a chunk of ``chunk_size`` can have (``reader.frame_slots``)."""
    return sorted({frame_slots(f, chunk_size) for f in range(1, chunk_size + 1)})


def capacity(points: int, point_bucket: int) -> int:
    """The point capacity of a chunk whose largest cloud has ``points`` points (as
    ``reader.assemble_chunk`` pads it)."""
    return max(point_bucket, -(-int(points) // point_bucket) * point_bucket)


def shapes_for_points(point_counts: Iterable[int], cfg: pipeline.PipelineConfig) -> list[ChunkShape]:
    """Every chunk shape of clouds of ``point_counts`` points: each capacity at every slot
    count (whatever the number of frames a sequence has)."""
    caps = sorted({capacity(n, cfg.point_bucket) for n in point_counts})
    return [ChunkShape(b, n) for n in caps for b in slot_counts(cfg.chunk_size)]


def shapes_for_records(records: Iterable[FrameRecord], cfg: pipeline.PipelineConfig,
                       workers: int | None = None) -> list[ChunkShape]:  # fmt: skip
    """The chunk shapes ``irujax map`` will run on ``records`` (one sequence's frames the
    modality uses, in time order): their point clouds are read, as the map reads them, their
    images are not. Unreadable clouds are left out as the map leaves them out."""
    lidar = [r for r in records if r.pointcloud_path is not None]
    chunks = iter_chunks(lidar, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                         image_size=None, load_images=False, workers=workers)  # fmt: skip
    return sorted({ChunkShape(int(c.points.shape[0]), int(c.points.shape[1])) for c, _ in chunks})


def zero_chunk(shape: ChunkShape, image_size: tuple[int, int] | None) -> pipeline.Chunk:
    """A chunk of ``shape`` holding no frame (every point invalid, no image), with the dtypes
    of ``reader.assemble_chunk``; ``image_size`` None: the LiDAR modality's 1 x 1
    placeholder images."""
    b, n = shape.frames, shape.points
    w, h = image_size if image_size is not None else (1, 1)
    return pipeline.Chunk(
        points=np.zeros((b, n, 3), np.float32),
        intensity=np.zeros((b, n), np.float32),
        valid=np.zeros((b, n), bool),
        images=np.zeros((b, h, w, 3), np.uint8),
        has_image=np.zeros(b, bool),
        P=np.zeros((b, 3, 4), np.float32),
    )


def restart_warp_call_ids() -> int:
    """Numbers the next traces of the Warp ``jax_callable``s (``kernels.neighbors``) from 0
    again, as in a fresh process; returns how many callables were reset.

    Warp writes a per-callable trace counter (``call_id``) into each FFI call of a program,
    so the program's HLO, and with it its key in the compilation cache, depends on how many
    traces of that callable came before it in the process. ``irujax map`` traces SOR +
    clustering once per process (its only ``jax_callable`` program on the CPU): its calls are
    numbered from 0. Warming several programs in one process must number each the same way,
    or the next process misses them. The counter indexes the static inputs stored for each
    call; a reset overwrites those of earlier traces, which is safe here because every warmed
    program of one config stores the same ones, and the warm-up runs nothing traced before a
    reset afterwards.
    """
    from kernels import neighbors

    n = 0
    for fn in (neighbors.knn_mean_distance, neighbors.connected_components):
        if isinstance(getattr(fn, "call_id", None), int):
            fn.call_id = 0
            n += 1
    return n


@dataclasses.dataclass(frozen=True)
class Compiled:
    """One program ``warm`` compiled (or found in the cache), and how long that took."""

    program: str
    modality: str
    shape: str
    seconds: float


def warm(
    cfg: pipeline.PipelineConfig,
    camera: segment.SegNet | None,
    bev_net: segment.SegNet | None,
    shapes: Iterable[ChunkShape],
    *,
    labelled_capacities: Iterable[int] = (),
    progress: Callable[[str], None] | None = None,
) -> list[Compiled]:
    """Compiles the programs ``pipeline.map_chunks`` runs for chunks of ``shapes`` under
    ``cfg`` (its modality and fusion method), with the networks it uses, plus
    ``denoise_and_cluster`` at each of ``labelled_capacities``. What is compiled goes into
    the persistent compilation cache when it is on (``irujax.runtime``). Returns what was
    compiled, in order.
    """
    cfg = pipeline._program_config(cfg)
    camera = camera if cfg.uses_camera else None
    bev_net = bev_net if cfg.uses_lidar else None
    size = pipeline.camera_image_size(cfg, camera)
    shapes = sorted(set(shapes))
    if not shapes:
        return []
    done: list[Compiled] = []

    def step(program: str, shape: str, fn: Callable[[], object]) -> None:
        if progress is not None:
            progress(f"{cfg.modality} {program} {shape}")
        t = time.perf_counter()
        restart_warp_call_ids()
        fn()
        done.append(Compiled(program, cfg.modality, shape, time.perf_counter() - t))

    def label(s: ChunkShape) -> str:
        return f"{s.frames} frames x {s.points} points"

    # the smallest chunk mapped for real: map_chunks' own programs and host glue, as a map
    first = min(shapes, key=lambda s: (s.frames * s.points, s))
    result: list[pipeline.MapResult] = []
    # irujax map hands the camera's image-only frames over as a second stream (empty or not)
    ipm = (lambda: iter(())) if camera is not None else None
    step("map_chunks", label(first), lambda: result.append(pipeline.map_chunks(
        [(zero_chunk(first, size), 1)], cfg=cfg, camera=camera, bev_net=bev_net,
        ipm_chunks=ipm)))
    state = pipeline.initial_state(cfg)
    for s in shapes:
        if s == first:
            continue
        step("chunk_update", label(s), lambda s=s: pipeline.chunk_update_program.compile(
            state, zero_chunk(s, size), camera, cfg=cfg))
    labels = result[0].labels
    ran = pipeline.labelled_capacity(np.asarray(labels.counts), cfg)
    for c in sorted(set(labelled_capacities) - {ran}):
        step("denoise_and_cluster", f"{c} labelled points", lambda c=c: block(
            pipeline.denoise_and_cluster_jit(labels, capacity=c, cfg=cfg)))
    return done
