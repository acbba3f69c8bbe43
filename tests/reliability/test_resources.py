"""Absurd sizes in headers never turn into allocations, endless reads or long loops.

Each hostile input is read under ``tracemalloc`` (which sees NumPy buffers and Python bytes,
python-lzf's output buffer included) and must fail with an ``IrujaxError`` while the peak of
traced memory stays below ``PEAK_LIMIT`` and the wall clock below ``TIME_LIMIT_S``.
"""

import io
import struct
import time
import tracemalloc
import zlib

import numpy as np
import pytest
from PIL import Image

from irujax.errors import DataFormatError, IrujaxError
from irujax.io import read_image, read_intrinsics, read_pcd, read_v2x_map
from irujax.io import pcd as pcd_module
from tests.io.builders import cloud, pcd_bytes

PEAK_LIMIT = 8 * 1024 * 1024  # bytes; the inputs themselves are a few KB
TIME_LIMIT_S = 5.0


def _cols(n=21):
    return cloud(np.random.default_rng(5), n)


def _header_end(data: bytes) -> int:
    i = data.index(b"\nDATA ")
    return data.index(b"\n", i + 1) + 1


def _claims(data: bytes, n: int) -> bytes:
    return data.replace(b"WIDTH 21", f"WIDTH {n}".encode()).replace(
        b"POINTS 21", f"POINTS {n}".encode())


def _compressed_claiming(n: int, *, row: int = 16) -> bytes:
    data = pcd_bytes(_cols(), data="binary_compressed")
    h = _header_end(data)
    comp = struct.unpack("<I", data[h:h + 4])[0]
    return _claims(data[:h], n) + struct.pack("<II", comp, (n * row) % 2**32) + data[h + 8:]


def _png_claiming(width: int, height: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(buf, format="PNG")
    png = bytearray(buf.getvalue())
    ihdr = struct.pack(">II", width, height) + bytes(png[24:29])
    png[16:29] = ihdr
    png[29:33] = struct.pack(">I", zlib.crc32(b"IHDR" + ihdr) & 0xFFFFFFFF)
    return bytes(png)


def _jpeg_claiming(width: int, height: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(buf, format="JPEG")
    jpg = bytearray(buf.getvalue())
    sof = jpg.index(b"\xff\xc0")
    jpg[sof + 5:sof + 9] = struct.pack(">HH", height, width)
    return bytes(jpg)


HOSTILE = {
    # name: (file name, bytes, reader)
    "pcd binary claims 1e12 points": ("a.pcd", _claims(pcd_bytes(_cols()), 10**12), read_pcd),
    "pcd ascii claims 1e12 points": ("b.pcd", _claims(pcd_bytes(_cols(), data="ascii"), 10**12),
                                     read_pcd),
    "pcd compressed claims 1e12 points": ("c.pcd", _compressed_claiming(10**12), read_pcd),
    "pcd compressed claims 2.5e8 points, size word agrees": (
        "d.pcd", _compressed_claiming(250_000_000), read_pcd),
    "pcd organized 1e6 x 1e6": ("e.pcd", pcd_bytes(_cols()).replace(
        b"WIDTH 21\nHEIGHT 1", b"WIDTH 1000000\nHEIGHT 1000000").replace(
        b"POINTS 21", b"POINTS 1000000000000"), read_pcd),
    "pcd COUNT 1e9 on an extra field": ("f.pcd", pcd_bytes({**_cols(), "t": np.zeros(21)})
                                        .replace(b"COUNT 1 1 1 1 1", b"COUNT 1 1 1 1 1000000000"),
                                        read_pcd),
    "pcd 60000 fields": ("g.pcd", b"VERSION 0.7\nFIELDS " + b" ".join(
        b"f%d" % i for i in range(60000)) + b"\nSIZE 4\nTYPE F\nWIDTH 1\nDATA binary\n", read_pcd),
    "pcd header without newline, 1 MB": ("h.pcd", b"# " + b"x" * 1_000_000, read_pcd),
    "png header claims 100000 x 100000": ("i.png", _png_claiming(100_000, 100_000), read_image),
    "jpeg header claims 65000 x 65000": ("j.jpg", _jpeg_claiming(65_000, 65_000), read_image),
    "json nested 1e6 deep": ("k.json", b"[" * 1_000_000, read_intrinsics),
    "map json nested 1e5 deep": ("l.json", b'{"LANE": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
                                 read_v2x_map),
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_sizes_fail_fast_and_small(tmp_path, name):
    fname, data, reader = HOSTILE[name]
    p = tmp_path / fname
    p.write_bytes(data)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(IrujaxError) as e:
            reader(p)
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak - len(data) < PEAK_LIMIT, (name, peak, str(e.value))
    assert elapsed < TIME_LIMIT_S, (name, elapsed)
    assert e.value.path == p and "\n" not in str(e.value)


@pytest.mark.parametrize("reader", [read_pcd, read_intrinsics, read_image, read_v2x_map])
def test_devices_and_fifos_are_not_read(tmp_path, reader):
    """A path to /dev/zero (endless) or to a FIFO (blocks forever) is refused before reading."""
    import os

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for p in ("/dev/zero", fifo):
        t0 = time.perf_counter()
        with pytest.raises(DataFormatError, match="not a regular file"):
            reader(p)
        assert time.perf_counter() - t0 < TIME_LIMIT_S


def test_files_over_the_size_limit_are_refused_unread(tmp_path, monkeypatch):
    p = tmp_path / "big.pcd"
    p.write_bytes(pcd_bytes(_cols()))
    monkeypatch.setattr(pcd_module, "MAX_FILE_BYTES", 100)
    with pytest.raises(DataFormatError, match="more than any point cloud file should hold"):
        read_pcd(p)
