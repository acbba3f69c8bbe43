"""PCD reader and writer against files written by an independent test writer."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from irujax.errors import DataFormatError, MissingDataError
from irujax.io import encode_pcd, read_pcd, write_pcd
from tests.io.builders import cloud, pcd_bytes


def _write(tmp_path, data, name="c.pcd"):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def _xyz(cols):
    return np.stack([cols["x"], cols["y"], cols["z"]], axis=1)


@pytest.mark.parametrize("mode", ["ascii", "binary", "binary_compressed"])
def test_reads_every_data_mode_exactly(tmp_path, rng, mode):
    cols = cloud(rng, 57)
    pc = read_pcd(_write(tmp_path, pcd_bytes(cols, data=mode)))
    assert pc.data_mode == mode and pc.fields == ("x", "y", "z", "intensity")
    assert pc.points.dtype == np.float32 and pc.points.shape == (57, 3)
    assert np.array_equal(pc.points, _xyz(cols))
    # k/255 floats in [0, 1] (the real DAIR-V2X-C infrastructure scans) are kept as stored
    assert pc.intensity_scale == 1.0 and np.array_equal(pc.intensity, cols["intensity"])
    assert pc.num_nan_dropped == 0 and (pc.width, pc.height) == (57, 1)


def test_vehicle_side_extra_fields_uint8_intensity(tmp_path, rng):
    """DAIR-V2X-C vehicle scans: FIELDS x y z intensity timestamp, SIZE 4 4 4 1 8, TYPE F F F U F.
    """
    n = 40
    cols = cloud(rng, n)
    cols["intensity"] = rng.integers(1, 255, size=n).astype(np.uint8)
    cols["timestamp"] = 1626241146.809019 + np.linspace(0, 0.098, n)
    for mode in ("binary", "binary_compressed", "ascii"):
        pc = read_pcd(_write(tmp_path, pcd_bytes(cols, data=mode)))
        assert pc.fields == ("x", "y", "z", "intensity", "timestamp")
        assert pc.intensity_scale == pytest.approx(1 / 255)
        np.testing.assert_allclose(pc.intensity, cols["intensity"] / 255.0, rtol=1e-6)
        assert pc.extra["timestamp"].dtype == np.float64
        np.testing.assert_array_equal(pc.extra["timestamp"], cols["timestamp"])
        assert np.array_equal(pc.points, _xyz(cols))


def test_organized_ascii_with_nan_rows(tmp_path, rng):
    """Like the real 80-beam roadside scan: HEIGHT 80 style organized, ascii 'nan' tokens."""
    w, h = 6, 4
    cols = cloud(rng, w * h, intensity="byte")
    bad = np.array([0, 5, 11, 23])
    for a in ("x", "y", "z"):
        cols[a][bad] = np.nan
    cols["intensity"][7] = np.inf  # a non-finite intensity also drops the row
    pc = read_pcd(_write(tmp_path, pcd_bytes(cols, data="ascii", height=h)))
    keep = np.setdiff1d(np.arange(w * h), np.r_[bad, 7])
    assert (pc.width, pc.height) == (w, h) and pc.num_nan_dropped == 5
    assert np.array_equal(pc.points, _xyz(cols)[keep])
    assert pc.intensity_scale == pytest.approx(1 / 255)  # float 0-255 data
    np.testing.assert_allclose(pc.intensity, cols["intensity"][keep] / 255.0, rtol=1e-6)
    assert any("5 of 24 points" in w for w in pc.warnings)


def test_intensity_scales(tmp_path, rng):
    base = cloud(rng, 10)
    cases = [  # (intensity column, expected scale)
        (np.linspace(0, 1, 10).astype(np.float32), 1.0),
        (np.linspace(0, 251, 10).astype(np.float32), 1 / 255),
        (np.linspace(0, 4000, 10).astype(np.float32), 1 / 65535),
        (np.arange(10, dtype=np.uint8), 1 / 255),  # integers are never "already normalized"
        (np.linspace(0, 60000, 10).astype(np.uint16), 1 / 65535),
    ]
    for k, (inten, scale) in enumerate(cases):
        pc = read_pcd(_write(tmp_path, pcd_bytes({**base, "intensity": inten}), f"{k}.pcd"))
        assert pc.intensity_scale == pytest.approx(scale)
        np.testing.assert_allclose(pc.intensity, inten.astype(np.float64) * scale, rtol=1e-6)
        assert pc.intensity.min() >= 0 and pc.intensity.max() <= 1
    for inten in (np.full(10, -1.0, np.float32), np.full(10, 1e6, np.float32)):
        with pytest.raises(DataFormatError, match="intensity"):
            read_pcd(_write(tmp_path, pcd_bytes({**base, "intensity": inten}), "bad.pcd"))


def test_xyz_only_cloud(tmp_path, rng):
    cols = cloud(rng, 9)
    del cols["intensity"]
    p = _write(tmp_path, pcd_bytes(cols, data="binary"))
    with pytest.raises(DataFormatError) as e:
        read_pcd(p)
    assert e.value.field == "intensity" and "no intensity field" in str(e.value)
    pc = read_pcd(p, missing_intensity="zeros")
    assert np.array_equal(pc.intensity, np.zeros(9, np.float32)) and pc.warnings
    assert pc.intensity_scale == 0.0


def test_float64_xyz_no_count_line_and_pcl_padding(tmp_path, rng):
    cols = cloud(rng, 12)
    cols64 = {**cols, "x": cols["x"].astype(np.float64)}
    pc = read_pcd(_write(tmp_path, pcd_bytes(cols64, count=False)))
    assert pc.points.dtype == np.float32 and np.array_equal(pc.points, _xyz(cols))
    # PCL's binary_compressed writer leaves zero bytes after the LZF block (real DAIR files)
    padded = pcd_bytes(cols, data="binary_compressed", tail=b"\0" * 3897)
    assert np.array_equal(read_pcd(_write(tmp_path, padded, "p.pcd")).points, _xyz(cols))
    # ascii with runs of spaces
    spaced = pcd_bytes(cols, data="ascii", ascii_sep="   ")
    assert np.array_equal(read_pcd(_write(tmp_path, spaced, "s.pcd")).points, _xyz(cols))


def test_empty_cloud(tmp_path):
    empty = {k: np.zeros(0, np.float32) for k in ("x", "y", "z", "intensity")}
    for mode in ("ascii", "binary", "binary_compressed"):
        pc = read_pcd(_write(tmp_path, pcd_bytes(empty, data=mode)))
        assert pc.points.shape == (0, 3) and pc.intensity.shape == (0,)


def _malformed(rng):
    cols = cloud(rng, 10)
    good_bin = pcd_bytes(cols, data="binary")
    good_cmp = pcd_bytes(cols, data="binary_compressed")
    head_end = good_bin.index(b"DATA binary\n") + len(b"DATA binary\n")
    cmp_end = good_cmp.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    comp_len = struct.unpack("<I", good_cmp[cmp_end:cmp_end + 4])[0]
    corrupt = bytearray(good_cmp)
    corrupt[cmp_end + 8:cmp_end + 8 + comp_len] = b"\xff" * comp_len
    return {
        # name: (bytes, field the error must name)
        "truncated binary mid-row": (good_bin[:-7], "DATA"),
        "truncated binary at a row boundary": (good_bin[:-32], "DATA"),
        "truncated compressed": (good_cmp[:-5], "DATA"),
        "header only": (good_bin[:head_end], "DATA"),
        "no DATA line": (good_bin[:head_end - 12], "DATA"),
        "POINTS lies": (pcd_bytes(cols, points=12), "POINTS"),
        "WIDTH lies": (pcd_bytes(cols, width=8, points=8), "POINTS"),
        "WIDTH lies (compressed)": (pcd_bytes(cols, data="binary_compressed", width=9, points=9),
                                    "POINTS"),
        "ascii POINTS lies": (pcd_bytes(cols, data="ascii", points=11, width=11), "POINTS"),
        "SIZE wrong for TYPE": (pcd_bytes(cols, size=[4, 4, 4, 2]), "SIZE"),
        "unknown TYPE": (pcd_bytes(cols, type_=["F", "F", "F", "X"]), "TYPE"),
        "SIZE entries missing": (pcd_bytes(cols, size=[4, 4, 4]), "SIZE"),
        "SIZE changes the row length": (pcd_bytes(cols, size=[4, 4, 8, 4]), "DATA"),
        "corrupt LZF": (bytes(corrupt), "DATA"),
        "garbage": (b"\x89PNG\r\n\x1a\n" + bytes(range(200)), "header"),
        "empty file": (b"", "header"),
        "bad DATA mode": (good_bin.replace(b"DATA binary", b"DATA zipped"), "DATA"),
        "no z field": (pcd_bytes({"x": cols["x"], "y": cols["y"], "intensity": cols["intensity"]}),
                       "FIELDS"),
    }


def test_malformed_files_raise_one_line_errors(tmp_path, rng):
    for name, (data, field) in _malformed(rng).items():
        p = _write(tmp_path, data, "bad.pcd")
        with pytest.raises(DataFormatError) as e:
            read_pcd(p)
        assert e.value.field == field, (name, str(e.value))
        assert e.value.path == p and "\n" not in str(e.value), name
    with pytest.raises(MissingDataError):
        read_pcd(tmp_path / "nope.pcd")


def test_writer_header_and_determinism(tmp_path, rng):
    pts = rng.normal(size=(5, 3)).astype(np.float32)
    inten = np.linspace(0, 1, 5).astype(np.float32)
    data = encode_pcd(pts, inten)
    assert data.startswith(
        b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity\n"
        b"SIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 5\nHEIGHT 1\n"
        b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 5\nDATA binary_compressed\n")
    assert data == encode_pcd(pts.astype(np.float64), inten)
    p = write_pcd(tmp_path / "w.pcd", pts, inten)
    assert p.read_bytes() == data
    # random floats do not compress; the DATA mode must still be what was asked for
    noise = rng.normal(size=(300, 3)).astype(np.float32)
    pc = read_pcd(write_pcd(tmp_path / "n.pcd", noise, rng.random(300)))
    assert pc.data_mode == "binary_compressed" and np.array_equal(pc.points, noise)
    for bad in (dict(points=np.zeros((3, 2))), dict(intensity=np.full(5, 1.5)),
                dict(points=np.full((5, 3), np.inf))):
        kw = {"points": pts, "intensity": inten, **bad}
        with pytest.raises(ValueError):
            encode_pcd(kw["points"], kw["intensity"])


_f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(pts=hnp.arrays(np.float32, st.tuples(st.integers(0, 20), st.just(3)), elements=_f32),
       mode=st.sampled_from(["ascii", "binary", "binary_compressed"]))
def test_write_read_round_trip_is_bit_exact(tmp_path_factory, pts, mode):
    inten = (np.arange(len(pts)) % 256 / 255.0).astype(np.float32)
    p = tmp_path_factory.mktemp("rt") / "r.pcd"
    write_pcd(p, pts, inten, data=mode)
    pc = read_pcd(p, max_range_m=None)  # the codec: every float32, far points included
    assert pc.points.tobytes() == pts.tobytes()  # -0.0, subnormals and 3e38 included
    assert pc.intensity.tobytes() == inten.tobytes() or not len(pts)
