"""Calibration JSON readers on hand-written files."""

import numpy as np
import pytest

from irujax.errors import CalibrationError, DataFormatError, MissingDataError
from irujax.io import calibration_checks, read_calibration, read_extrinsic, read_intrinsics
from tests.io.builders import INTRINSIC, TO_CAMERA, TO_WORLD, write_json

K_REF = np.array([[60.0, 0.0, 31.5], [0.0, 62.0, 23.5], [0.0, 0.0, 1.0]])


def test_intrinsics_flat_and_nested(tmp_path):
    a = read_intrinsics(write_json(tmp_path / "a.json", INTRINSIC))
    b = read_intrinsics(write_json(tmp_path / "b.json", {**INTRINSIC,
                                                         "cam_K": K_REF.tolist()}))
    for intr in (a, b):
        assert np.array_equal(intr.K, K_REF) and intr.image_size == (64, 48)
        assert np.array_equal(intr.distortion, INTRINSIC["cam_D"])
        assert intr.P_K_max_abs_diff == 0.0 and intr.P.shape == (3, 4)
    # numbers as strings, no cam_D, no P
    c = read_intrinsics(write_json(tmp_path / "c.json", {
        "cam_K": [str(v) for v in INTRINSIC["cam_K"]], "width": "64", "height": 48}))
    assert np.array_equal(c.K, K_REF) and np.array_equal(c.distortion, np.zeros(5)) and c.P is None


def test_P_versus_cam_K(tmp_path):
    notes = []
    P = np.c_[K_REF + np.array([[0, 0, 3.0], [0, 0, 0], [0, 0, 0]]), [0.0, 0.0, 0.0]]
    intr = read_intrinsics(write_json(tmp_path / "p.json", {**INTRINSIC, "P": P.ravel().tolist()}),
                           notes=notes)
    assert np.array_equal(intr.K, K_REF)  # cam_K wins, as in the official DAIR tools
    assert intr.P_K_max_abs_diff == pytest.approx(3.0)
    assert len(notes) == 1 and "differs from cam_K by up to 3 px" in notes[0]
    # within tolerance: no note
    notes = []
    P_ok = np.c_[K_REF + 1e-6, np.zeros(3)]
    read_intrinsics(write_json(tmp_path / "q.json", {**INTRINSIC, "P": P_ok.tolist()}), notes=notes)
    assert notes == []
    # no cam_K: K from P; a non-zero fourth column is reported
    notes = []
    d = {k: v for k, v in INTRINSIC.items() if k != "cam_K"}
    d["P"] = np.c_[K_REF, [5.0, 0.0, 0.0]].ravel().tolist()
    intr = read_intrinsics(write_json(tmp_path / "r.json", d), notes=notes)
    assert np.array_equal(intr.K, K_REF)
    assert any("K taken from P" in n for n in notes) and any("fourth column" in n for n in notes)


@pytest.mark.parametrize("bad, field, err", [
    ({"cam_K": [60.0, 0, 31.5, 0, 62.0, 23.5]}, "cam_K", CalibrationError),
    ({"cam_K": [0.0, 0, 31.5, 0, 62.0, 23.5, 0, 0, 1]}, "cam_K", CalibrationError),
    ({"cam_K": [60.0, 0, 31.5, 0, 62.0, 23.5, 0, 0, 2]}, "cam_K", CalibrationError),
    ({"cam_K": [float("nan"), 0, 31.5, 0, 62.0, 23.5, 0, 0, 1]}, "cam_K", CalibrationError),
    ({"cam_K": [True, 0, 31.5, 0, 62.0, 23.5, 0, 0, 1]}, "cam_K", CalibrationError),
    ({"width": 0}, "width", CalibrationError),
    ({"width": 64.5}, "width", CalibrationError),
    ({"P": [1.0] * 11}, "P", CalibrationError),
    ({"cam_D": [0.0] * 7}, "cam_D", CalibrationError),
])
def test_bad_intrinsics(tmp_path, bad, field, err):
    p = write_json(tmp_path / "k.json", {**INTRINSIC, **bad})
    with pytest.raises(err) as e:
        read_intrinsics(p)
    assert e.value.field == field and e.value.path == p


def test_missing_intrinsic_keys(tmp_path):
    d = {k: v for k, v in INTRINSIC.items() if k not in ("cam_K", "P")}
    with pytest.raises(MissingDataError, match="cam_K"):
        read_intrinsics(write_json(tmp_path / "a.json", d))
    d = {k: v for k, v in INTRINSIC.items() if k != "height"}
    with pytest.raises(MissingDataError) as e:
        read_intrinsics(write_json(tmp_path / "b.json", d))
    assert e.value.field == "height"
    p = tmp_path / "c.json"
    p.write_text('{"cam_K": [1, 2,')
    with pytest.raises(DataFormatError, match="invalid JSON"):
        read_intrinsics(p)


def test_extrinsic_shapes_transform_wrapper_relative_error(tmp_path):
    R = np.array(TO_CAMERA["rotation"])
    t = np.array([0.1, 6.5, 1.2])
    variants = [
        TO_CAMERA,
        {"rotation": R.ravel().tolist(), "translation": t.tolist()},  # flat 9 and flat 3
        {"transform": TO_CAMERA},  # vehicle-side lidar_to_novatel style
    ]
    for k, v in enumerate(variants):
        ex = read_extrinsic(write_json(tmp_path / f"{k}.json", v))
        assert np.array_equal(ex.T[:3, :3], R) and np.array_equal(ex.T[:3, 3], t)
        assert np.array_equal(ex.T[3], [0, 0, 0, 1])
    for rel, expected in (("", (0.0, 0.0)), ({"delta_x": "", "delta_y": ""}, (0.0, 0.0)),
                          ({"delta_x": -0.7, "delta_y": "-0.14"}, (-0.7, -0.14))):
        ex = read_extrinsic(write_json(tmp_path / "w.json", {**TO_WORLD, "relative_error": rel}))
        assert ex.relative_error == expected
    with pytest.raises(DataFormatError, match="relative_error"):
        read_extrinsic(write_json(tmp_path / "w.json", {**TO_WORLD, "relative_error": 3}))


def test_non_orthonormal_rotation_is_kept_and_reported(tmp_path):
    """Quirk §8.1: an unconstrained secondary calibration (det ~0.81) warns, it is no error."""
    R = np.array(TO_CAMERA["rotation"]) * np.array([[1.0], [0.83], [0.98]])  # row norm 0.83
    assert 0.79 < np.linalg.det(R) < 0.83
    p = write_json(tmp_path / "r.json",
                   {"rotation": R.tolist(), "translation": [[1.0], [2.0], [3.0]]})
    notes = []
    ex = read_extrinsic(p, notes=notes)
    assert np.array_equal(ex.T[:3, :3], R) and ex.det == pytest.approx(np.linalg.det(R))
    assert len(notes) == 1 and "not orthonormal" in notes[0] and str(p) in notes[0]
    cal = read_calibration(write_json(tmp_path / "k.json", INTRINSIC), p)
    assert np.array_equal(cal.T_cam_lidar[:3, :3], R)  # raw, for projection
    Rr = cal.T_cam_lidar_rigid[:3, :3]
    np.testing.assert_allclose(Rr @ Rr.T, np.eye(3), atol=1e-12)
    # the polar factor: the rotation nearest to R (reference: SVD in float64)
    U, _, Vt = np.linalg.svd(R)
    np.testing.assert_allclose(Rr, U @ Vt, atol=1e-12)
    assert calibration_checks(cal)["cam_lidar_orthonormality_error"] > 0.1


@pytest.mark.parametrize("rotation, what", [
    ([[1, 0, 0], [0, 1, 0], [0, 0, -1]], "reflection"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, 0]], "singular"),
    ([[1, 0, 0], [0, float("nan"), 0], [0, 0, 1]], "NaN"),
    ([[1, 0], [0, 1]], "shape"),
])
def test_unusable_rotations(tmp_path, rotation, what):
    p = write_json(tmp_path / "r.json", {"rotation": rotation, "translation": [0, 0, 0]})
    with pytest.raises(CalibrationError) as e:
        read_extrinsic(p)
    assert e.value.field == "rotation" and e.value.path == p, what


def test_missing_extrinsic_keys(tmp_path):
    with pytest.raises(MissingDataError) as e:
        read_extrinsic(write_json(tmp_path / "a.json", {"rotation": TO_CAMERA["rotation"]}))
    assert e.value.field == "translation"
    with pytest.raises(MissingDataError) as e:
        read_extrinsic(write_json(tmp_path / "b.json", {"transform": {"translation": [0, 0, 0]}}))
    assert e.value.field == "transform.rotation"


def test_read_calibration_combines_files(tmp_path):
    k = write_json(tmp_path / "k.json", INTRINSIC)
    c = write_json(tmp_path / "c.json", TO_CAMERA)
    w = write_json(tmp_path / "w.json", TO_WORLD)
    cal = read_calibration(k, c, w)
    assert cal.image_size == (64, 48) and np.array_equal(cal.K, K_REF)
    assert np.array_equal(cal.T_world_lidar[:3, 3], [3390.14, 2087.31, 20.67])
    assert read_calibration(k, c).T_world_lidar is None
    # projection = K [R|t] of the file, float64 reference
    p_lidar = np.array([30.0, -2.0, -1.7])
    R, t = np.array(TO_CAMERA["rotation"]), np.array([0.1, 6.5, 1.2])
    ref = K_REF @ (R @ p_lidar + t)
    np.testing.assert_allclose(cal.projection @ np.r_[p_lidar, 1.0], ref, rtol=1e-12)
    # width/height missing: taken from the caller's image size, with a note
    d = {kk: v for kk, v in INTRINSIC.items() if kk not in ("width", "height")}
    k2 = write_json(tmp_path / "k2.json", d)
    with pytest.raises(MissingDataError):
        read_calibration(k2, c)
    notes = []
    assert read_calibration(k2, c, image_size=(64, 48), notes=notes).image_size == (64, 48)
    assert notes and "taken from the image" in notes[0]
