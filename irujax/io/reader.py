"""Prefetching frame reader: decodes JPEG + PCD in worker threads while the device computes.

``iter_chunks`` reads the records of a sequence with a thread pool (Pillow's JPEG decoder and
the LZF decompression of binary_compressed PCDs release the GIL), keeps a bounded number of
frames in flight, and assembles fixed-shape ``pipeline.Chunk``s: points padded to a bucketed
capacity with a validity mask, a short last chunk padded to a power-of-two number of frames
(``frame_slots``), images resized on the host to the camera network's input
size, and the projection matrix of each frame scaled to that size. Frames whose files are
missing or unreadable are skipped and counted (``ReadStats``); a sensor that is missing in a
frame (no image, or no point cloud) leaves that frame to the other sensor.

With ``defer``, a frame whose point cloud cannot be read but which has an image is not put in
a chunk (nor is its image decoded): its record goes to ``defer``, so that the caller can map
the image with the image-only frames (inverse perspective mapping, ``irujax.mapping``).
"""

import concurrent.futures
import dataclasses
import logging
import os
from collections import deque
from collections.abc import Callable, Iterator, Sequence

import numpy as np
from PIL import Image

from irujax import io
from irujax.errors import IrujaxError
from irujax.io.pairing import UNPAIRED_IMAGE, UNPAIRED_POINTCLOUD, unpaired_sensor
from irujax.pipeline import Chunk
from irujax.types import Frame, FrameRecord

log = logging.getLogger(__name__)


@dataclasses.dataclass
class ReadStats:
    """What reading did: frames read, frames or sensors skipped, oddities repaired (with
    reasons, one line each: dropped NaN rows, grayscale images, ...).

    Attributes:
      frames: frames that went into chunks (with at least one sensor read).
      without_image: of those, frames without an image (only counted when images are read).
      without_points: of those, frames without a point cloud.
      unpaired_pointclouds: of those, records of a point cloud that no image paired with.
      unpaired_images: of those, records of an image that no point cloud paired with.
      deferred: frames handed to ``defer`` (point cloud unreadable, image not yet read).
      skipped: one line per unreadable file.
      repaired: one line per repair made while reading.
    """

    frames: int = 0
    without_image: int = 0
    without_points: int = 0
    unpaired_pointclouds: int = 0
    unpaired_images: int = 0
    deferred: int = 0
    skipped: list[str] = dataclasses.field(default_factory=list)
    repaired: list[str] = dataclasses.field(default_factory=list)

    def add(self, other: "ReadStats") -> "ReadStats":
        """The counts of both (lists concatenated); e.g. of two passes over one sequence."""
        return ReadStats(**{
            f.name: getattr(self, f.name) + getattr(other, f.name)
            for f in dataclasses.fields(self)
        })  # fmt: skip


def _bucket(n: int, multiple: int) -> int:
    return max(multiple, -(-n // multiple) * multiple)


def frame_slots(frames: int, chunk_size: int) -> int:
    """Frame slots of a chunk holding ``frames`` real frames: the next power of two, at most
    ``chunk_size``. A short chunk (a sequence's last, or a 1-frame map) thus runs a program
    of about its own size instead of ``chunk_size`` frames, at the cost of at most
    ``log2(chunk_size) + 1`` compiled shapes (cached across runs like the rest)."""
    if not 0 < frames <= chunk_size:
        raise ValueError(f"expected 1..{chunk_size} frames, got {frames}")
    return min(chunk_size, 1 << (frames - 1).bit_length())


def _load(
    record: FrameRecord, size: tuple[int, int] | None, load_images: bool = True,
    defer: bool = False,
) -> tuple[Frame | None, list[str], list[str], bool]:
    """Loads one frame, tolerating a broken sensor: returns what could be read, the problems
    (unreadable files), the notes of repairs made while reading, and whether the frame is
    deferred (``defer``: its point cloud could not be read, its image is left unread)."""
    problems: list[str] = []
    notes: list[str] = []
    points = intensity = image = None
    if record.pointcloud_path is not None:
        try:
            pc = io.read_pcd(record.pointcloud_path)
            notes.extend(pc.warnings)
            points, intensity = pc.points, pc.intensity
            if len(points) == 0:
                problems.append(f"{record.pointcloud_path}: no points")
                points = intensity = None
        except IrujaxError as e:
            problems.append(str(e))
        if points is None and defer and load_images and record.image_path is not None:
            return None, problems, notes, True
    if record.image_path is not None and load_images:
        try:
            image = io.read_image(record.image_path, expected_size=record.calibration.image_size,
                                  notes=notes)  # fmt: skip
            if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
                image = np.asarray(
                    Image.fromarray(image).resize(size, Image.Resampling.BILINEAR, reducing_gap=2.0)
                )
        except IrujaxError as e:
            problems.append(str(e))
    if points is None and (image is None or not load_images):
        return None, problems, notes, False
    frame = Frame(record=record, points=points, intensity=intensity, image=image)
    return frame, problems, notes, False


def default_workers() -> int:
    """Decoding threads when none are asked for: one per core, at least 4 (JPEG and PCD
    decoding release the GIL, and a thread waiting on the disk costs nothing), at most 16."""
    return max(4, min(16, os.cpu_count() or 1))


def iter_chunks(
    records: Sequence[FrameRecord],
    *,
    chunk_size: int,
    point_bucket: int,
    image_size: tuple[int, int] | None,
    workers: int | None = None,
    stats: ReadStats | None = None,
    load_images: bool = True,
    defer: Callable[[FrameRecord], None] | None = None,
) -> Iterator[tuple[Chunk, int]]:
    """Yields ``(chunk, real_frames)`` over ``records`` in order.

    Args:
      records: the frames to read, in time order.
      chunk_size: frames per chunk; a short last chunk is padded with empty frames to
        ``frame_slots`` (the next power of two, at most ``chunk_size``).
      point_bucket: point capacity is the chunk's largest cloud rounded up to a multiple.
      image_size: (width, height) to resize images to (the camera class map's size,
        ``irujax.pipeline.camera_image_size``), or None to keep the calibrated size.
      workers: decoding threads (default ``default_workers()``).
      stats: filled with what was read and skipped.
      load_images: False skips decoding images (the LiDAR modality needs none); chunks then
        carry 1 x 1 placeholder images.
      defer: called with the record of each frame whose point cloud could not be read but
        which has an image (only when images are loaded); that frame is not chunked and its
        image not decoded (its unreadable cloud is in ``stats.skipped`` all the same).
    """
    stats = stats if stats is not None else ReadStats()
    workers = default_workers() if workers is None else workers
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, workers))
    pending: deque = deque()
    it = iter(records)
    lookahead = max(2 * chunk_size, workers)

    def fill():
        while len(pending) < lookahead:
            try:
                rec = next(it)
            except StopIteration:
                return
            pending.append((rec, pool.submit(_load, rec, image_size, load_images,
                                             defer is not None)))

    try:
        fill()
        while pending:
            frames: list[Frame] = []
            while pending and len(frames) < chunk_size:
                rec, future = pending.popleft()
                frame, problems, notes, deferred = future.result()
                fill()
                for p in problems:
                    log.warning("skipped: %s", p)
                    stats.skipped.append(p)
                for n in notes:
                    log.info("repaired: %s", n)
                    stats.repaired.append(n)
                if deferred:
                    stats.deferred += 1
                    defer(rec)
                if frame is None:
                    continue
                frames.append(frame)
            if frames:
                kinds = [unpaired_sensor(f.record) for f in frames]
                stats.frames += len(frames)
                stats.without_image += sum(f.image is None for f in frames) if load_images else 0
                stats.without_points += sum(f.points is None for f in frames)
                stats.unpaired_pointclouds += kinds.count(UNPAIRED_POINTCLOUD)
                stats.unpaired_images += kinds.count(UNPAIRED_IMAGE)
                yield assemble_chunk(frames, chunk_size=chunk_size, point_bucket=point_bucket,
                                     image_size=image_size if load_images else (1, 1)), len(frames)  # fmt: skip
    finally:
        for _, f in pending:
            f.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


def assemble_chunk(
    frames: Sequence[Frame],
    *,
    chunk_size: int,
    point_bucket: int,
    image_size: tuple[int, int] | None,
) -> Chunk:
    """Pads ``frames`` (at most ``chunk_size``) into one fixed-shape ``Chunk`` of
    ``frame_slots(len(frames), chunk_size)`` frames."""
    slots = frame_slots(len(frames), chunk_size)
    n = max((len(f.points) for f in frames if f.points is not None), default=0)
    cap = _bucket(n, point_bucket)
    cal0 = frames[0].calibration
    w, h = image_size if image_size is not None else cal0.image_size
    points = np.zeros((slots, cap, 3), np.float32)
    intensity = np.zeros((slots, cap), np.float32)
    valid = np.zeros((slots, cap), bool)
    images = np.zeros((slots, h, w, 3), np.uint8)
    has_image = np.zeros(slots, bool)
    P = np.zeros((slots, 3, 4), np.float32)
    placeholder = (w, h) == (1, 1)
    for b, f in enumerate(frames):
        if f.points is not None:
            k = len(f.points)
            points[b, :k] = f.points
            intensity[b, :k] = f.intensity
            valid[b, :k] = True
        if f.image is not None and not placeholder:
            if f.image.shape[:2] != (h, w):
                raise ValueError(f"frame {f.frame_id}: image is {f.image.shape[1]}x{f.image.shape[0]}, "
                                 f"the chunk's size is {w}x{h}")  # fmt: skip
            images[b] = f.image
            has_image[b] = True
        P[b] = f.calibration.scaled(w, h).projection
    return Chunk(points, intensity, valid, images, has_image, P)
