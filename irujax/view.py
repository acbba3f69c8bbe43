"""One self-contained HTML file to inspect a map (``irujax view``, and ``map/view.html``).

A mapping engineer checks a map before it goes anywhere: which element is which, how sure the
pipeline was, how many frames saw it, where it disagrees with the ground truth or the last
map. ``build_view`` turns a map directory written by ``irujax map`` (``map.geojson``, and when
present ``summary.json``, ``config.json``, ``bev_intensity.png`` and ``camera.png``) into one
HTML page that needs no network when it is opened: the script, the style sheet and the
pictures (base64 ``data:`` URLs) are all inside it, and it names no external resource.

The page (``irujax/data/view/view.js``, plain SVG, no library):

- the BEV intensity image as the base layer, in the sensor frame with x (forward) up and y
  (left) to the left, as ``bev.png``; distance rings every 10 m from 15 to 65 m around the
  sensor (the paper's distance bands 15-25 ... 55-65 m); pan (drag), zoom (wheel, buttons);
- the map's elements in the paper's colours (``irujax.types.CLASS_COLORS_RGB``), one toggle
  per class; hovering an element names it, clicking it shows its id, class, confidence,
  frames seen, length (polylines) or area (crossings), source branch, style and attributes;
- the ground truth (``--gt``) and/or an older map (``--diff``) as further layers, with the
  element-level changes of ``irujax.changes.diff_maps`` (the reference map as "old", this map
  as "new") highlighted and listed in the properties;
- the camera picture with the map projected into it (``camera.png``) beside the BEV, a
  legend and the summary's numbers (elements, frames, mIoU).

Coordinates are the sensor frame (``virtual_lidar``) in metres, rounded to the millimetre.
An irujax lon/lat GeoJSON is read back into that frame (``read_geojson``).
"""

import base64
import dataclasses
import html
import json
import logging
import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from irujax import atomic
from irujax.errors import DataFormatError, MissingDataError
from irujax.export.geojson import _jsonable
from irujax.types import (
    CLASS_COLORS_RGB,
    CLASS_NAMES,
    FRAME_LIDAR,
    MAP_CLASSES,
    GridSpec,
    MapElement,
    VectorMap,
)

log = logging.getLogger(__name__)

FORMAT = "irujax-view/1"
"""The ``format`` member of the page's embedded data."""

RING_RADII_M: tuple[float, ...] = (15.0, 25.0, 35.0, 45.0, 55.0, 65.0)
"""Radii of the distance rings: the edges of the distance bands 15-25 ... 55-65 m."""

BEV_INTENSITY_PNG = "bev_intensity.png"
"""The map directory's plain BEV intensity picture (no map drawn on it): the page's base."""

KIND_COLORS: Mapping[str, str] = {
    "added": "#e8112d",
    "removed": "#e8112d",
    "moved": "#ff7300",
    "changed_class": "#c000d9",
    "unobserved": "#9a9a9a",
}
"""Highlight colours of the change kinds (those of ``changes.png``; grey: a difference where
one map did not observe the place well enough to call it a change, ``irujax.changes``)."""

_REF_LABELS = {
    "gt": {"title": "ground truth", "added": "not in the ground truth",
           "removed": "missed (ground truth only)", "moved": "moved vs ground truth",
           "changed_class": "other class than the ground truth",
           "unobserved": "not observed well enough to compare"},
    "old": {"title": "older map", "added": "added", "removed": "removed", "moved": "moved",
            "changed_class": "changed class", "unobserved": "unobserved (not a change)"},
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Reference:
    """A second map shown under the map, with its differences to it.

    Attributes:
      kind: ``"gt"`` (ground truth) or ``"old"`` (an earlier map of the intersection).
      vmap: the map, in the sensor frame.
      name: what the page calls its source (a file name).
      coverage: the reference map's evidence (``irujax.evidence.Coverage``; None: taken as
        having observed the whole patch, as a ground truth has).
    """

    kind: str
    vmap: VectorMap
    name: str = ""
    coverage: Any = None

    def __post_init__(self):
        if self.kind not in _REF_LABELS:
            raise ValueError(f"Reference.kind must be 'gt' or 'old', got {self.kind!r}")


def _hex(cls: int) -> str:
    return "#{:02x}{:02x}{:02x}".format(*CLASS_COLORS_RGB[cls])


def polyline_length(xy: np.ndarray) -> float:
    """Length in metres of the polyline through the (P, 2) vertices ``xy``.

    >>> polyline_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]]))
    6.0
    """
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


def polygon_area(xy: np.ndarray) -> float:
    """Area in square metres of the simple polygon with the (P, 2) ring ``xy`` (not closed).

    >>> polygon_area(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]]))
    8.0
    """
    x, y = xy[:, 0], xy[:, 1]
    return float(abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) / 2.0)


def element_record(e: MapElement, index: int, feature: int | None = None) -> dict[str, Any]:
    """What the page knows of one element: geometry (flat ``[x0, y0, x1, y1, ...]``, sensor
    metres to the millimetre) and the properties it shows."""
    xy = e.xy
    rec: dict[str, Any] = {
        "i": index,
        "id": e.element_id or str(index),
        "cls": int(e.cls),
        "conf": round(float(e.confidence), 4),
        "frames": int(e.frames_used),
        "src": e.source,
        "style": _jsonable(e.attributes.get("style")),
        "poly": bool(e.is_polygon),
        "pts": [round(float(v), 3) for v in xy.reshape(-1)],
    }
    if e.is_polygon:
        rec["area_m2"] = round(polygon_area(xy), 3)
        rec["perimeter_m"] = round(polyline_length(np.vstack([xy, xy[:1]])), 3)
    else:
        rec["length_m"] = round(polyline_length(xy), 3)
    extra = {k: _jsonable(v) for k, v in e.attributes.items() if k != "style"}
    if extra:
        rec["attrs"] = extra
    if feature is not None:
        rec["feature"] = feature
    return rec


def _diff_params(grid: GridSpec):
    """``DiffParams`` comparing the grid's rectangle (the metrics' patch on the default grid)
    at ``irujax diff``'s 0.15 m pixels, or at the grid's cell where 0.15 m does not divide the
    rectangle, else ``irujax diff``'s defaults."""
    from irujax.metrics.rasterize import Patch
    from irujax.changes import DiffParams

    cx, cy = grid.center
    patch = Patch(cx, cy, grid.ny * grid.cell, grid.nx * grid.cell)
    for res in (0.15, grid.cell):
        try:
            return DiffParams(patch=patch, resolution=res)
        except ValueError:
            continue
    return DiffParams()


def reference_record(ref: Reference, vmap: VectorMap, grid: GridSpec,
                     coverage: Any = None) -> dict[str, Any]:  # fmt: skip
    """A reference layer: its elements and the changes from it (old) to ``vmap`` (new), each
    weighed by both maps' evidence (``coverage``: the map's; None = observed everywhere)."""
    from irujax.changes import KINDS, diff_maps

    if ref.vmap.frame != FRAME_LIDAR:
        raise ValueError(f"the {_REF_LABELS[ref.kind]['title']} is in frame "
                         f"{ref.vmap.frame!r}; expected {FRAME_LIDAR!r}")  # fmt: skip
    params = _diff_params(grid)
    diff = diff_maps(ref.vmap, vmap, params=params, old_coverage=ref.coverage,
                     new_coverage=coverage)  # fmt: skip
    changes = []
    for c in diff.changes:
        rec = {"kind": c.kind, "ref": c.old_index, "map": c.new_index,
               "confident": bool(c.confident)}  # fmt: skip
        if c.confidence is not None:
            rec["confidence"] = round(float(c.confidence), 3)
        if c.kind == "unobserved" and c.candidate:
            rec["candidate"] = c.candidate
        if c.distance_m is not None:
            rec["d_m"] = round(float(c.distance_m), 3)
        if c.kind == "changed_class":
            rec["overlap"] = round(float(c.overlap), 3)
        changes.append(rec)
    return {
        "kind": ref.kind,
        "name": ref.name,
        "labels": _REF_LABELS[ref.kind],
        "elements": [element_record(e, k) for k, e in enumerate(ref.vmap.elements)],
        "changes": changes,
        "counts": {k: diff.counts()[k] for k in KINDS},
        "unchanged": len(diff.unchanged),
        "outside": {"ref": list(diff.outside_patch["old"]),
                    "map": list(diff.outside_patch["new"])},  # fmt: skip
        "threshold_m": params.threshold_m,
        "patch": dataclasses.asdict(params.patch),
    }


def _data_url(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def bev_intensity_png(bev_intensity: Any) -> bytes:
    """PNG bytes of an (nx, ny) intensity image in [0, 1], laid out as ``bev.png`` shows the
    grid: row 0 is x_max (far), column 0 is y_max (left). 8-bit grey; NaN is black."""
    import io

    from PIL import Image

    img = np.asarray(bev_intensity, dtype=np.float64)
    if img.ndim == 3:
        img = img[..., 0]
    if img.ndim != 2:
        raise ValueError(f"bev_intensity: expected (nx, ny), got shape {img.shape}")
    shown = np.clip(np.nan_to_num(img[::-1, ::-1], nan=0.0), 0.0, 1.0)
    buf = io.BytesIO()
    Image.fromarray(np.round(shown * 255.0).astype(np.uint8), mode="L").save(buf, format="PNG")
    return buf.getvalue()


def write_bev_intensity(path: str | Path, bev_intensity: Any) -> Path:
    """Writes ``bev_intensity_png(bev_intensity)`` to ``path`` atomically."""
    return atomic.write_bytes(path, bev_intensity_png(bev_intensity))


def _read_png(path: Path) -> bytes | None:
    """The bytes of the PNG ``path`` when it is one, else None (with a log line)."""
    from irujax.io._files import read_file_bytes

    if not path.is_file():
        return None
    raw = read_file_bytes(path, field=None, what="picture", max_bytes=64 * 1024 * 1024)
    if not raw.startswith(b"\x89PNG\r\n\x1a\n"):
        log.warning("%s: not a PNG; left out of the view", path)
        return None
    return raw


def _grid_of(config: Any, path: Path) -> GridSpec | None:
    g = config.get("grid") if isinstance(config, dict) else None
    if g is None:
        return None
    try:
        return GridSpec(x_min=float(g["x_min"]), y_min=float(g["y_min"]), cell=float(g["cell"]),
                        nx=int(g["nx"]), ny=int(g["ny"]))  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise DataFormatError(f"not a BEV grid ({e})", path=path, field="grid") from None


def _summary_numbers(summ: Any) -> dict[str, Any]:
    """The numbers of ``summary.json`` the page shows (whatever of them the file has). Not its
    timings: the page, like every export, has the same bytes on every run of the same map."""
    if not isinstance(summ, dict):
        return {}
    out: dict[str, Any] = {}
    for k in ("intersection", "sequence_id", "modality", "fusion_method", "ground_height_m"):
        if k in summ:
            out[k] = _jsonable(summ[k])
    if isinstance(summ.get("elements"), dict):
        out["elements"] = _jsonable(summ["elements"])
    f = summ.get("frames")
    if isinstance(f, dict):
        out["frames"] = {k: _jsonable(f[k]) for k in ("records", "selected", "used",
                                                       "pointclouds_used", "images_used",
                                                       "images_by_ipm") if k in f}  # fmt: skip
    if isinstance(summ.get("evaluation"), dict):
        out["evaluation"] = _jsonable(summ["evaluation"])
    if isinstance(summ.get("notes"), list):
        out["notes"] = [str(n) for n in summ["notes"]]
    return out


def view_data(map_dir: str | Path, references: tuple[Reference, ...] | list[Reference] = (),
              *, name: str | None = None) -> dict[str, Any]:  # fmt: skip
    """The data the page embeds, read from the map directory ``map_dir`` (``name``: what the
    page calls the map; default the directory's name).

    Raises:
      MissingDataError: no ``map.geojson`` in ``map_dir``.
      DataFormatError: a malformed file (named with its field).
    """
    from irujax.export.geojson import geojson_to_map, read_json_file

    map_dir = Path(map_dir)
    gj_path = map_dir / "map.geojson"
    if not gj_path.is_file():
        raise MissingDataError("no map.geojson here: not a map directory written by irujax map",
                               path=map_dir)  # fmt: skip
    obj = read_json_file(gj_path)
    vmap = geojson_to_map(obj, gj_path)
    if vmap.frame != FRAME_LIDAR:
        raise DataFormatError(f"the map is in frame {vmap.frame!r}; the view shows maps in the "
                              f"sensor frame ({FRAME_LIDAR!r})", path=gj_path,
                              field="irujax:frame")  # fmt: skip
    n_features = len(obj["features"])
    # a Multi* feature reads as several elements ("<id>/<k>"); each keeps its feature's index
    feature_of = _feature_indices(obj["features"], len(vmap.elements))
    summ = _read_optional_json(map_dir / "summary.json")
    config = _read_optional_json(map_dir / "config.json")
    grid = _grid_of(config, map_dir / "config.json") or GridSpec()
    bev = _read_png(map_dir / BEV_INTENSITY_PNG)
    cam = _read_png(map_dir / "camera.png")
    notes = []
    coverage = None
    if references:
        from irujax import evidence

        if (map_dir / evidence.COVERAGE_NAME).is_file():
            coverage = evidence.read_coverage(map_dir / evidence.COVERAGE_NAME)
        else:
            notes.append(f"no {evidence.COVERAGE_NAME} in the map directory: its differences "
                         "to the other layers are judged as if it had observed everywhere")
    if bev is None:
        notes.append(f"no {BEV_INTENSITY_PNG} in the map directory: no BEV base layer "
                     "(maps written before the view existed, or with --no-pictures)")
    if cam is None:
        notes.append("no camera.png in the map directory: no camera view")
    return {
        "format": FORMAT,
        "map": {
            "name": name or map_dir.name or str(map_dir),
            "frame": vmap.frame,
            "geojson_frame": obj.get("irujax:frame"),
            "features": n_features,
            "counts": vmap.counts(),
        },
        "grid": dataclasses.asdict(grid),
        "classes": [{"id": int(c), "name": CLASS_NAMES[c], "color": _hex(c)} for c in MAP_CLASSES],
        "kind_colors": dict(KIND_COLORS),
        "rings_m": list(RING_RADII_M),
        "elements": [element_record(e, k, feature_of[k]) for k, e in enumerate(vmap.elements)],
        "references": [reference_record(r, vmap, grid, coverage) for r in references],
        "summary": _summary_numbers(summ),
        "images": {"bev": None if bev is None else _data_url(bev),
                   "camera": None if cam is None else _data_url(cam)},  # fmt: skip
        "notes": notes,
    }


def _feature_indices(features: list, n_elements: int) -> list[int]:
    """The feature each element came from (``geojson_to_map`` keeps feature order)."""
    out: list[int] = []
    for i, feat in enumerate(features):
        geom = feat.get("geometry") or {}
        multi = str(geom.get("type", "")).startswith("Multi")
        parts = len(geom.get("coordinates") or ()) if multi else 1
        out += [i] * parts
    return out if len(out) == n_elements else list(range(n_elements))


def _read_optional_json(path: Path) -> Any:
    from irujax.export.geojson import read_json_file

    return read_json_file(path) if path.is_file() else None


def _asset(name: str) -> str:
    return resources.files("irujax").joinpath("data", "view", name).read_text(encoding="utf-8")


def _script_json(obj: Any) -> str:
    """JSON that can sit inside ``<script type="application/json">``: no ``</``, no ``<!--``
    (``\\/`` and ``\\u003c`` are JSON escapes, so ``JSON.parse`` reads the same text)."""
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def build_view(map_dir: str | Path, references: tuple[Reference, ...] | list[Reference] = (),
               *, title: str | None = None, name: str | None = None) -> str:  # fmt: skip
    """The HTML text of the view of ``map_dir`` (``view_data``), with ``references`` as
    further layers."""
    data = view_data(map_dir, references, name=name)
    s = data["summary"]
    name = " ".join(str(s[k]) for k in ("intersection", "sequence_id") if s.get(k))
    title = title or f"irujax map {name or data['map']['name']}"
    parts = {"title": html.escape(title), "style": _asset("view.css"),
             "data": _script_json(data), "script": _asset("view.js")}  # fmt: skip
    # one pass, so that no part's text is taken for another part's placeholder
    return re.sub(r"\{\{(title|style|data|script)\}\}", lambda m: parts[m.group(1)],
                  _asset("view.html"))


def write_view(path: str | Path, map_dir: str | Path,
               references: tuple[Reference, ...] | list[Reference] = (), *,
               title: str | None = None, name: str | None = None) -> Path:  # fmt: skip
    """Writes ``build_view(map_dir, references)`` to ``path`` atomically."""
    return atomic.write_text(path, build_view(map_dir, references, title=title, name=name))


__all__ = [
    "BEV_INTENSITY_PNG",
    "Reference",
    "build_view",
    "bev_intensity_png",
    "view_data",
    "write_bev_intensity",
    "write_view",
]
