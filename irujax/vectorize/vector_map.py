"""Vectorization: labelled, denoised ground points -> vector map elements (the paper's last step).

Input: the ground points that the segmentation branches labelled, after result-level fusion and
statistical outlier removal; in practice one point per BEV grid cell (the cell's centroid) with
a class and optionally a support count (votes or frames). Output: a ``VectorMap`` in the same
frame with lane dividers and stop lines as polylines and crossings as polygons.

Per class, as the paper describes and made robust (``VectorizeParams`` holds every threshold):

1. **Clusters**: Euclidean clustering at ``eps`` = 0.5 m (connected components of the
   ``eps``-neighbour graph; SciPy on the host), or the dense stage's labels (``cluster_N``).
   Line points in clusters with fewer than ``min_cluster_size`` points or shorter than
   ``sparse_min_length`` (or unclustered) are clustered again at ``sparse_eps``: a marking that
   runs along the range is hit only on the LiDAR's rings, 0.4-0.9 m apart, and falls apart
   into fragments at 0.5 m. What is still smaller than ``min_cluster_size`` is noise.
   Crossings use every point (far away a zebra is a lattice of short ring fragments).
2. **Lane dividers**: each cluster becomes a piece: an orthogonal least-squares polyline along
   its principal axis (``lines.fit_polyline``: straight clusters give one TLS segment, bent
   ones a polyline). A cluster wider than ``line_max_width`` (e.g. two markings touching) is
   split at its median and re-clustered, a few times at most; pieces that are not elongated
   (``line_min_elongation``) are dropped as blobs. Pieces are joined end to end into chains
   (``lines.join_collinear``: a dashed divider becomes one chain, while parallel neighbours
   3-3.75 m apart never join), and each chain is refitted as one polyline over all its points,
   parametrised by arc length along the chain. A chain is split where a run of two or more
   dashes (strokes up to ``dash_max_length``; pieces closer than ``dash_min_gap`` are one
   stroke) meets a solid run (a divider that turns solid before the stop line is two
   elements, as in HD maps); runs of dashes are
   ``style="dashed"``, the rest ``"solid"``. A cluster whose cross-section shows two parallel
   lines (a double centre line) is split into both first. Runs shorter than
   ``divider_min_length`` are dropped.
3. **Stop lines**: the same, but straight: a piece is the TLS segment of a cluster; clusters
   wider than ``stop_line_max_width``, or not elongated, cannot be a stop line and are dropped
   (counted in ``meta["dropped"]``, not reclassified: a too-wide stop-line blob is usually the
   edge of a crossing or a vehicle's shadow and no other class fits it better). Collinear pieces
   (a stop line partly hidden by a queued car, or cut into fragments by the LiDAR's rings) are
   merged while the merged points still fit one line, and each group becomes one TLS segment
   across the lanes; groups shorter than ``stop_line_min_length`` are dropped.
4. **Crossings**: the bar clusters are grouped into crossings (``shapes.group_clusters``:
   convex hulls within ``crossing_group_distance`` and parallel within
   ``crossing_group_max_angle_deg``), and each group becomes one polygon, the alpha shape of
   its points (``shapes.crossing_outlines``: closed morphologically, exterior ring only, grown
   by half the point spacing, simplified); a group whose shape falls apart gives one crossing
   per part. Parts smaller than ``crossing_min_area`` are dropped. A crossing's points (for
   its confidence) are the group's points its outline covers.
5. **Confidence** per element, in [0, 1], the product of three factors:

   - support: ``1 - exp(-s / support_scale)`` with ``s`` the mean support of the element's
     points (1 when no support is given);
   - count: ``1 - exp(-n / count_scale)`` with ``n`` the element's point count;
   - geometry: lines ``exp(-(e / fit_scale)^2)`` with ``e = sqrt(max(0, rms^2 - w^2 / 12))``
     the residual in excess of what paint of the class's nominal width ``w`` gives (a uniform
     band of width ``w`` has ``rms = w / sqrt(12)``), ``rms`` the root-mean-square distance of
     the points from the fitted polyline; crossings ``min(1, fill / crossing_expected_fill)``,
     ``fill = n * point_spacing^2 / area`` (the sampled fraction of the polygon: ~0.43 for
     0.45 m bars with 0.6 m gaps seen in every cell, far less where the LiDAR is sparse).

   Elements below ``min_confidence`` are dropped.
6. **Road structure** (with ``structure``; ``irujax.vectorize.structure``): stop lines the
   networks missed are found in the LiDAR's paint beside the kept crossings (with an
   ``observation`` holding the paint raster), then dividers off every road direction and
   kerbs are rejected and dividers are extended to their stop line.

Lines run from the end nearer the frame origin (the sensor) to the farther one; crossing rings
are counter-clockwise and not closed. Elements are ordered by class, then by decreasing
confidence, and ``element_id`` is ``"<class name>-<k>"``. The whole computation uses only
distances and angles, so it is equivariant under rigid motions of the input (the search of the
paint raster, which is on the grid, excepted).
"""

import logging

import numpy as np

from irujax.types import CLASS_NAMES, SOURCES, MapClass, MapElement, VectorMap
from irujax.vectorize import lines
from irujax.vectorize import structure as structure_lib
from irujax.vectorize.clusters import euclidean_clusters
from irujax.vectorize.crossings import crossing_elements
from irujax.vectorize.dividers import line_elements
from irujax.vectorize.params import ArrayIn, VectorizeParams

log = logging.getLogger(__name__)


def _structure_pass(raw: list[dict], structure: "structure_lib.StructureParams",
                    obs: "structure_lib.Observation | None",
                    dropped_all: dict[str, dict[str, int]],
                    min_confidence: float = 0.0) -> list[dict]:
    """The checks of ``irujax.vectorize.structure`` on the built elements: stop lines found
    in the paint beside the crossings, then the dividers' road directions, kerbs and
    extension to the stop line."""
    raw = raw + structure_lib.stop_lines_from_paint(raw, obs, structure, min_confidence)
    raw = raw + structure_lib.dividers_from_paint(raw, obs, structure, min_confidence)
    directions = structure_lib.road_directions(raw, structure)
    stop_lines = [np.asarray(r["points"]) for r in raw if r["cls"] == MapClass.STOP_LINE]
    dropped = dropped_all[CLASS_NAMES[MapClass.LANE_DIVIDER]]
    out = []
    for r in raw:
        if r["cls"] != MapClass.LANE_DIVIDER:
            out.append(r)
            continue
        v = np.asarray(r["points"])
        length = lines.polyline_length(v)
        if length < structure.off_direction_max_length and not structure_lib.runs_along(
                v, directions, structure):
            dropped["off_road_direction"] = dropped.get("off_road_direction", 0) + 1
            continue
        if obs is not None:
            step = structure_lib.kerb_step(v, obs, structure)
            if step is not None and step > structure.kerb_step:
                dropped["kerb"] = dropped.get("kerb", 0) + 1
                continue
        v2, ext = structure_lib.extend_to_stop_lines(v, stop_lines, structure)
        if ext > 0:
            if np.linalg.norm(v2[-1]) < np.linalg.norm(v2[0]):
                v2 = v2[::-1]
            attrs = dict(r["attributes"])
            attrs["extended_to_stop_line"] = round(ext, 3)
            attrs["length"] = float(lines.polyline_length(v2))
            r = {**r, "points": v2, "attributes": attrs}
        out.append(r)
    return out


def vectorize(
    points_xy: ArrayIn,
    classes_N: ArrayIn,
    *,
    params: VectorizeParams = VectorizeParams(),
    support_N: ArrayIn | None = None,
    cluster_N: ArrayIn | None = None,
    source: str = "fusion",
    frames_used: int = 0,
    frame: str = "virtual_lidar",
    structure: "structure_lib.StructureParams | None" = None,
    observation: "structure_lib.Observation | None" = None,
) -> VectorMap:
    """Turns labelled ground points into a vector map (see the module docstring for the steps).

    Args:
      points_xy: (N, 2) planar coordinates, metres (an (N, 3) array is accepted; z is ignored).
      classes_N: (N,) int class per point (``MapClass``); background and unknown values
        (e.g. -1) are ignored.
      params: thresholds.
      support_N: (N,) optional non-negative support per point (votes, frames). It weights the
        line fits and enters the confidence.
      cluster_N: (N,) optional int cluster labels from the dense clustering stage (-1 =
        noise). Clusters are taken per (class, label) pair, so labels may be global or per
        class. Without it, points are clustered here at ``params.eps``.
      source: the elements' ``source`` (one of ``irujax.types.SOURCES``).
      frames_used: frames that went into the points; copied to every element.
      frame: the frame the coordinates are in (``VectorMap.frame``).
      structure: the road-structure checks (``irujax.vectorize.structure``); None skips them.
      observation: what the sensors observed on the grid (zebra fractions, kerb steps);
        without it the zebra test uses the labelled points alone and kerbs are not tested.

    Returns:
      The vector map. ``meta`` holds the input point count and the clusters dropped per reason.
    """
    p = np.asarray(points_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points_xy: expected shape (N, 2) or (N, 3), got {p.shape}")
    p = p[:, :2]
    n = len(p)
    cls_n = np.asarray(classes_N).reshape(-1)
    if cls_n.shape != (n,):
        raise ValueError(f"classes_N: expected shape ({n},), got {cls_n.shape}")
    if not np.issubdtype(cls_n.dtype, np.integer):
        raise ValueError(f"classes_N: expected an integer array, got {cls_n.dtype}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points_xy: non-finite coordinates")
    support = None
    if support_N is not None:
        support = np.asarray(support_N, dtype=np.float64).reshape(-1)
        if support.shape != (n,):
            raise ValueError(f"support_N: expected shape ({n},), got {support.shape}")
        if not np.all(np.isfinite(support)) or np.any(support < 0):
            raise ValueError("support_N: must be finite and >= 0")
    clusters = None
    if cluster_N is not None:
        clusters = np.asarray(cluster_N).reshape(-1)
        if clusters.shape != (n,) or not np.issubdtype(clusters.dtype, np.integer):
            raise ValueError(
                f"cluster_N: expected ({n},) integers, got {clusters.shape} {clusters.dtype}"
            )
        clusters = clusters.astype(np.int64)
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    if frames_used < 0:
        raise ValueError(f"frames_used must be >= 0, got {frames_used}")

    raw: list[dict] = []
    dropped_all: dict[str, dict[str, int]] = {}
    for cls in (MapClass.LANE_DIVIDER, MapClass.STOP_LINE, MapClass.PED_CROSSING):
        sel = np.flatnonzero(cls_n == int(cls))
        dropped: dict[str, int] = {}
        dropped_all[CLASS_NAMES[cls]] = dropped
        if len(sel) == 0:
            continue
        pts = p[sel]
        sup = None if support is None else support[sel]
        if clusters is None:
            labels = euclidean_clusters(pts, eps=params.eps, min_cluster_size=1)
        else:
            labels = clusters[sel]
        if cls == MapClass.PED_CROSSING:
            raw += crossing_elements(pts, labels, sup, params, dropped, structure, observation)
        else:
            raw += line_elements(pts, labels, sup, cls, params, dropped)
    if structure is not None and structure.enabled:
        raw = _structure_pass(raw, structure, observation, dropped_all, params.min_confidence)

    kept = []
    for r in raw:
        if r["confidence"] < params.min_confidence:
            d = dropped_all[CLASS_NAMES[r["cls"]]]
            d["low_confidence"] = d.get("low_confidence", 0) + 1
            continue
        kept.append(r)
    kept.sort(key=lambda r: (int(r["cls"]), -r["confidence"]))
    elements, counters = [], {}
    for r in kept:
        k = counters.get(r["cls"], 0)
        counters[r["cls"]] = k + 1
        elements.append(
            MapElement(
                cls=r["cls"],
                points=r["points"],
                confidence=r["confidence"],
                source=source,
                frames_used=int(frames_used),
                element_id=f"{CLASS_NAMES[r['cls']]}-{k}",
                attributes=r["attributes"],
            )
        )
    log.debug("vectorize: %d points -> %d elements; dropped %s", n, len(elements), dropped_all)
    return VectorMap(
        tuple(elements),
        frame=frame,
        meta={
            "num_points": int(n),
            "source": source,
            "frames_used": int(frames_used),
            "dropped": dropped_all,
        },
    )
