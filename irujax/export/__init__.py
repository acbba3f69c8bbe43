"""Map and picture exports: GeoJSON, MapTR/HDMapNet JSON, Lanelet2 OSM, PNG pictures.

Every file states its coordinate frame. All writes are atomic (``irujax.atomic``). The V2X-Seq
map JSON lives in ``irujax.io`` (``write_v2x_map`` / ``read_v2x_map``); ``read_map`` reads it too.

- ``write_geojson(path, vmap, *, origin_latlon=None, T_world_lidar=None)`` / ``read_geojson``
- ``write_maptr_json(path, maps, ...)`` (MapTR results), ``write_maptr_gts`` (MapTR GTs) /
  ``read_maptr_json(path) -> {token: VectorMap}`` (either, or an HDMapNet submission)
- ``write_lanelet2_osm(path, vmap, *, origin_latlon, T_world_lidar=None)`` /
  ``read_lanelet2_osm`` (optional extra ``lanelet2``)
- ``read_map(path, *, T_world_lidar=None)``: any of the above, recognised by content
- ``render_bev(...)``, ``render_camera_overlay(...)``: PNG pictures (matplotlib / Pillow,
  imported on first use)
- ``irujax.export.masks``: segmentation masks, confidence maps and overlays as PNG files
  (``irujax segment``)
"""

from irujax.export.geojson import read_geojson, write_geojson
from irujax.export.maptr import (
    CLASS_SETS,
    MAPTR_CLASSES,
    read_maptr_json,
    write_maptr_gts,
    write_maptr_json,
)
from irujax.export.osm import read_lanelet2_osm, write_lanelet2_osm
from irujax.export.read import read_map, sniff_format

_PICTURES = ("render_bev", "render_camera_overlay", "BevLayout", "bev_layout")


def __getattr__(name):
    if name in _PICTURES:
        from irujax.export import pictures

        return getattr(pictures, name)
    raise AttributeError(f"module 'irujax.export' has no attribute {name!r}")


__all__ = [
    "CLASS_SETS",
    "MAPTR_CLASSES",
    "read_geojson",
    "read_lanelet2_osm",
    "read_map",
    "read_maptr_json",
    "sniff_format",
    "write_geojson",
    "write_lanelet2_osm",
    "write_maptr_gts",
    "write_maptr_json",
    *_PICTURES,
]
