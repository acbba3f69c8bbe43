"""The thresholds of vectorization (``VectorizeParams``) and the array-like input type.

What each threshold does is in ``irujax.vectorize.vector_map``'s module docstring, step by
step; the defaults work on the synthetic intersection.
"""

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from numpy.typing import ArrayLike

from irujax.vectorize import lines

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""


@dataclasses.dataclass(frozen=True, slots=True)
class VectorizeParams:
    """Thresholds of the vectorization step. Defaults work on the synthetic intersection.

    Clustering:
      eps: Euclidean clustering distance, metres (the paper's 0.5 m; Open3D's name).
      min_cluster_size: line clusters with fewer points are pooled and clustered again at
        ``sparse_eps``; what is still smaller is noise.
      sparse_eps: the second, wider clustering pass for lines, metres: a roadside LiDAR hits
        a marking that runs along the range only on its rings, 0.4-0.9 m apart.
      sparse_min_length: line clusters shorter than this (fragments of one or two rings) go to
        the second pass too, metres; a whole 2 m dash does not.
      point_spacing: nominal spacing of the input points, metres: the BEV cell when points are
        cell centroids. Ends and outlines are pushed out by half of it; crossing fill uses it.

    Lines (dividers and stop lines):
      bin_length: cross-section length along a line for the skeleton, metres.
      polyline_tolerance: Douglas-Peucker tolerance of a divider's centre line, metres; bends
        deviating less than this from straight are straight.
      line_max_width: a divider cluster wider than this (2 x the 90th percentile of point
        distances to its polyline) is split, metres.
      line_min_elongation: pieces with length / max(width, point_spacing) below this are blobs.
      divider_min_length: shorter divider chains are dropped, metres.
      divider_join_max_gap: longest end-to-end gap bridged between dashes, metres (2 m dashes
        with 4 m gaps; about 2 m of slack for dash ends lost at range).
      divider_join_max_lateral: largest lateral offset of a joined dash, metres.
      divider_join_max_angle_deg: largest angle between dash tangents and the gap, degrees.
      divider_join_long_gap: longest gap bridged between dashes that are strictly in line
        (``lines.JoinLimits.long_gap``: dashes missed over a queued vehicle or at range),
        metres; 0 turns it off.
      divider_join_long_max_angle_deg: angle limit of such a link, degrees.
      divider_join_long_max_lateral: lateral-offset limit of such a link, metres.
      dash_min_gap: pieces of a chain closer than this are one stroke, metres.
      dash_max_length: strokes up to this long are dashes (2, 4 or 6 m), longer ones solid
        runs; a chain is split where two or more consecutive dashes meet a solid run (the
        dashed-then-solid divider before a stop line is two elements), metres.
      parallel_valley_ratio: a divider cluster whose cross-section spans twice the nominal
        width and whose point density across it falls to this fraction of the peaks on both
        sides is two parallel lines (double centre lines 10-30 cm apart). One half: two lines
        are told apart where the density between them falls below half the smaller peak
        (labels bleeding into the gap over many frames fill it to a third or so; a smeared
        single band has no dip).
      stop_line_max_width: wider stop-line clusters are dropped, metres (0.2-0.4 m paint).
      stop_line_min_length: shorter stop lines are dropped, metres.
      stop_line_join_max_gap: longest gap bridged in a stop line (a queued car), metres.
      stop_line_join_max_lateral: two stop-line pieces are one stop line when the line fitted
        to both is at most this much wider than the wider piece, metres.

    Crossings:
      crossing_group_distance: bars whose convex hulls are this close belong to one crossing,
        metres (0.6 m gaps; 1.65 m with one bar hidden, 1.75 m between cell centres).
      crossing_group_max_angle_deg: bars of one crossing are parallel within this, degrees.
      alpha_radius: alpha-shape circumradius limit, metres (``alphashape``'s alpha = 1 / this).
      crossing_simplify_tolerance: Douglas-Peucker tolerance of the outline, metres.
      crossing_min_area: smaller crossings are dropped, square metres.
      crossing_expected_fill: fill (points x point_spacing^2 / area) that counts as full
        evidence (confidence factor 1). A zebra sampled in every cell fills ~0.43; one seen by
        a roadside LiDAR at 50-65 m, only on its rings, ~0.05-0.1; uniform false positives at
        1 point/m^2 fill 0.01.

    Confidence:
      support_scale: support (votes) at which the support factor reaches 1 - 1/e.
      count_scale: point count at which the count factor reaches 1 - 1/e.
      fit_scale: excess RMS line residual at which the fit factor falls to 1/e, metres.
      divider_nominal_width: paint width of a divider for the excess residual, metres.
      stop_line_nominal_width: paint width of a stop line for the excess residual, metres.
      min_confidence: elements below this are dropped.
    """

    eps: float = 0.5
    min_cluster_size: int = 4
    sparse_eps: float = 1.0
    sparse_min_length: float = 1.5
    point_spacing: float = 0.1
    bin_length: float = 0.5
    polyline_tolerance: float = 0.08
    line_max_width: float = 0.75
    line_min_elongation: float = 2.5
    divider_min_length: float = 1.0
    divider_join_max_gap: float = 8.0
    divider_join_max_lateral: float = 1.0
    divider_join_max_angle_deg: float = 15.0
    divider_join_long_gap: float = 20.0
    divider_join_long_max_angle_deg: float = 3.0
    divider_join_long_max_lateral: float = 0.3
    dash_min_gap: float = 1.0
    dash_max_length: float = 6.5
    parallel_valley_ratio: float = 0.5
    stop_line_max_width: float = 1.0
    stop_line_min_length: float = 1.0
    stop_line_join_max_gap: float = 4.0
    stop_line_join_max_lateral: float = 0.5
    crossing_group_distance: float = 2.0
    crossing_group_max_angle_deg: float = 20.0
    alpha_radius: float = 1.0
    crossing_simplify_tolerance: float = 0.1
    crossing_min_area: float = 2.0
    crossing_expected_fill: float = 0.1
    support_scale: float = 1.0
    count_scale: float = 20.0
    fit_scale: float = 0.1
    divider_nominal_width: float = 0.15
    stop_line_nominal_width: float = 0.4
    min_confidence: float = 0.2

    def __post_init__(self):
        positive = (
            "eps", "sparse_eps", "sparse_min_length", "point_spacing", "bin_length",
            "line_max_width", "divider_join_max_gap", "divider_join_max_lateral",
            "divider_join_max_angle_deg", "stop_line_max_width", "stop_line_join_max_gap",
            "stop_line_join_max_lateral", "crossing_group_distance",
            "crossing_group_max_angle_deg", "alpha_radius", "crossing_expected_fill",
            "support_scale", "count_scale", "fit_scale",
        )  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise ValueError(f"VectorizeParams.{name} must be a finite number > 0, got {v!r}")
        nonneg = (
            "polyline_tolerance", "line_min_elongation", "divider_min_length", "dash_min_gap",
            "divider_join_long_gap", "divider_join_long_max_angle_deg",
            "divider_join_long_max_lateral",
            "dash_max_length",
            "parallel_valley_ratio",
            "stop_line_min_length", "crossing_simplify_tolerance", "crossing_min_area",
            "divider_nominal_width", "stop_line_nominal_width",
        )  # fmt: skip
        for name in nonneg:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"VectorizeParams.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.min_cluster_size, int) and self.min_cluster_size >= 1):
            raise ValueError(
                "VectorizeParams.min_cluster_size must be an int >= 1, "
                f"got {self.min_cluster_size!r}"
            )
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(
                f"VectorizeParams.min_confidence must be in [0, 1], got {self.min_confidence!r}"
            )

    def divider_limits(self) -> lines.JoinLimits:
        """The dash-joining limits for lane dividers."""
        return lines.JoinLimits(
            max_gap=self.divider_join_max_gap,
            max_lateral=self.divider_join_max_lateral,
            max_angle_deg=self.divider_join_max_angle_deg,
            touch_distance=self.eps,
            long_gap=self.divider_join_long_gap,
            long_max_angle_deg=self.divider_join_long_max_angle_deg,
            long_max_lateral=self.divider_join_long_max_lateral,
        )
