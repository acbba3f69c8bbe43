"""Sanity checks every map reader applies to each element it reads (GeoJSON, MapTR, V2X-Seq
JSON, Lanelet2 OSM), so that one bad feature gives the same note whatever the format.

- An element with fewer points than its class needs (2 for a line, 3 for a crossing) is
  skipped with a note.
- A coordinate beyond ``MAX_MAP_COORD_M`` (1e8 m, more than twice the Earth's circumference:
  every projected map frame, UTM northings and the V2X-Seq TFD frame included, stays far
  below it) is not a place: the element is skipped, with a note naming it. Kept, it would
  overflow transforms or stretch every raster and picture around it.
- A pedestrian-crossing polygon that is not simple (self-intersecting, a bow tie; found with
  shapely's ``is_valid`` and described by ``explain_validity``) is kept as given, with a note:
  its area is ill-defined, so its IoU depends on the rasteriser's fill rule.

>>> import numpy as np
>>> from irujax.types import MapClass
>>> check_element(MapClass.STOP_LINE, np.array([[0.0, 0.0], [1e9, 0.0]]), "m.json: sl_1")
(False, 'm.json: sl_1: a coordinate of 1e+09 m (beyond ±1e+08 m); element skipped')
>>> bow_tie = np.array([[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]])
>>> check_element(MapClass.PED_CROSSING, bow_tie, "m.json: cw_1")[1]
'm.json: cw_1: polygon is not simple (Self-intersection[1 1]); kept as given'
"""

import numpy as np
import shapely
import shapely.validation

from irujax.errors import one_line
from irujax.types import MapClass

MAX_MAP_COORD_M = 1e8
"""Largest |coordinate| of a map point, metres."""


def check_element(cls: MapClass, points: np.ndarray, where: str) -> tuple[bool, str | None]:
    """``(keep, note)`` for one element read from a map (module docstring).

    Args:
      cls: the element's class.
      points: (N, 2) or (N, 3) float64 vertices, finite (readers refuse non-finite ones).
      where: the file and the element, as the note names them (``"<file>: <field>"``);
        non-printable characters are escaped, so that the note is one line.
    """
    where = one_line(where)
    pts = np.asarray(points, dtype=np.float64)
    least = 3 if cls == MapClass.PED_CROSSING else 2
    if len(pts) < least:  # e.g. a Lanelet2 line string of one node
        return False, f"{where}: {len(pts)} point(s), fewer than a {cls.name.lower()} needs; " \
                      "element skipped"
    big = float(np.max(np.abs(pts), initial=0.0))
    if not big <= MAX_MAP_COORD_M:
        return False, (f"{where}: a coordinate of {big:.3g} m (beyond ±{MAX_MAP_COORD_M:g} m); "
                       "element skipped")
    if cls == MapClass.PED_CROSSING and len(pts) >= 3:
        polygon = shapely.Polygon(pts[:, :2])
        if not polygon.is_valid:
            reason = shapely.validation.explain_validity(polygon)
            return True, f"{where}: polygon is not simple ({reason}); kept as given"
    return True, None
