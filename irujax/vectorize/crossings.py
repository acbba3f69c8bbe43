"""Pedestrian crossings: clusters of crossing-bar points -> polygons.

Step 4 of ``irujax.vectorize.vector_map``: the bar clusters are grouped into crossings, each
group becomes the alpha shape of its points (optionally checked for a zebra's periodicity and
merged with the parts of one zebra cut apart, ``irujax.vectorize.structure``); the confidence
of a crossing is the product of its support, count and fill factors.
"""

import math

import numpy as np
import shapely

from irujax.types import MapClass
from irujax.vectorize import shapes
from irujax.vectorize import structure as structure_lib
from irujax.vectorize.params import VectorizeParams


def _confidence_polygon(
    n: int, support_mean: float | None, area: float, params: VectorizeParams
) -> float:
    f_support = (
        1.0 if support_mean is None else 1.0 - math.exp(-support_mean / params.support_scale)
    )
    f_count = 1.0 - math.exp(-n / params.count_scale)
    fill = n * params.point_spacing**2 / max(area, 1e-12)
    f_fill = min(1.0, fill / params.crossing_expected_fill)
    return float(min(1.0, max(0.0, f_support * f_count * f_fill)))


def crossing_elements(
    pts: np.ndarray,
    labels: np.ndarray,
    support: np.ndarray | None,
    params: VectorizeParams,
    dropped: dict[str, int],
    structure: "structure_lib.StructureParams | None" = None,
    obs: "structure_lib.Observation | None" = None,
) -> list[dict]:
    # Every point takes part, small clusters too (far away a zebra is a lattice of short ring
    # fragments); unclustered points become clusters of their own.
    lab = labels.copy()
    free = lab < 0
    lab[free] = int(lab.max(initial=-1)) + 1 + np.arange(int(free.sum()))
    groups = shapes.group_clusters(
        pts, lab, max_distance=params.crossing_group_distance,
        max_angle_deg=params.crossing_group_max_angle_deg,
    )  # fmt: skip
    check = structure is not None and structure.enabled
    parts = []  # one per outline: its points (indices), polygon, zebra strength, bar normal
    for g in range(int(groups.max()) + 1 if len(groups) else 0):
        idx = np.flatnonzero(groups == g)
        strength, normal = None, None
        if check:
            ok, strength, normal = structure_lib.crossing_is_zebra(pts[idx], structure, obs)
            if not ok:
                dropped["no_zebra_period"] = dropped.get("no_zebra_period", 0) + 1
                continue
        rings = shapes.crossing_outlines(
            pts[idx],
            alpha_radius=params.alpha_radius,
            closing_radius=0.5 * params.crossing_group_distance,
            dilation=0.5 * params.point_spacing,
            simplify_tolerance=params.crossing_simplify_tolerance,
            min_area=params.crossing_min_area,
        )
        if not rings:
            dropped["no_polygon"] = dropped.get("no_polygon", 0) + 1
            continue
        for ring in rings:
            poly = shapes.ring_polygon(ring)
            if poly.area < params.crossing_min_area:
                dropped["small_area"] = dropped.get("small_area", 0) + 1
                continue
            # The crossing's own points: those of the group that its outline covers.
            inside = idx[shapely.covers(poly, shapely.points(pts[idx]))]
            if len(inside) == 0:
                dropped["no_polygon"] = dropped.get("no_polygon", 0) + 1
                continue
            parts.append({"ring": ring, "polygon": poly, "index": inside, "points": pts[inside],
                          "strength": strength, "normal": normal})
    merged = ([[k] for k in range(len(parts))] if not check or len(parts) < 2
              else structure_lib.merge_crossing_parts(parts, structure))
    out = []
    for members in merged:
        if len(members) == 1:
            part = parts[members[0]]
            ring, poly, inside = part["ring"], part["polygon"], part["index"]
        else:
            # one zebra cut apart (a queued vehicle): the hull of its parts' outlines
            poly = shapely.convex_hull(shapely.union_all([parts[k]["polygon"] for k in members]))
            ring = shapes.polygon_ring(poly, params.crossing_simplify_tolerance)
            poly = shapes.ring_polygon(ring)
            inside = np.concatenate([parts[k]["index"] for k in members])
        area = float(poly.area)
        s_mean = None if support is None else float(np.mean(support[inside]))
        conf = _confidence_polygon(len(inside), s_mean, area, params)
        attrs = {
            "num_points": int(len(inside)),
            "support": float(len(inside) if support is None else support[inside].sum()),
            "area": area,
            "fill": float(len(inside) * params.point_spacing**2 / area),
            "bars": int(len(np.unique(lab[inside]))),
        }
        raw = {"cls": MapClass.PED_CROSSING, "points": ring, "confidence": conf,
               "attributes": attrs}
        if check:
            best = max(members, key=lambda k: parts[k]["strength"])
            attrs["zebra_strength"] = round(float(parts[best]["strength"]), 4)
            attrs["parts"] = len(members)
            raw["bar_normal"] = parts[best]["normal"]
        out.append(raw)
    return out
