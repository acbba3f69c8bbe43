"""The 7 benchmark scenes produce the same data as before domain randomization existed.

The project compares benchmark numbers across releases, so the default (non-randomized) scene
distribution must not move: every draw, every static table, every rendered pixel and return.
The reference digests below were computed on ``main`` before ``irujax.sim.domain`` was added
(CPU, the pinned jax / numpy / Pillow of this repository's environment): the scene state of
all 7 scenes, and the written files of one 160x90 frame of one of them. A digest that changes
here means the benchmark data changed; update it only together with a benchmark rerun.
The "tables" digests hash the surface tables without their padding (the padded shapes are a
compiler bucketing choice); they were recomputed when the bucketing became geometric, from
the code before and after that change, which gave the same values.
"""

import hashlib
import json

import numpy as np
import pytest

from irujax.sim.render import Renderer, lidar_param_vector
from irujax.sim import scene_by_name
from irujax.sim.sequence import simulate_sequence
from irujax.sim.suite import BENCHMARK

SIZE = (160, 90)

SCENE_DIGESTS = {
    "cross-wide-4lane": {"tables": "c5967c245a2a9470", "gt": "741aa823d184335e",
                         "camera": "2d4c1f7b19d7e70b", "lidar": "e059c21e9501050b",
                         "look": "a0e6dc9ce8d22c8b", "world": "2b61c1f9c43506a4",
                         "traffic": "e69c5b29231be31c"},
    "cross-skew70-3lane": {"tables": "9616f647c7e5a959", "gt": "a2bbcb97f3f68a3a",
                           "camera": "64089f7c3ecee351", "lidar": "29aff11c28dc4a9b",
                           "look": "449ccc53367807cb", "world": "7b1ed902a7f635e1",
                           "traffic": "cca07d2811d8064a"},
    "cross-2lane-quiet": {"tables": "4e2d81c7c9856e3e", "gt": "0db72a153320be52",
                          "camera": "d4c3dc37978437d2", "lidar": "21c793e677d6f65b",
                          "look": "04d89080aa18bf93", "world": "90167323e8c6c7b2",
                          "traffic": "80c6efa9587ba293"},
    "t-junction-3lane": {"tables": "e7b17f6fe70e5542", "gt": "b16db10a0da281ea",
                         "camera": "7ed86aeea637cb2c", "lidar": "17b5c01b263b50b4",
                         "look": "7c2539353dd8e8f6", "world": "bc5f1d8ed51838e3",
                         "traffic": "c3591733fd991949"},
    "t-skew60-2lane": {"tables": "4685c786f0215ccf", "gt": "171243dd4c024930",
                       "camera": "17c137664c54bc21", "lidar": "7a289c3ae155e31a",
                       "look": "fa1bb26396bc71bb", "world": "deaff71b2053ef36",
                       "traffic": "c7fe680cc51941f0"},
    "cross-skew80-1lane": {"tables": "e52b37b6d92b27fd", "gt": "008e9c4bbf8c7900",
                           "camera": "fea2ada67d90b9ad", "lidar": "893da1b42600a9d3",
                           "look": "383ad447c13d3a68", "world": "4a13cd371bbb27f1",
                           "traffic": "878071e769e49183"},
    "t-junction-4lane": {"tables": "6db258e5c939597e", "gt": "77297c54dd57c5ae",
                         "camera": "c33bcb2511ddd891", "lidar": "156e84067609c103",
                         "look": "7931108e6fa79897", "world": "9a702aa59b73e8af",
                         "traffic": "755e11f6d9860449"},
}

FRAME_SCENE = "t-skew60-2lane"
FRAME_DIGESTS = {"image": "7a0cbe8b9fdd641b", "label": "7e55ce5c6b118458",
                 "points": "e9eee36055bee04f", "intensity": "7ebf9a6c3d3cf025",
                 "classes": "bb4edc9777e8a752"}
FILE_DIGESTS = {
    "ground_truth/simbench05.geojson": "62805b3a0c36f8cf",
    "infrastructure-side/calib/camera_intrinsic/000000.json": "542c12b3b59e4f6a",
    "infrastructure-side/calib/virtuallidar_to_camera/000000.json": "353c4f53dfd6f069",
    "infrastructure-side/calib/virtuallidar_to_world/000000.json": "4e4c4b9a2ae38301",
    "infrastructure-side/data_info.json": "43524be3ad350b80",
    "infrastructure-side/image/000000.jpg": "1d8f6974d57c02a4",
    "infrastructure-side/label/camera/000000.json": "37517e5f3dc66819",
    "infrastructure-side/label/camera_seg/000000.png": "ca97d447afed6a6b",
    "infrastructure-side/label/virtuallidar/000000.json": "37517e5f3dc66819",
    "infrastructure-side/velodyne/000000.pcd": "da76af8ba0834cad",
    "maps/simbench05.json": "9a2fbdeee32de349",
}
SUMMARY = "e274f6d873a1b5b2"  # scene.json without the randomization switch


def _h(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _unpadded_tables(tables) -> list[np.ndarray]:
    """The surface tables without their padding (trailing decal columns of zeros, trailing
    cell-list rows and columns of -1): the shapes are bucketed for the compiler and may
    change without changing what is drawn."""
    out = []
    for name, a in zip(tables._fields, tables):
        a = np.asarray(a)
        if name.endswith("_decals"):
            used = np.flatnonzero(np.any(a != 0, axis=0))
            a = a[:, : used[-1] + 1 if len(used) else 0]
        elif name.endswith("_lists"):
            rows = np.flatnonzero(np.any(a >= 0, axis=1))
            cols = np.flatnonzero(np.any(a >= 0, axis=0))
            a = a[: rows[-1] + 1 if len(rows) else 0, : cols[-1] + 1 if len(cols) else 0]
        out.append(a)
    return out


def scene_digests(scene) -> dict[str, str]:
    """Digests of everything ``make_scene`` draws or builds (before any rendering)."""
    gt = list(scene.gt_map)
    return {
        "tables": _h(*_unpadded_tables(scene.tables)),
        "gt": _h(*[np.asarray(e.points) for e in gt], np.array([e.cls for e in gt])),
        "camera": _h(scene.camera.K, scene.camera.T_cam_lidar),
        # rounded: the beam table and the tilt come out of trigonometric functions whose
        # last bit differs between NumPy releases; a rig change is far above 1e-9
        "lidar": _h(*[np.round(np.asarray(a, np.float64), 9) for a in (
            scene.lidar.elevations_deg, scene.lidar.azimuths_deg, scene.lidar.origin,
            scene.lidar.R_tilt, lidar_param_vector(scene.lidar))]),
        "look": _h(scene.lighting.vector(), scene.style.vector(),
                   np.array([scene.style.jpeg_quality, scene.style.image_offset_us])),
        "world": _h(*[np.asarray(x) for x in scene.static.prims.boxes], scene.static.box_mat,
                    scene.static.cyl_mat, scene.ground_coef, scene.T_world_lidar),
        "traffic": _h(*[a.s for a in scene.traffic.agents]),
    }


@pytest.mark.parametrize("name", sorted(BENCHMARK))
def test_benchmark_scene_state_is_unchanged(name):
    assert scene_digests(scene_by_name(name, frames=1, image_size=SIZE)) == SCENE_DIGESTS[name]


def test_benchmark_frame_and_files_are_unchanged(tmp_path):
    scene = scene_by_name(FRAME_SCENE, frames=1, image_size=SIZE)
    fo = Renderer(scene).frame(0)
    got = {"image": _h(fo.image), "label": _h(fo.label), "points": _h(fo.points),
           "intensity": _h(fo.intensity),
           "classes": _h(fo.point_class, fo.point_ground, fo.point_road)}
    assert got == FRAME_DIGESTS
    root = tmp_path / "seq"
    simulate_sequence(root, scene)
    files = {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()[:16]
             for p in sorted(root.rglob("*")) if p.is_file() and p.name != "scene.json"}
    assert files == FILE_DIGESTS
    # the provenance file only gains the (off) randomization switch
    summary = json.loads((root / "ground_truth" / "scene.json").read_text())
    summary["params"].pop("randomize", None)
    assert _h(np.frombuffer(json.dumps(summary, sort_keys=True).encode(), np.uint8)) == SUMMARY
