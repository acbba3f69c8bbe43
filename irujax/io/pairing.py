"""Pairing camera images with LiDAR scans by nearest timestamp.

The camera (25 Hz) and the LiDAR (10 Hz) are not triggered together; a data_info entry lists
one image and one scan whose times differ by up to ~100 ms. Pairing re-matches
them one-to-one by nearest time within a tolerance (default 50 ms), per sequence:

1. every (image, scan) couple with ``|t_image - t_scan| <= tolerance`` is a candidate;
2. candidates are taken greedily by increasing ``|dt|`` (ties: earlier scan, then earlier
   image), skipping any whose image or scan is already used.

This is deterministic and, for monotone time series, keeps each pair as close as any
one-to-one matching can make its nearest couple. Images and scans left over are *unpaired*
(the report's ``dropped_*_ids``, named so since they used to be dropped): a sequence keeps
them as one-sensor frames (``irujax.io.dataset``), since the LiDAR branch needs no image and
the camera branch can map an image without a scan by inverse perspective mapping. Timestamps
are Python ints (microseconds); they never go through JAX, whose default int32/float32 would
overflow or round 16-digit values.

A sequence's records say which sensor a frame has by its timestamps (timed layouts list
both for every entry): a record of an unpaired scan has no image timestamp, one of an
unpaired image no LiDAR timestamp (``unpaired_sensor``); a paired record has both, and a
record of a layout without timestamps (DAIR-V2X-I, paired by entry) has neither.
"""

import bisect
from collections.abc import Sequence

from irujax.types import FrameRecord, PairingReport

UNPAIRED_POINTCLOUD = "pointcloud"
"""``unpaired_sensor`` of a record holding a point cloud that no image paired with."""
UNPAIRED_IMAGE = "image"
"""``unpaired_sensor`` of a record holding an image that no point cloud paired with."""


def tolerance_us_from_ms(tolerance_ms: float | int) -> int:
    """The tolerance in integer microseconds (``ValueError`` if negative or not finite)."""
    t = float(tolerance_ms)
    if not (t >= 0.0 and t < float("inf")):
        raise ValueError(f"tolerance must be a finite number >= 0 ms, got {tolerance_ms}")
    return int(round(t * 1000.0))


def pair_by_timestamp(
    images: Sequence[tuple[str, int]],
    pointclouds: Sequence[tuple[str, int]],
    *,
    tolerance_us: int,
) -> tuple[list[tuple[int, int]], PairingReport]:
    """Pairs images with point clouds one-to-one by nearest timestamp within a tolerance.

    Args:
      images: (frame id, image time in µs) of each image.
      pointclouds: (frame id, LiDAR time in µs) of each point cloud.
      tolerance_us: largest accepted ``|t_image - t_pointcloud|``.

    Returns:
      ``(pairs, report)``: ``pairs`` are (image index, point-cloud index) into the inputs,
      sorted by point-cloud time; the report's ``offsets_us`` (image minus LiDAR time) follow
      the same order.

    >>> pairs, rep = pair_by_timestamp([("a", 1_040_000), ("b", 1_140_000)],
    ...                                [("a", 1_000_000), ("b", 1_100_000)], tolerance_us=50_000)
    >>> pairs, rep.offsets_us
    ([(0, 0), (1, 1)], (40000, 40000))
    >>> pair_by_timestamp([("a", 0)], [("a", 90_000)], tolerance_us=50_000)[1].dropped_image_ids
    ('a',)
    """
    if tolerance_us < 0:
        raise ValueError(f"tolerance_us must be >= 0, got {tolerance_us}")
    order = sorted(range(len(pointclouds)), key=lambda j: (pointclouds[j][1], j))
    times = [pointclouds[j][1] for j in order]
    candidates: list[tuple[int, int, int, int, int]] = []
    for i, (_, t_img) in enumerate(images):
        lo = bisect.bisect_left(times, t_img - tolerance_us)
        hi = bisect.bisect_right(times, t_img + tolerance_us)
        for k in range(lo, hi):
            j = order[k]
            t_pc = pointclouds[j][1]
            candidates.append((abs(t_img - t_pc), t_pc, t_img, j, i))
    candidates.sort()
    used_img: set[int] = set()
    used_pc: set[int] = set()
    pairs: list[tuple[int, int]] = []
    for _, _, _, j, i in candidates:
        if i in used_img or j in used_pc:
            continue
        used_img.add(i)
        used_pc.add(j)
        pairs.append((i, j))
    pairs.sort(key=lambda p: (pointclouds[p[1]][1], p[1]))
    report = PairingReport(
        tolerance_us=int(tolerance_us),
        num_images=len(images),
        num_pointclouds=len(pointclouds),
        num_pairs=len(pairs),
        dropped_image_ids=tuple(
            sorted(images[i][0] for i in range(len(images)) if i not in used_img)),
        dropped_pointcloud_ids=tuple(
            sorted(pointclouds[j][0] for j in range(len(pointclouds)) if j not in used_pc)),
        offsets_us=tuple(int(images[i][1] - pointclouds[j][1]) for i, j in pairs),
    )
    return pairs, report


def closest_offset_us(images: Sequence[tuple[str, int]],
                      pointclouds: Sequence[tuple[str, int]]) -> int | None:
    """The smallest ``|t_image - t_pointcloud|`` over all couples (None if either is empty)."""
    times = sorted(t for _, t in pointclouds)
    best = None
    for _, t in images:
        k = bisect.bisect_left(times, t)
        for kk in (k - 1, k):
            if 0 <= kk < len(times):
                d = abs(t - times[kk])
                best = d if best is None else min(best, d)
    return best


def unpaired(num: int, used: set[int] | Sequence[int]) -> list[int]:
    """The indices in ``range(num)`` not in ``used`` (the sensor's frames left unpaired)."""
    used = set(used)
    return [k for k in range(num) if k not in used]


def unpaired_sensor(record: FrameRecord) -> str | None:
    """Which sensor an unpaired record holds: ``UNPAIRED_POINTCLOUD``, ``UNPAIRED_IMAGE``, or
    None for a paired record (module docstring: told by which timestamp is absent).

    >>> import dataclasses, numpy as np
    >>> from irujax.types import Calibration, FrameRecord
    >>> cal = Calibration(K=np.eye(3), image_size=(4, 3), T_cam_lidar=np.eye(4))
    >>> paired = FrameRecord("000001", "0000", "", None, None, 1_040_000, 1_000_000, cal)
    >>> scan = dataclasses.replace(paired, image_timestamp_us=None)
    >>> unpaired_sensor(paired), unpaired_sensor(scan)
    (None, 'pointcloud')
    """
    has_img = record.image_timestamp_us is not None
    has_pc = record.pointcloud_timestamp_us is not None
    if has_pc and not has_img:
        return UNPAIRED_POINTCLOUD
    if has_img and not has_pc:
        return UNPAIRED_IMAGE
    return None


def frame_time_us(record: FrameRecord) -> int | None:
    """The time a record is ordered by: its LiDAR time, else its image time (None untimed)."""
    if record.pointcloud_timestamp_us is not None:
        return record.pointcloud_timestamp_us
    return record.image_timestamp_us
