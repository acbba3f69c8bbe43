"""Timestamp pairing against a slow, obviously correct reference of the same rule."""

import numpy as np
import pytest

from irujax.io.pairing import closest_offset_us, pair_by_timestamp, tolerance_us_from_ms


def reference_pairs(images, clouds, tol):
    """Repeatedly take the closest unused couple within tol (ties: scan time, image time)."""
    free_i, free_j, out = set(range(len(images))), set(range(len(clouds))), []
    while True:
        best = None
        for i in free_i:
            for j in free_j:
                d = abs(images[i][1] - clouds[j][1])
                if d <= tol:
                    key = (d, clouds[j][1], images[i][1], j, i)
                    best = key if best is None or key < best else best
        if best is None:
            return sorted(out, key=lambda p: (clouds[p[1]][1], p[1]))
        _, _, _, j, i = best
        free_i.discard(i)
        free_j.discard(j)
        out.append((i, j))


@pytest.mark.parametrize("seed", range(12))
def test_matches_reference_and_invariants(seed):
    rng = np.random.default_rng(seed)
    n_pc, n_img = int(rng.integers(0, 15)), int(rng.integers(0, 25))
    t0 = 1626155124000000
    clouds = [(f"{k:06d}", t0 + 100_000 * k + int(rng.integers(-3000, 3000))) for k in range(n_pc)]
    imgs = [(f"{k:06d}", t0 + 40_000 * k + int(rng.integers(0, 40_000))) for k in range(n_img)]
    tol = int(rng.choice([0, 10_000, 20_000, 50_000]))
    pairs, rep = pair_by_timestamp(imgs, clouds, tolerance_us=tol)
    assert pairs == reference_pairs(imgs, clouds, tol)
    # one-to-one, within tolerance, report consistent
    assert len({i for i, _ in pairs}) == len(pairs) == len({j for _, j in pairs}) == rep.num_pairs
    assert all(abs(imgs[i][1] - clouds[j][1]) <= tol for i, j in pairs)
    assert rep.offsets_us == tuple(imgs[i][1] - clouds[j][1] for i, j in pairs)
    kept = {imgs[i][0] for i, _ in pairs}
    assert set(rep.dropped_image_ids) == {imgs[i][0] for i in range(n_img)} - kept
    assert len(rep.dropped_pointcloud_ids) == n_pc - len(pairs)
    assert (rep.num_images, rep.num_pointclouds, rep.tolerance_us) == (n_img, n_pc, tol)
    # input order does not matter (pairs compared by ids)
    perm_i, perm_j = rng.permutation(n_img), rng.permutation(n_pc)
    pairs2, rep2 = pair_by_timestamp([imgs[i] for i in perm_i], [clouds[j] for j in perm_j],
                                     tolerance_us=tol)
    ids = {(imgs[i][0], clouds[j][0]) for i, j in pairs}
    assert {(imgs[perm_i[i]][0], clouds[perm_j[j]][0]) for i, j in pairs2} == ids
    assert rep2.offsets_us == rep.offsets_us


def test_offset_beyond_tolerance_repairs_to_next_scan():
    """DAIR-V2X-C infra 019937 style: each image is +102.3 ms after its own entry's scan."""
    t0 = 1626155124000000
    clouds = [(f"{k:06d}", t0 + 100_000 * k) for k in range(4)]
    imgs = [(f"{k:06d}", t0 + 100_000 * k + 102_300) for k in range(4)]
    pairs, rep = pair_by_timestamp(imgs, clouds, tolerance_us=50_000)
    assert pairs == [(0, 1), (1, 2), (2, 3)]
    assert rep.offsets_us == (2300, 2300, 2300)
    assert rep.dropped_image_ids == ("000003",) and rep.dropped_pointcloud_ids == ("000000",)
    assert closest_offset_us(imgs, clouds) == 2300


def test_large_timestamps_stay_exact():
    # 16-digit microseconds differ by 1 µs; float32/int32 would lose this
    a = 1626155124002001
    pairs, rep = pair_by_timestamp([("a", a)], [("a", a - 1)], tolerance_us=0)
    assert pairs == [] and rep.dropped_image_ids == ("a",)
    pairs, rep = pair_by_timestamp([("a", a)], [("a", a - 1)], tolerance_us=1)
    assert rep.offsets_us == (1,) and isinstance(rep.offsets_us[0], int)


def test_tolerance_conversion():
    assert tolerance_us_from_ms(50.0) == 50_000
    assert tolerance_us_from_ms(0.0015) == 2
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            tolerance_us_from_ms(bad)
