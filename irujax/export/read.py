"""``read_map``: one entry point that recognises every map file irujax reads."""

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from numpy.typing import ArrayLike

from irujax.errors import DataFormatError, MissingDataError
from irujax.export.geojson import geojson_to_map, read_json_file
from irujax.export.maptr import maptr_to_maps
from irujax.io._files import check_regular_file
from irujax.types import VectorMap

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""

V2X_LAYERS = ("LANE", "STOPLINE", "CROSSWALK", "JUNCTION")


def sniff_format(path: str | Path) -> str:
    """``"geojson"``, ``"maptr"``, ``"v2x"`` or ``"lanelet2_osm"`` by content (not by name).

    Raises:
      MissingDataError: no such file.
      DataFormatError: none of these (the message lists what was found).
    """
    path = Path(path)
    check_regular_file(path, field=None, what="map file")
    try:
        with open(path, "rb") as f:
            head = f.read(4096).removeprefix(b"\xef\xbb\xbf").lstrip()
    except FileNotFoundError:
        raise MissingDataError("no such file", path=path) from None
    except OSError as e:
        raise DataFormatError(f"cannot read: {e}", path=path) from None
    if head.startswith(b"<"):
        if b"<osm" in head:
            return "lanelet2_osm"
        raise DataFormatError(
            "XML but not OSM; expected a GeoJSON, MapTR, V2X-Seq or Lanelet2 map", path=path
        )
    if path.suffix.lower() == ".osm":  # named OSM but not XML: say so, not "invalid JSON"
        raise DataFormatError(
            f"not valid OSM XML: it does not start with '<' (first bytes {head[:16]!r})",
            path=path,
            field="osm",
        )
    return _kind(read_json_file(path), path)


def _kind(obj, path: Path) -> str:
    if isinstance(obj, dict):
        if obj.get("type") in ("FeatureCollection", "Feature"):
            return "geojson"
        if "results" in obj or "GTs" in obj:
            return "maptr"
        if any(k in obj for k in V2X_LAYERS):
            return "v2x"
        keys = ", ".join(sorted(map(str, obj))[:6]) or "none"
        raise DataFormatError(
            f"not a map: expected a GeoJSON FeatureCollection, a MapTR 'results' / 'GTs' file or "
            f"V2X-Seq layers {'/'.join(V2X_LAYERS)}; top-level keys: {keys}",
            path=path,
            field="type",
        )
    raise DataFormatError(
        f"not a map: top level is a JSON {type(obj).__name__}", path=path, field="type"
    )


def read_map(
    path: str | Path,
    *,
    T_world_lidar: ArrayIn | None = None,
    sample_token: str | None = None,
    origin_latlon: ArrayIn | None = None,
    frame: str | None = None,
) -> VectorMap:
    """Reads a GeoJSON, MapTR/HDMapNet JSON, V2X-Seq map JSON or Lanelet2 OSM map.

    The format is recognised from the content. V2X-Seq maps go through
    ``irujax.io.read_v2x_map`` (world frame, or the sensor frame with ``T_world_lidar``);
    world-frame GeoJSON likewise moves into the sensor frame when ``T_world_lidar`` is given.

    Args:
      path: the map file.
      T_world_lidar: (4, 4) sensor -> world, to return world-frame maps in the sensor frame
        (for Lanelet2 OSM: the rotation it was written with).
      sample_token: which sample of a multi-sample MapTR file.
      origin_latlon: the origin a Lanelet2 OSM file was written with (needed for OSM files
        that do not record it); for a foreign WGS84 GeoJSON, the sensor's origin, to return
        it in the sensor frame.
      frame: what a GeoJSON file's coordinates are (``virtual_lidar``, ``world``, ``wgs84``)
        when the file does not say it the irujax way (see ``geojson_to_map``); refused for
        the other formats, which say their frame themselves.

    Raises:
      MissingDataError: no such file.
      DataFormatError: an unknown or malformed file (one line naming the file and field).
    """
    path = Path(path)
    kind = sniff_format(path)
    if frame is not None and kind != "geojson":
        names = {"lanelet2_osm": "WGS84 nodes", "v2x": "the world frame",
                 "maptr": "its patch-centred frame"}  # fmt: skip
        raise DataFormatError(f"a frame can only be given for GeoJSON; this {kind} file is in "
                              f"{names[kind]}", path=path, field="frame")  # fmt: skip
    if kind == "lanelet2_osm":
        from irujax.export.osm import read_lanelet2_osm

        return read_lanelet2_osm(path, origin_latlon=origin_latlon, T_world_lidar=T_world_lidar)
    if kind == "v2x":
        from irujax.io import read_v2x_map

        return read_v2x_map(path, T_world_lidar=T_world_lidar)
    obj = read_json_file(path)
    if kind == "geojson":
        return geojson_to_map(obj, path, T_world_lidar=T_world_lidar, frame=frame,
                              origin_latlon=origin_latlon)  # fmt: skip
    maps = maptr_to_maps(obj, path)
    if sample_token is not None:
        if sample_token not in maps:
            raise DataFormatError(
                f"no sample {sample_token!r}", path=path, field=f"results.{sample_token}"
            )
        return maps[sample_token]
    if len(maps) != 1:
        raise DataFormatError(
            f"{len(maps)} samples; pass sample_token= (or use read_maptr_json)",
            path=path,
            field="results",
        )
    return next(iter(maps.values()))
