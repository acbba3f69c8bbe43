"""Property-based fuzzing of every reader: PCD, calibration, data_info, image, V2X-Seq map
JSON, GeoJSON, MapTR JSON and Lanelet2 OSM, and of the whole ``irujax info`` command.

The one property: whatever the bytes, the only exception a reader lets out is an
``IrujaxError`` whose message is one line; when it returns, what it returns is sane (finite
float32 points within range, intensity in [0, 1], usable calibration matrices, finite map
vertices within ``MAX_MAP_COORD_M``). Inputs are mutations of valid files (truncations, byte
flips, insertions, deletions, header numbers replaced by random or absurd integers) and random
JSON or XML structures, plain and shaped like the real documents. Every reader call is bounded
in memory (``tracemalloc`` peak) and, generously, in wall-clock time, so that a hang or a
header-sized allocation fails the example.

Each property runs twice (``_fuzz``): ``test_<name>`` with ``examples // QUICK_DIVISOR``
examples in the default run, and ``test_<name>_long`` (``-m slow``) with ``examples *
LONG_FACTOR``. ``derandomize=True`` and no example database keep both deterministic;
``deadline=None`` because the CI CPU is shared.
"""

import functools
import json
import math
import re
import shutil
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from irujax import export, geometry
from irujax.errors import IrujaxError
from irujax.export.geojson import geojson_dict
from irujax.export.maptr import maptr_dict
from irujax.io import (
    index_dataset,
    read_calibration,
    read_extrinsic,
    read_image,
    read_intrinsics,
    read_pcd,
    read_v2x_map,
)
from irujax.io.map_checks import MAX_MAP_COORD_M
from irujax.io.pcd import MAX_RANGE_M
from irujax.types import FRAME_LIDAR, MapClass, MapElement, VectorMap
from tests.io.builders import INTRINSIC, TO_CAMERA, TO_WORLD, cloud, pcd_bytes
from tests.reliability.corpus import MAP_DOC, SIDE, base_dataset

# examples per property: the default run has examples // QUICK_DIVISOR, -m slow
# examples * LONG_FACTOR (see RELIABILITY.md for the totals)
PCD_EXAMPLES = 1000
JSON_EXAMPLES = 250
MAP_EXAMPLES = 250
INFO_EXAMPLES = 120
IMAGE_EXAMPLES = 200
CLI_EXAMPLES = 100
QUICK_DIVISOR = 5
LONG_FACTOR = 2
SLOW_S = 5.0  # no example may take this long (a hang shows up here, not as a timing check)
PEAK_BYTES = 64 * 1024 * 1024  # nor allocate more than this beyond its input (tracemalloc)

FUZZ = dict(derandomize=True, deadline=None, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                   HealthCheck.function_scoped_fixture])


def _fuzz(examples: int, **strategies):
    """The decorated property as two tests: ``test_x`` (``examples // QUICK_DIVISOR``
    examples, the default run) and ``test_x_long`` (``examples * LONG_FACTOR``, ``-m slow``),
    each a fresh ``@given`` of the same function."""
    def deco(fn):
        def long(*args, **kwargs):
            return fn(*args, **kwargs)

        long = functools.wraps(fn)(long)
        long.__name__ = long.__qualname__ = fn.__name__ + "_long"
        quick = settings(max_examples=max(10, examples // QUICK_DIVISOR), **FUZZ)(
            given(**strategies)(fn))
        globals()[long.__name__] = pytest.mark.slow(
            settings(max_examples=examples * LONG_FACTOR, **FUZZ)(given(**strategies)(long)))
        return quick
    return deco

# -- strategies ------------------------------------------------------------------------------

_rng = np.random.default_rng(11)
_BASE_COLS = cloud(_rng, 13)
_EXTRA_COLS = {**_BASE_COLS, "ring": np.arange(13, dtype=np.uint8),
               "timestamp": np.linspace(1.6e9, 1.6e9 + 0.1, 13)}
SEEDS = [pcd_bytes(c, data=m) for c in (_BASE_COLS, _EXTRA_COLS)
         for m in ("ascii", "binary", "binary_compressed")]

_INTS = st.one_of(st.integers(-3, 40), st.integers(-2**64, 2**64),
                  st.sampled_from([0, 1, 13, 2**31 - 1, 2**31, 2**32, 2**32 + 1, 10**12, 10**18,
                                   10**30]))


def _header_len(data: bytes) -> int:
    i = data.find(b"\nDATA ")
    return len(data) if i < 0 else data.find(b"\n", i + 1) + 1 or len(data)


@st.composite
def mutated_pcd(draw) -> bytes:
    data = bytearray(draw(st.sampled_from(SEEDS)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "flip", "set", "insert", "delete", "number",
                                   "token", "header_flip"]))
        n = len(data)
        if n == 0:
            data += draw(st.binary(max_size=40))
            continue
        h = _header_len(bytes(data))
        if op == "truncate":
            del data[draw(st.integers(0, n - 1)):]
        elif op == "flip":
            i = draw(st.integers(0, n - 1))
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            i = draw(st.integers(0, n - 1))
            chunk = draw(st.binary(min_size=1, max_size=16))
            data[i:i + len(chunk)] = chunk
        elif op == "insert":
            i = draw(st.integers(0, n))
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            i = draw(st.integers(0, n - 1))
            del data[i:i + draw(st.integers(1, 32))]
        elif op == "number":  # a header number replaced by a random or absurd integer
            head = bytes(data[:h])
            spans = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?", head)]
            if spans:
                a, b = draw(st.sampled_from(spans))
                data[a:b] = str(draw(_INTS)).encode()
        elif op == "token":  # a header word replaced by a plausible other one
            head = bytes(data[:h])
            spans = [m.span() for m in re.finditer(rb"[A-Za-z_]+", head)]
            if spans:
                a, b = draw(st.sampled_from(spans))
                data[a:b] = draw(st.sampled_from(
                    [b"F", b"U", b"I", b"X", b"x", b"y", b"z", b"intensity", b"_", b"ascii",
                     b"binary", b"binary_compressed", b"DATA", b"POINTS", b"WIDTH", b"COUNT",
                     b"SIZE", b"TYPE", b"FIELDS", b"", b"nan"]))
        else:  # header_flip: a byte of the header
            i = draw(st.integers(0, max(0, h - 1)))
            data[i] = draw(st.integers(0, 255))
    return bytes(data)


def _finite_json_floats():
    return st.floats(allow_nan=True, allow_infinity=True)


_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(-10**500, 10**500),
    _finite_json_floats(), st.text(max_size=12),
    st.sampled_from(["", "1.5", "nan", "1e400", "-0", " 2183.4 ", "(1, 2)", "None", "²"]))
json_values = st.recursive(
    _scalars,
    lambda children: st.one_of(st.lists(children, max_size=6),
                               st.dictionaries(st.text(max_size=8), children, max_size=5)),
    max_leaves=30)


def _numbers(shape) -> st.SearchStrategy:
    """Nested lists of ``shape`` holding mostly numbers, sometimes anything."""
    leaf = st.one_of(st.floats(-1e4, 1e4), st.integers(-5, 5), _scalars)
    strat = leaf
    for n in reversed(shape):
        strat = st.lists(strat, min_size=max(0, n - 1), max_size=n + 1)
    return strat


@st.composite
def shaped_like(draw, valid: dict, value_strategies: dict) -> dict:
    """``valid`` with a few keys dropped, replaced by shaped or random values, or added."""
    doc = json.loads(json.dumps(valid))
    for _ in range(draw(st.integers(1, 3))):
        keys = sorted(doc)
        op = draw(st.sampled_from(["drop", "shaped", "random", "add"]))
        if op == "drop" and keys:
            del doc[draw(st.sampled_from(keys))]
        elif op == "shaped" and keys:
            k = draw(st.sampled_from(keys))
            doc[k] = draw(value_strategies.get(k, json_values))
        elif op == "random" and keys:
            doc[draw(st.sampled_from(keys))] = draw(json_values)
        else:
            doc[draw(st.text(max_size=6))] = draw(json_values)
    return doc


_INTRINSIC_VALUES = {"cam_K": st.one_of(_numbers((9,)), _numbers((3, 3))),
                     "P": st.one_of(_numbers((12,)), _numbers((3, 4))),
                     "cam_D": _numbers((5,)), "width": _scalars, "height": _scalars}
_EXTRINSIC_VALUES = {"rotation": st.one_of(_numbers((3, 3)), _numbers((9,))),
                     "translation": st.one_of(_numbers((3, 1)), _numbers((3,))),
                     "relative_error": json_values}


def _text_mutation(text: str):
    """A JSON text with a few characters replaced, inserted or cut."""
    return st.lists(st.tuples(st.integers(0, max(0, len(text) - 1)),
                              st.sampled_from(["cut", "set", "insert"]),
                              st.text(max_size=4)), min_size=1, max_size=3).map(
        lambda edits: _apply_text_edits(text, edits))


def _apply_text_edits(text: str, edits) -> str:
    for i, op, s in edits:
        i = min(i, len(text))
        if op == "cut":
            text = text[:i]
        elif op == "set":
            text = text[:i] + s + text[i + len(s):]
        else:
            text = text[:i] + s + text[i:]
    return text


def _dump(obj) -> str:
    return json.dumps(obj, allow_nan=True)


def _write_json_case(path, doc, text_edit: bool, data):
    """Writes ``doc`` as JSON to ``path``, its text mutated further when ``text_edit``;
    returns ``path``."""
    text = _dump(doc)
    if text_edit:
        text = data.draw(_text_mutation(text))
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    return path


# -- helpers ---------------------------------------------------------------------------------


def _only_irujax_errors(fn, *args, **kwargs):
    """Calls ``fn``; returns its result, or None when it raised a one-line ``IrujaxError``.

    The call may not take ``SLOW_S`` or allocate more than ``PEAK_BYTES`` (``tracemalloc``,
    which also sees NumPy's buffers)."""
    t0 = time.perf_counter()
    tracemalloc.start()
    try:
        out = fn(*args, **kwargs)
        event(f"{fn.__name__}: read")
        return out
    except IrujaxError as e:
        text = str(e)
        assert text and "\n" not in text and text.isprintable(), repr(text)
        event(f"{fn.__name__}: {type(e).__name__}")
        return None
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert peak < PEAK_BYTES, f"{peak} bytes allocated"
        assert time.perf_counter() - t0 < SLOW_S, "took too long"


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


# -- PCD -------------------------------------------------------------------------------------


@_fuzz(PCD_EXAMPLES, data=mutated_pcd())
def test_pcd_mutations(scratch, data):
    p = scratch / "m.pcd"
    p.write_bytes(data)
    pc = _only_irujax_errors(read_pcd, p)
    if pc is None:
        return
    n = len(pc)
    assert pc.points.shape == (n, 3) and pc.points.dtype == np.float32
    assert pc.intensity.shape == (n,) and pc.intensity.dtype == np.float32
    assert np.all(np.isfinite(pc.points)) and np.all(np.isfinite(pc.intensity))
    assert np.all(np.sum(pc.points.astype(np.float64) ** 2, axis=1) <= MAX_RANGE_M ** 2)
    assert np.all((pc.intensity >= 0) & (pc.intensity <= 1))
    assert n + pc.num_nan_dropped + pc.num_out_of_range_dropped + pc.num_origin_dropped == \
        pc.width * pc.height
    for v in pc.extra.values():
        assert len(v) == n
    assert (pc.num_nan_dropped > 0) == any("non-finite" in w for w in pc.warnings)
    assert (pc.num_out_of_range_dropped > 0) == any("beyond" in w for w in pc.warnings)
    assert (pc.num_origin_dropped > 0) == any("sensor origin" in w for w in pc.warnings)
    assert not np.any(np.all(pc.points == 0, axis=1))


@st.composite
def random_body_pcd(draw) -> bytes:
    """A valid binary header over random data bytes of the right length: it always decodes, so
    what comes back (NaN, Inf, 1e38, negative or huge intensity, any extra field) is checked."""
    seed = draw(st.sampled_from([s for s in SEEDS if b"DATA binary\n" in s]))
    h = _header_len(seed)
    body = draw(st.binary(min_size=len(seed) - h, max_size=len(seed) - h))
    return seed[:h] + body


@_fuzz(PCD_EXAMPLES // 4, data=random_body_pcd())
def test_pcd_random_data_bytes(scratch, data):
    test_pcd_mutations.hypothesis.inner_test(scratch, data)


# -- calibration -----------------------------------------------------------------------------


def _check_intrinsics(intr) -> None:
    assert intr.K.shape == (3, 3) and np.all(np.isfinite(intr.K))
    assert intr.K[0, 0] > 0 and intr.K[1, 1] > 0
    assert intr.distortion.shape == (5,) and np.all(np.isfinite(intr.distortion))
    if intr.image_size is not None:
        assert all(isinstance(v, int) and v > 0 for v in intr.image_size)


def _check_extrinsic(ext) -> None:
    assert ext.T.shape == (4, 4) and np.all(np.isfinite(ext.T)) and ext.det > 0
    assert all(math.isfinite(v) for v in ext.relative_error)


@_fuzz(JSON_EXAMPLES, doc=st.one_of(json_values, shaped_like(INTRINSIC, _INTRINSIC_VALUES)),
       text_edit=st.booleans(), data=st.data())
def test_intrinsics(scratch, doc, text_edit, data):
    p = _write_json_case(scratch / "intrinsic.json", doc, text_edit, data)
    intr = _only_irujax_errors(read_intrinsics, p, notes=[])
    if intr is not None:
        _check_intrinsics(intr)


@_fuzz(JSON_EXAMPLES,
       doc=st.one_of(json_values, shaped_like(TO_CAMERA, _EXTRINSIC_VALUES),
                     shaped_like(TO_WORLD, _EXTRINSIC_VALUES),
                     shaped_like({"transform": TO_CAMERA}, {"transform": json_values})),
       text_edit=st.booleans(), data=st.data())
def test_extrinsics_and_calibration(scratch, doc, text_edit, data):
    p = _write_json_case(scratch / "extrinsic.json", doc, text_edit, data)
    ext = _only_irujax_errors(read_extrinsic, p, notes=[])
    if ext is not None:
        _check_extrinsic(ext)
    good_intr = scratch / "good_intrinsic.json"
    good_intr.write_text(json.dumps(INTRINSIC))
    good_cam = scratch / "good_camera.json"
    good_cam.write_text(json.dumps(TO_CAMERA))
    for cam, world in ((p, None), (good_cam, p)):
        cal = _only_irujax_errors(read_calibration, good_intr, cam, world, notes=[])
        if cal is not None:
            assert np.all(np.isfinite(cal.projection))
            if world is not None:  # z up within 60 degrees
                assert cal.T_world_lidar_rigid[2, 2] >= 0.5 - 1e-12


# -- map -------------------------------------------------------------------------------------

_point = st.one_of(
    st.tuples(st.floats(-1e9, 1e9), st.floats(-1e9, 1e9)).map(lambda t: f"({t[0]}, {t[1]})"),
    st.tuples(st.floats(allow_nan=True), st.floats(allow_nan=True)).map(list),
    st.lists(st.one_of(st.integers(-10**400, 10**400), st.floats()), max_size=3),
    st.text(max_size=14), _scalars)
_polyline = st.one_of(st.lists(_point, max_size=6), _scalars, json_values)
_element = st.dictionaries(
    st.sampled_from(["left_boundary", "right_boundary", "centerline", "polygon", "lane_type",
                     "l_neighbor_id"]), _polyline, max_size=4)
_layer = st.one_of(st.dictionaries(st.text(max_size=6), st.one_of(_element, json_values),
                                   max_size=4), json_values)
map_docs = st.one_of(
    json_values,
    st.dictionaries(st.sampled_from(["LANE", "STOPLINE", "CROSSWALK", "JUNCTION", "version"]),
                    _layer, max_size=5),
    shaped_like(MAP_DOC, {k: _layer for k in MAP_DOC}))

_T_WORLD = geometry.make_transform(np.array(TO_WORLD["rotation"]),
                                   np.array(TO_WORLD["translation"]).reshape(3))


@_fuzz(MAP_EXAMPLES, doc=map_docs, text_edit=st.booleans(), data=st.data())
def test_map(scratch, doc, text_edit, data):
    p = _write_json_case(scratch / "map.json", doc, text_edit, data)
    world = _only_irujax_errors(read_v2x_map, p)
    local = _only_irujax_errors(read_v2x_map, p, T_world_lidar=_T_WORLD, ground_z=-1.7)
    assert (world is None) == (local is None)
    if world is not None:
        assert len(world.elements) == len(local.elements)
        for e in (*world.elements, *local.elements):
            assert np.all(np.isfinite(e.points))
            assert len(e.points) >= (3 if e.is_polygon else 2)
        _check_map(world)


def _check_map(vmap) -> None:
    for e in vmap.elements:
        assert np.all(np.isfinite(e.points)), e.element_id
        assert np.max(np.abs(e.points)) <= MAX_MAP_COORD_M
        assert len(e.points) >= (3 if e.is_polygon else 2)
    assert all(isinstance(n, str) and "\n" not in n for n in vmap.meta.get("warnings", ()))


# -- GeoJSON, MapTR and Lanelet2 OSM maps (irujax.export) --------------------------------------

_ELEMENTS = (
    MapElement(MapClass.LANE_DIVIDER, np.array([[20.0, -3.0], [50.0, -3.0], [60.0, -2.5]]),
               element_id="d1", attributes={"style": "dashed"}),
    MapElement(MapClass.STOP_LINE, np.array([[52.0, -6.0], [52.0, 0.0]]), element_id="s1"),
    MapElement(MapClass.PED_CROSSING, np.array([[30.0, 0.0], [34.0, 0.0], [34.0, 5.0],
                                                [30.0, 5.0]]), element_id="c1"),
)
_VMAP = VectorMap(_ELEMENTS, frame=FRAME_LIDAR)
_ORIGIN = (39.79, 116.49)
GEOJSON_SEEDS = [geojson_dict(_VMAP), geojson_dict(_VMAP, origin_latlon=_ORIGIN)]
MAPTR_SEED = maptr_dict(_VMAP, sample_token="t0", patch_center=(40.0, 0.0))

_coordinate = st.one_of(st.floats(-1e3, 1e3), st.floats(allow_nan=True, allow_infinity=True),
                        st.integers(-10**400, 10**400), st.sampled_from([1e9, -1e12, 1e300]),
                        _scalars)
_position = st.one_of(st.lists(_coordinate, min_size=2, max_size=3), _scalars, json_values)
_positions = st.one_of(st.lists(_position, max_size=6), st.lists(st.lists(_position, max_size=5),
                                                                 max_size=3), json_values)


@st.composite
def mutated_geojson(draw) -> object:
    if draw(st.integers(0, 9)) == 0:
        return draw(json_values)
    doc = json.loads(json.dumps(draw(st.sampled_from(GEOJSON_SEEDS))))
    feats = doc["features"]
    for _ in range(draw(st.integers(1, 4))):
        f = feats[draw(st.integers(0, len(feats) - 1))] if feats else {}
        f = f if isinstance(f, dict) else {}  # a feature an earlier edit made garbage
        op = draw(st.sampled_from(["coords", "geometry", "prop", "feature", "top", "drop"]))
        if op == "coords" and isinstance(f.get("geometry"), dict):
            f["geometry"]["coordinates"] = draw(_positions)
        elif op == "geometry" and f:
            f["geometry"] = draw(st.one_of(json_values, st.fixed_dictionaries({
                "type": st.sampled_from(["LineString", "MultiLineString", "Polygon",
                                         "MultiPolygon", "Point", "x"]),
                "coordinates": _positions})))
        elif op == "prop" and f:
            props = f.setdefault("properties", {})
            if isinstance(props, dict):
                props[draw(st.sampled_from(["class", "class_id", "confidence", "frames_used",
                                            "source", "irujax:up_m", "attributes", "style"]))] = \
                    draw(st.one_of(_scalars, json_values, st.sampled_from(
                        ["stop_line", "ped_crossing", "lane_divider", "background", 1, 3])))
        elif op == "feature" and feats:
            feats[draw(st.integers(0, len(feats) - 1))] = draw(json_values)
        elif op == "top":
            doc[draw(st.sampled_from(["type", "features", "irujax:frame", "irujax:meta",
                                      "irujax:origin_latlon", "irujax:rotation_enu_from_source",
                                      "irujax:source_frame"]))] = draw(json_values)
        elif feats:
            del feats[draw(st.integers(0, len(feats) - 1))]
    return doc


@_fuzz(MAP_EXAMPLES, doc=mutated_geojson(), text_edit=st.booleans(), data=st.data())
def test_geojson(scratch, doc, text_edit, data):
    p = _write_json_case(scratch / "map.geojson", doc, text_edit, data)
    for kw in ({}, {"T_world_lidar": _T_WORLD}):
        vmap = _only_irujax_errors(export.read_map, p, **kw)
        if vmap is not None:
            _check_map(vmap)


@st.composite
def mutated_maptr(draw) -> object:
    if draw(st.integers(0, 9)) == 0:
        return draw(json_values)
    doc = json.loads(json.dumps(MAPTR_SEED))
    vectors = doc["results"][0]["vectors"]
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["pts", "key", "vector", "meta", "results"]))
        v = vectors[draw(st.integers(0, len(vectors) - 1))] if vectors else None
        if op == "pts" and isinstance(v, dict):
            v["pts"] = draw(_positions)
        elif op == "key" and isinstance(v, dict):
            v[draw(st.sampled_from(["type", "pts_num", "confidence_level", "irujax:source",
                                    "irujax:attributes", "irujax:frames_used",
                                    "irujax:element_id"]))] = draw(st.one_of(
                                        _scalars, json_values, st.integers(-2, 4)))
        elif op == "vector" and vectors:
            vectors[draw(st.integers(0, len(vectors) - 1))] = draw(json_values)
        elif op == "meta":
            doc["meta"][draw(st.sampled_from(["irujax:frame", "irujax:patch_center"]))] = \
                draw(st.one_of(json_values, st.lists(_coordinate, max_size=3)))
        else:
            doc["results"].append({"sample_token": draw(st.text(max_size=4)),
                                   "vectors": draw(json_values)})
    return doc


@_fuzz(MAP_EXAMPLES, doc=mutated_maptr(), text_edit=st.booleans(), data=st.data())
def test_maptr(scratch, doc, text_edit, data):
    p = _write_json_case(scratch / "map_maptr.json", doc, text_edit, data)
    maps = _only_irujax_errors(export.read_maptr_json, p)
    for vmap in (maps or {}).values():
        _check_map(vmap)


def _osm_seed() -> str:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        return export.write_lanelet2_osm(Path(d) / "m.osm", _VMAP,
                                         origin_latlon=_ORIGIN).read_text()


_OSM_VALUES = st.one_of(st.sampled_from(["nan", "inf", "-1", "", "abc", "1e400", "91", "1e12",
                                         "0", "180.5", "999999999999999999999", "-0"]),
                        st.floats().map(repr), st.text(max_size=6))


@st.composite
def mutated_osm(draw, seed: str) -> str:
    text = seed
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["value", "value", "cut", "line", "dup", "tag", "text"]))
        lines = text.split("\n")
        if op == "value":  # an attribute value (lat, lon, ele, id, ref, k, v, ...) replaced
            spans = [m.span(1) for m in re.finditer(r'="([^"]*)"', text)]
            if spans:
                a, b = draw(st.sampled_from(spans))
                text = text[:a] + draw(_OSM_VALUES).replace('"', "'") + text[b:]
        elif op == "cut":
            text = text[:draw(st.integers(0, len(text)))]
        elif op == "line" and lines:
            del lines[draw(st.integers(0, len(lines) - 1))]
            text = "\n".join(lines)
        elif op == "dup" and lines:
            i = draw(st.integers(0, len(lines) - 1))
            lines.insert(i, lines[i])
            text = "\n".join(lines)
        elif op == "tag" and len(lines) > 3:
            i = draw(st.integers(2, len(lines) - 2))
            k = draw(st.sampled_from(["irujax:confidence", "irujax:frames_used", "type",
                                      "subtype", "irujax:frame", "ele"]))
            lines.insert(i, f'    <tag k="{k}" v="{draw(_OSM_VALUES).replace(chr(34), "")}" />')
            text = "\n".join(lines)
        else:
            i = draw(st.integers(0, len(text)))
            text = text[:i] + draw(st.text(max_size=8)) + text[i:]
    return text


@pytest.fixture(scope="module")
def osm_seed() -> str:
    pytest.importorskip("lanelet2")
    return _osm_seed()


@_fuzz(MAP_EXAMPLES, data=st.data())
def test_lanelet2_osm(scratch, osm_seed, data):
    text = data.draw(mutated_osm(osm_seed))
    p = scratch / "map.osm"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    vmap = _only_irujax_errors(export.read_map, p, origin_latlon=_ORIGIN)
    if vmap is not None:
        _check_map(vmap)


# -- data_info.json --------------------------------------------------------------------------

_INFO_KEYS = ["image_path", "pointcloud_path", "calib_camera_intrinsic_path",
              "calib_virtuallidar_to_camera_path", "calib_virtuallidar_to_world_path",
              "frame_id", "sequence_id", "image_timestamp", "pointcloud_timestamp",
              "intersection_loc", "valid_frames_splits", "num_frames", "batch_id"]
_info_values = st.one_of(
    json_values, st.sampled_from(["../x", "/etc/hostname", "image/000000.jpg",
                                  "velodyne/000002.pcd", "infrastructure-side/image/000001.jpg",
                                  "image/../../../x.jpg", "image", "000001", "0000", "yizhuang06",
                                  "../maps/yizhuang06", "1626155124000000", "-1"]),
    st.integers(-2, 10**17))


@st.composite
def mutated_info(draw, entries: list) -> object:
    if draw(st.integers(0, 9)) == 0:
        return draw(json_values)
    doc = json.loads(json.dumps(entries))
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(doc) - 1)) if doc else 0
        op = draw(st.sampled_from(["set", "set", "drop", "swap", "remove", "dup"]))
        if not doc:
            break
        if op == "set":
            doc[i][draw(st.sampled_from(_INFO_KEYS))] = draw(_info_values)
        elif op == "drop":
            doc[i].pop(draw(st.sampled_from(_INFO_KEYS)), None)
        elif op == "swap":
            j = draw(st.integers(0, len(doc) - 1))
            doc[i], doc[j] = doc[j], doc[i]
        elif op == "remove":
            del doc[i]
        else:
            doc.append(json.loads(json.dumps(doc[i])))
    return doc


@pytest.fixture(scope="module")
def info_root(tmp_path_factory) -> tuple[Path, list]:
    root = base_dataset(tmp_path_factory.mktemp("info") / "V2X-Seq-SPD")
    info = root / "infrastructure-side" / "data_info.json"
    return root, json.loads(info.read_text())


@_fuzz(INFO_EXAMPLES, data=st.data())
def test_data_info(info_root, data):
    root, entries = info_root
    doc = data.draw(mutated_info(entries))
    info = root / "infrastructure-side" / "data_info.json"
    info.write_text(_dump(doc), encoding="utf-8", errors="surrogatepass")
    idx = _only_irujax_errors(index_dataset, root)
    if idx is None:
        return
    real_root = root.resolve()
    for s in idx.sequences:
        assert len(s.records) >= 1
        for r in s.records:
            for p in (r.image_path, r.pointcloud_path):
                assert p.resolve().is_relative_to(real_root), p  # no link in this dataset
                assert p.is_file()
            assert np.all(np.isfinite(r.calibration.projection))


# -- images ----------------------------------------------------------------------------------


def _image_seed(fmt: str, mode: str) -> bytes:
    import io

    from PIL import Image

    a = np.random.default_rng(2).integers(0, 256, size=(48, 64, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a).convert(mode).save(buf, format=fmt)
    return buf.getvalue()


IMAGE_SEEDS = [_image_seed("JPEG", "RGB"), _image_seed("JPEG", "L"), _image_seed("PNG", "RGB"),
               _image_seed("PNG", "P"), _image_seed("JPEG", "CMYK")]


@st.composite
def mutated_image(draw) -> bytes:
    data = bytearray(draw(st.sampled_from(IMAGE_SEEDS)))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["truncate", "flip", "set", "delete"]))
        n = len(data)
        if n == 0:
            break
        i = draw(st.integers(0, n - 1))
        if op == "truncate":
            del data[i:]
        elif op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            chunk = draw(st.binary(min_size=1, max_size=8))
            data[i:i + len(chunk)] = chunk
        else:
            del data[i:i + draw(st.integers(1, 64))]
    return bytes(data)


@_fuzz(IMAGE_EXAMPLES, data=mutated_image(), check_size=st.integers(0, 3))
def test_image_mutations(scratch, data, check_size):
    p = scratch / "m.jpg"
    p.write_bytes(data)
    notes: list[str] = []
    size = None if check_size == 0 else (64, 48)
    image = _only_irujax_errors(read_image, p, expected_size=size, notes=notes)
    if image is not None:
        assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
        assert size is None or image.shape[:2] == (48, 64)
        assert all("\n" not in n for n in notes)


# -- the whole command -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def cli_root(tmp_path_factory) -> tuple[Path, Path]:
    template = base_dataset(tmp_path_factory.mktemp("cli-template") / "V2X-Seq-SPD")
    root = tmp_path_factory.mktemp("cli") / "V2X-Seq-SPD"
    shutil.copytree(template, root)
    return template, root


_FRAME_FILES = {  # relative path -> strategy of replacement content (bytes)
    f"{SIDE}/calib/camera_intrinsic/000001.json":
        shaped_like(INTRINSIC, _INTRINSIC_VALUES).map(lambda d: _dump(d).encode()),
    f"{SIDE}/calib/virtuallidar_to_camera/000001.json":
        shaped_like(TO_CAMERA, _EXTRINSIC_VALUES).map(lambda d: _dump(d).encode()),
    f"{SIDE}/calib/virtuallidar_to_world/000001.json":
        shaped_like(TO_WORLD, _EXTRINSIC_VALUES).map(lambda d: _dump(d).encode()),
    "maps/yizhuang06.json": map_docs.map(lambda d: _dump(d).encode()),
    f"{SIDE}/velodyne/000001.pcd": mutated_pcd(),
    f"{SIDE}/image/000001.jpg": mutated_image(),
}


def _listing(top: Path) -> list[tuple[str, int]]:
    return sorted((str(p.relative_to(top)), p.stat().st_size) for p in top.rglob("*"))


@_fuzz(CLI_EXAMPLES, data=st.data())
def test_info_command(cli_root, data):
    """``irujax info`` over a dataset with a few of frame 000001's files fuzzed: exit 0 with a
    JSON report and a silent stderr, or exit 2 with one error line; never anything else."""
    import contextlib
    import io

    from irujax.cli import main

    template, root = cli_root
    for rel in _FRAME_FILES:
        shutil.copyfile(template / rel, root / rel)
    chosen = data.draw(st.lists(st.sampled_from(sorted(_FRAME_FILES)), min_size=1, max_size=2,
                                unique=True))
    for rel in chosen:
        (root / rel).write_bytes(data.draw(_FRAME_FILES[rel]))
    before = _listing(root.parent)
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["info", str(root), "--all", "--json"])
    assert time.perf_counter() - t0 < SLOW_S
    assert _listing(root.parent) == before
    out, err = out.getvalue(), err.getvalue()
    event(f"info: exit {rc}")
    if rc == 0:
        assert err == "", err
        assert json.loads(out)["num_frames"] >= 1
    else:
        assert rc == 2, (rc, err)
        lines = err.splitlines()
        assert out == "" and len(lines) == 1 and lines[0].startswith("irujax: error: "), err
