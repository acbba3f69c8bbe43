"""Training samples: seeds disjoint from the benchmark, shapes and value ranges, BEV vs
references, determinism."""

import numpy as np
import pytest

from irujax.sim import suite, training
from irujax.types import GridSpec


def test_training_seeds_never_equal_benchmark_seeds():
    bench = {b.seed for b in suite.BENCHMARK.values()}
    assert len(suite.BENCHMARK) == 7 and len(bench) == 7
    assert all(s < suite.TRAINING_SEED_BASE for s in bench)
    for i in (0, 1, 12345, 2**40):
        assert suite.training_seed(i) >= suite.TRAINING_SEED_BASE
        assert not suite.is_benchmark_seed(suite.training_seed(i))
    # the samplers' scene seeds go through training_seed
    for seed, k in ((0, 0), (3, 7), (10**6, 2**20 - 1)):
        assert training._scene_seed(seed, k) >= suite.TRAINING_SEED_BASE
    assert training._scene_seed(0, 2**20 - 1) < training._scene_seed(1, 0)
    with pytest.raises(ValueError):
        suite.training_seed(-1)


def test_benchmark_is_varied():
    kinds = {b.params.layout.kind for b in suite.BENCHMARK.values()}
    lanes = {b.params.layout.through_lanes for b in suite.BENCHMARK.values()}
    angles = {b.params.layout.crossing_angle_deg for b in suite.BENCHMARK.values()}
    assert kinds == {"cross", "T"} and lanes == {1, 2, 3, 4} and min(angles) <= 70.0 < 90.0 == max(angles)


def test_label_reduction_majority_rule():
    lab = np.zeros((4, 4), np.uint8)
    lab[0, 0:2] = 1  # 2 of 4 sub-pixels -> class 1
    lab[2, 2] = 3  # 1 of 4 -> background
    lab[0:2, 2:4] = [[2, 2], [2, 1]]  # 3 of 4 -> 2
    out = training._reduce_label(lab, 2)
    np.testing.assert_array_equal(out, [[1, 2], [0, 0]])


def test_camera_samples_deterministic_and_valid():
    a = training.camera_samples(0, 2, (64, 36), views_per_scene=2)
    b = training.camera_samples(0, 2, (64, 36), views_per_scene=2)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    images, labels = a
    assert images.shape == (2, 36, 64, 3) and images.dtype == np.uint8
    assert labels.shape == (2, 36, 64) and labels.dtype == np.uint8
    assert set(np.unique(labels)) <= {0, 1, 2, 3}
    assert images.std() > 5  # not blank
    assert not np.array_equal(images[0], images[1])  # two views differ


def test_bev_samples_match_np_add_at_reference():
    grid = GridSpec(x_min=10.0, y_min=-30.0, cell=0.5, nx=120, ny=120)
    # seed 1's scene: its drawn LiDAR reads paint brighter than asphalt (not every randomized
    # LiDAR does: retro-reflection and the intensity curve are drawn)
    stats, lab = training.bev_samples(1, 1, grid, frames=2)
    assert stats.shape == (1, 120, 120, 3) and stats.dtype == np.float32
    assert lab.shape == (1, 120, 120) and set(np.unique(lab)) <= {0, 1, 2, 3}
    # reference: the same scene's returns on the pipeline's RANSAC ground, gridded with np.add.at
    from irujax.stages import ground
    from irujax.sim.render import Renderer

    scene = training.training_scene(training._scene_seed(1, 0), 2)
    assert scene.params.randomize and scene.domain  # training scenes are randomized
    r = Renderer(scene)
    s = np.zeros(grid.shape)
    n = np.zeros(grid.shape, int)
    sz = np.zeros(grid.shape)
    agree = []
    for f in range(2):
        pts, inten, _, sim_ground, _, _ = r.lidar_frame(f)
        _, is_ground = ground.fit_ground_plane(pts, np.ones(len(pts), bool),
                                               params=ground.GroundParams())
        is_ground = np.asarray(is_ground)
        agree.append(np.mean(sim_ground[is_ground]))  # RANSAC's ground is the simulated road
        p, v = pts[is_ground].astype(np.float64), inten[is_ground].astype(np.float64)
        i = np.floor((p[:, 0] - grid.x_min) / grid.cell).astype(int)
        j = np.floor((p[:, 1] - grid.y_min) / grid.cell).astype(int)
        ok = (i >= 0) & (i < grid.nx) & (j >= 0) & (j < grid.ny)
        np.add.at(s, (i[ok], j[ok]), v[ok])
        np.add.at(n, (i[ok], j[ok]), 1)
        np.add.at(sz, (i[ok], j[ok]), p[ok, 2])
    assert min(agree) > 0.97
    mean = np.where(n > 0, s / np.maximum(n, 1), 0.0)
    np.testing.assert_allclose(stats[0, ..., 0], np.clip(mean, 0, 1), atol=1e-5)
    np.testing.assert_array_equal(stats[0, ..., 1], n)
    np.testing.assert_allclose(stats[0, ..., 2], np.where(n > 0, sz / np.maximum(n, 1), 0.0),
                               atol=1e-4)
    # labelled cells are brighter than unlabelled occupied road cells (paint vs asphalt; this
    # randomized scene has worn, weakly retro-reflective paint, and bright kerbs and sidewalks)
    import shapely

    occ = n > 0
    X, Y = np.meshgrid(*grid.cell_centers(), indexing="ij")
    road = shapely.contains_xy(scene.layout.road_polygon.buffer(-0.5), X, Y)
    mean_i = stats[0, ..., 0]
    paint, asphalt = mean_i[occ & (lab[0] > 0)], mean_i[occ & (lab[0] == 0) & road]
    assert paint.mean() > 1.1 * asphalt.mean()
    # label raster = area fraction >= 0.5 of the scene's paint at each cell
    np.testing.assert_array_equal(lab[0], training.bev_label_raster(scene, grid))
