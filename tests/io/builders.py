"""Hand-built test inputs, written without irujax's own writers.

- ``pcd_bytes``: a tiny independent PCD writer (struct packing for binary, python-lzf for
  binary_compressed, ``repr`` text for ascii) that can also lie in its header on purpose.
- ``make_spd`` / ``make_dair_c`` / ``make_dair_i``: dataset folders whose ``data_info.json``
  and calibration files are literal dicts with the key names of the SPD format, JPEGs from Pillow.
"""

import io
import json
import struct
from pathlib import Path

import lzf
import numpy as np
from PIL import Image

_CODES = {("f", 4): "f", ("f", 8): "d", ("u", 1): "B", ("u", 2): "H", ("u", 4): "I",
          ("i", 1): "b", ("i", 2): "h", ("i", 4): "i"}


def pcd_bytes(columns, *, data="binary", width=None, height=1, points=None, size=None,
              type_=None, count=True, tail=b"", comment=True, ascii_sep=" "):
    """PCD bytes for ``columns`` ({field: 1-D array}); header values can be overridden."""
    names = list(columns)
    arrs = [np.asarray(c) for c in columns.values()]
    n = len(arrs[0])
    sizes = [a.dtype.itemsize for a in arrs] if size is None else size
    types = [a.dtype.kind.upper() for a in arrs] if type_ is None else type_
    lines = ["# .PCD v0.7 - Point Cloud Data file format"] if comment else []
    lines += ["VERSION 0.7", "FIELDS " + " ".join(names), "SIZE " + " ".join(map(str, sizes)),
              "TYPE " + " ".join(types)]
    if count:
        lines.append("COUNT " + " ".join("1" for _ in names))
    lines += [f"WIDTH {n // height if width is None else width}", f"HEIGHT {height}",
              "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n if points is None else points}",
              f"DATA {data}"]
    head = ("\n".join(lines) + "\n").encode()
    codes = [_CODES[(a.dtype.kind, a.dtype.itemsize)] for a in arrs]
    if data == "binary":
        fmt = "<" + "".join(codes)
        body = b"".join(struct.pack(fmt, *row) for row in zip(*[a.tolist() for a in arrs]))
    elif data == "binary_compressed":
        raw = b"".join(struct.pack(f"<{n}{c}", *a.tolist()) for a, c in zip(arrs, codes))
        comp = lzf.compress(raw, 2 * len(raw) + 64) if raw else b""
        body = struct.pack("<II", len(comp), len(raw)) + comp
    else:
        rows = []
        for row in zip(*arrs):
            rows.append(ascii_sep.join(repr(float(v)) if isinstance(v, np.floating) else str(int(v))
                                       for v in row))
        body = ("\n".join(rows) + "\n").encode()
    return head + body + tail


def cloud(rng, n, *, intensity="unit"):
    """Random float32 x y z + intensity columns (``unit``: k/255 floats; ``byte``: 0-255 floats)."""
    xyz = rng.normal(scale=20.0, size=(n, 3)).astype(np.float32)
    k = rng.integers(0, 256, size=n)
    inten = (k / 255.0).astype(np.float32) if intensity == "unit" else k.astype(np.float32)
    return {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "intensity": inten}


def write_json(path, obj):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1))
    return path


def jpeg(path, width, height, *, seed=0, fmt="JPEG", mode="RGB"):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    a = np.random.default_rng(seed).integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    im = Image.fromarray(a)
    if mode != "RGB":
        im = im.convert(mode)
    buf = io.BytesIO()
    im.save(buf, format=fmt)
    path.write_bytes(buf.getvalue())
    return path


INTRINSIC = {"cam_K": [60.0, 0.0, 31.5, 0.0, 62.0, 23.5, 0.0, 0.0, 1.0],
             "cam_D": [-0.48, 0.5, -0.001, 0.0003, 0.0], "width": 64, "height": 48,
             "P": [60.0, 0.0, 31.5, 0.0, 0.0, 62.0, 23.5, 0.0, 0.0, 0.0, 1.0, 0.0]}
TO_CAMERA = {"rotation": [[0.0, -1.0, 0.0], [-0.17, 0.0, -0.985], [0.985, 0.0, -0.17]],
             "translation": [[0.1], [6.5], [1.2]]}
TO_WORLD = {"rotation": [[0.854, -0.520, 0.001], [0.520, 0.854, -0.009], [0.004, 0.008, 1.000]],
            "translation": [[3390.14], [2087.31], [20.67]],
            "relative_error": {"delta_x": "", "delta_y": ""}}
T0 = 1626155124000000


def make_spd(root, *, sequences=(("0000", "yizhuang06", 4), ("0001", "yizhuang08", 3)),
             offset_us=40_000, start_id=0, edit=None, map_doc=None):
    """A V2X-Seq-SPD root: ``sequences`` of (sequence id, intersection, frames).

    ``edit(entries)`` may change the data_info list before it is written. Returns the root.
    """
    root = Path(root)
    side = root / "infrastructure-side"
    rng = np.random.default_rng(0)
    entries = []
    fid = start_id
    t = T0
    for seq, loc, n in sequences:
        ids = [f"{fid + k:06d}" for k in range(n)]
        for k, i in enumerate(ids):
            (side / "velodyne").mkdir(parents=True, exist_ok=True)
            (side / "velodyne" / f"{i}.pcd").write_bytes(
                pcd_bytes(cloud(rng, 20 + k), data="binary_compressed"))
            jpeg(side / "image" / f"{i}.jpg", 64, 48, seed=int(i))
            write_json(side / "calib" / "camera_intrinsic" / f"{i}.json", INTRINSIC)
            write_json(side / "calib" / "virtuallidar_to_camera" / f"{i}.json", TO_CAMERA)
            write_json(side / "calib" / "virtuallidar_to_world" / f"{i}.json", TO_WORLD)
            entries.append({
                "image_path": f"image/{i}.jpg",
                "pointcloud_path": f"velodyne/{i}.pcd",
                "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{i}.json",
                "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{i}.json",
                "calib_virtuallidar_to_world_path": f"calib/virtuallidar_to_world/{i}.json",
                "label_camera_std_path": f"label/camera/{i}.json",
                "label_lidar_std_path": f"label/virtuallidar/{i}.json",
                "intersection_loc": loc,
                "camera_ip": "172_18_9_101", "camera_id": "1", "lidar_id": "151",
                "image_timestamp": str(t + offset_us),
                "pointcloud_timestamp": str(t),
                "frame_id": i,
                "valid_frames_splits": [{"start_frame_id": ids[0], "end_frame_id": ids[-1]}],
                "num_frames": n,
                "sequence_id": seq,
            })
            t += 100_000
        fid += n
    if edit is not None:
        entries = edit(entries)
    write_json(side / "data_info.json", entries)
    if map_doc is not None:
        for _, loc, _ in sequences:
            write_json(root / "maps" / f"{loc}.json", map_doc)
    return root


def make_dair_c(root, *, frames=4, image_offsets_us=(102_300, 102_300, 102_300, 102_300),
                flat_batch_keys=False, root_relative=False):
    """A DAIR-V2X-C root (``cooperative-vehicle-infrastructure/infrastructure-side``)."""
    root = Path(root)
    side = root / "infrastructure-side"
    rng = np.random.default_rng(1)
    entries = []
    ids = [f"{19816 + k:06d}" for k in range(frames)]
    for k, i in enumerate(ids):
        (side / "velodyne").mkdir(parents=True, exist_ok=True)
        (side / "velodyne" / f"{i}.pcd").write_bytes(pcd_bytes(cloud(rng, 30), data="binary"))
        jpeg(side / "image" / f"{i}.jpg", 64, 48, seed=k)
        write_json(side / "calib" / "camera_intrinsic" / f"{i}.json", INTRINSIC)
        write_json(side / "calib" / "virtuallidar_to_camera" / f"{i}.json", TO_CAMERA)
        write_json(side / "calib" / "virtuallidar_to_world" / f"{i}.json",
                   {**TO_WORLD, "relative_error": ""})
        pre = "infrastructure-side/" if root_relative else ""
        e = {
            "image_path": f"{pre}image/{i}.jpg",
            "pointcloud_path": f"{pre}velodyne/{i}.pcd",
            "calib_camera_intrinsic_path": f"{pre}calib/camera_intrinsic/{i}.json",
            "calib_virtuallidar_to_camera_path": f"{pre}calib/virtuallidar_to_camera/{i}.json",
            "calib_virtuallidar_to_world_path": f"{pre}calib/virtuallidar_to_world/{i}.json",
            "label_camera_std_path": f"label/camera/{i}.json",
            "label_lidar_std_path": f"label/virtuallidar/{i}.json",
            "pointcloud_timestamp": str(T0 + 100_000 * k),
            "image_timestamp": str(T0 + 100_000 * k + image_offsets_us[k]),
            "lidar_id": "151", "camera_ip": "172_18_9_101", "camera_id": "1",
            "intersection_loc": "yizhuang09",
        }
        if flat_batch_keys:
            e.update({"batch_start_id": ids[0], "batch_end_id": ids[-1]})
        else:
            e.update({"batch_id": "122",
                      "valid_batch_splits": [{"batch_start_id": ids[0], "batch_end_id": ids[-1]}]})
        entries.append(e)
    write_json(side / "data_info.json", entries)
    return root


def make_dair_i(root, *, frames=(("000000", "YiZhuang11North"), ("000001", "YiZhuang11North"),
                                 ("000002", "YiZhuang07South")), doc_keys=False):
    """A DAIR-V2X-I root (``single-infrastructure-side``), no timestamps, no world pose."""
    root = Path(root)
    side = root / "single-infrastructure-side"
    rng = np.random.default_rng(2)
    entries = []
    for k, (i, loc) in enumerate(frames):
        (side / "velodyne").mkdir(parents=True, exist_ok=True)
        (side / "velodyne" / f"{i}.pcd").write_bytes(pcd_bytes(cloud(rng, 10), data="ascii"))
        jpeg(side / "image" / f"{i}.jpg", 64, 48, seed=k)
        write_json(side / "calib" / "camera_intrinsic" / f"{i}.json", INTRINSIC)
        write_json(side / "calib" / "virtuallidar_to_camera" / f"{i}.json", TO_CAMERA)
        if doc_keys:  # the documentation's spellings (quirk §8.13)
            e = {"image_path": f"image/{i}.jpg", "pointcloud_path": f"velodyne/{i}.pcd",
                 "calib_camera_intrisinc_path": f"calib/camera_intrinsic/{i}.json",
                 "calib_virtuallidar_to_cam_path": f"calib/virtuallidar_to_camera/{i}.json",
                 "label_camera_path": f"label/camera/{i}.json",
                 "label_virtuallidar_path": f"label/virtuallidar/{i}.json"}
        else:
            e = {"image_path": f"image/{i}.jpg", "pointcloud_path": f"velodyne/{i}.pcd",
                 "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{i}.json",
                 "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{i}.json",
                 "label_camera_std_path": f"label/camera/{i}.json",
                 "label_lidar_std_path": f"label/virtuallidar/{i}.json"}
        if loc is not None:
            e["intersection_loc"] = loc
        entries.append(e)
    write_json(side / "data_info.json", entries)
    return root
