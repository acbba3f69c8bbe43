"""Calibration JSON files of the DAIR-V2X / V2X-Seq infrastructure side.

- ``calib/camera_intrinsic/{id}.json``: ``cam_K`` (flat 9 or 3x3), ``cam_D`` (5, optional),
  ``width``/``height``, ``P`` (flat 12 or 3x4, optional).
- ``calib/virtuallidar_to_camera/{id}.json`` and ``calib/virtuallidar_to_world/{id}.json``:
  ``rotation`` 3x3 row-major, ``translation`` 3x1 (or flat 3); a ``"transform"`` wrapper (the
  vehicle side's ``lidar_to_novatel``) is unwrapped; ``relative_error`` may hold ``""`` (read
  as 0). Direction: ``p_dst = R p_src + t``.

Decisions:

- ``cam_K`` wins over ``P``: the official DAIR tools (which made the labels) project with
  ``cam_K`` and ignore ``P``; UniV2X prefers ``P[:, :3]``. When both are present and
  ``max |P[:, :3] - K|`` exceeds ``P_TOLERANCE`` x max(fx, fy) (1e-4, i.e. 0.2 px at
  fx = 2000), or ``P``'s fourth column is non-zero, a warning says so and ``Calibration.P``
  keeps the file's ``P``. When ``cam_K`` is missing, K is taken from ``P[:, :3]``.
- Rotations are kept exactly as given in ``T_*`` (that is how the labels were projected);
  ``Calibration`` adds the orthonormalized (polar) copy ``T_*_rigid``. A rotation with
  ``max |R Rᵀ - I| > ORTHONORMAL_TOLERANCE`` is reported as a warning (docs/formats.md, quirk
  Q1), not an error. A reflected (det < 0) or singular rotation, a non-finite value, a zero or negative
  focal length, or a K whose last row is not (0, 0, 1) is a ``CalibrationError``.
- Numbers written as JSON strings (``"2183.4"``) are accepted; booleans are not; numbers too
  large for a float (``1e400``, a 400-digit integer) are errors, like NaN.
- Magnitudes: entries of ``cam_K`` / ``P`` beyond ``MAX_PIXELS`` (1e7 px), of a rotation
  beyond ``MAX_ROTATION_ENTRY`` (2) and translations beyond ``MAX_TRANSLATION_M`` (1e8 m)
  are ``CalibrationError``s: such values are not calibrations, and products of them overflow.
- ``virtuallidar_to_world``: the virtual-LiDAR frame has its x-y plane parallel to the ground
  and z up, so a rotation whose (orthonormalized) z axis is more than
  ``MAX_WORLD_TILT_DEG`` (60°) from world up, or points down, is a ``CalibrationError``.
- JSON files are read through ``irujax.io._files`` (regular files only, at most
  ``MAX_JSON_BYTES``); a document nested too deeply for the parser or holding an integer with
  more digits than Python converts is a one-line ``DataFormatError`` like any invalid JSON.

Warnings are one-line strings appended to the ``notes`` list a caller passes (logged as
warnings when no list is passed); the dataset reader collects them into ``Sequence.warnings``.
"""

import dataclasses
import functools
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from irujax import geometry
from irujax.errors import CalibrationError, DataFormatError, MissingDataError
from irujax.io._files import MiB, note, read_file_bytes
from irujax.types import Calibration

log = logging.getLogger(__name__)

P_TOLERANCE = 1e-4
"""Relative tolerance (of max(fx, fy)) for ``P[:, :3]`` to count as equal to ``cam_K``."""
ORTHONORMAL_TOLERANCE = 1e-4
"""``max |R Rᵀ - I|`` above which a rotation is reported as not orthonormal."""
MAX_ROTATION_ENTRY = 2.0
"""Largest |entry| of a rotation; DAIR's worst non-orthonormal one has row norms ~0.83."""
MAX_TRANSLATION_M = 1e8
"""Largest |translation| (metres); UTM-sized world frames stay below 1e7."""
MAX_PIXELS = 1e7
"""Largest |entry| of ``cam_K`` / ``P`` (pixels); DAIR's fx is ~2200."""
MAX_WORLD_TILT_DEG = 60.0
"""Largest angle between the virtual-LiDAR z axis and world up in ``virtuallidar_to_world``."""
MAX_JSON_BYTES = 1024 * MiB
"""Larger JSON files are refused unread (a whole-side ``data_info.json`` is a few MB)."""
DISTORTION_TOLERANCE_PX = 0.5
"""``cam_D`` that moves no pixel of the image by more than this is negligible."""
DISTORTION_POLICIES = ("error", "ignore")


def distortion_shift_px(K: np.ndarray, distortion: np.ndarray,
                        image_size: tuple[int, int]) -> float:  # fmt: skip
    """How far, in pixels, OpenCV's distortion model moves points of the image.

    ``cam_D`` is read as OpenCV's (k1, k2, p1, p2, k3), the model DAIR-V2X and TUMTraf
    calibrations use. For a 17 x 17 grid of observed pixels spanning the image (corners
    included), ``cv2.undistortPoints`` (iterated to 1e-12) gives the ideal pinhole position;
    the result is the largest distance between the two, i.e. how far a projection with
    ``K`` alone lands from where the point is seen. 0 for zero distortion.
    """
    import cv2

    D = np.asarray(distortion, dtype=np.float64).reshape(-1)
    if not np.any(D):
        return 0.0
    w, h = image_size
    grid = np.stack(np.meshgrid(np.linspace(0.0, w - 1.0, 17), np.linspace(0.0, h - 1.0, 17)),
                    axis=-1).reshape(-1, 1, 2)  # fmt: skip
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    K = np.asarray(K, dtype=np.float64)
    ideal = cv2.undistortPoints(grid, K, D, None, None, K, criteria)
    shift = np.linalg.norm((ideal - grid).reshape(-1, 2), axis=1)
    return float(np.max(shift)) if np.all(np.isfinite(shift)) else math.inf


def read_json(path: str | Path, *, field: str | None = None) -> Any:
    """Parses a JSON file; a missing file or bad JSON is a one-line error naming the file."""
    path = Path(path)
    raw = read_file_bytes(path, field=field, what="JSON file", max_bytes=MAX_JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise DataFormatError(f"not UTF-8 text ({e.reason} at byte {e.start})", path=path,
                              field=field) from None
    if text.startswith("\ufeff"):  # a byte-order mark (Windows editors) is not an error
        text = text[1:]
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise DataFormatError(f"invalid JSON: {e.msg} (line {e.lineno}, column {e.colno})",
                              path=path, field=field) from None
    except ValueError as e:  # an integer with more digits than int() converts
        raise DataFormatError(f"invalid JSON: {str(e).split(':')[0]}", path=path,
                              field=field) from None
    except RecursionError:
        raise DataFormatError("invalid JSON: nested too deeply to parse", path=path,
                              field=field) from None


def _number(v: Any) -> float:
    """A JSON number (or a string holding one) as a float; TypeError / ValueError otherwise."""
    if isinstance(v, bool):
        raise TypeError("boolean")
    if isinstance(v, str):
        return float(v.strip())
    if isinstance(v, int | float):
        try:
            return float(v)
        except OverflowError:  # an integer beyond float's range
            raise ValueError("number too large") from None
    raise TypeError(type(v).__name__)


def _matrix(path: Path, field: str, value: Any, shapes: tuple[tuple[int, ...], ...],
            out_shape: tuple[int, ...], *, bound: float | None = None) -> np.ndarray:
    """Reads nested lists of numbers of one of ``shapes``; returns float64 of ``out_shape``.

    ``bound``: largest accepted ``|entry|`` (entries beyond it are an error, so that products
    of the matrices cannot overflow).
    """
    try:
        arr = np.asarray(value, dtype=object)
        flat = [_number(v) for v in arr.reshape(-1)]
        shape = arr.shape
    except (TypeError, ValueError):
        raise CalibrationError(f"expected numbers of shape {' or '.join(map(str, shapes))}, "
                               f"got {json.dumps(value)[:80]}", path=path, field=field) from None
    if shape not in shapes:
        raise CalibrationError(f"expected shape {' or '.join(map(str, shapes))}, got "
                               f"{shape} ({len(flat)} numbers)", path=path, field=field)
    m = np.array(flat, dtype=np.float64).reshape(out_shape)
    if not np.all(np.isfinite(m)):
        raise CalibrationError("holds NaN or infinite values", path=path, field=field)
    if bound is not None and np.max(np.abs(m), initial=0.0) > bound:
        raise CalibrationError(f"holds {float(np.max(np.abs(m))):.3g}; no entry of a {field} "
                               f"can exceed {bound:g} in magnitude", path=path, field=field)
    return m


def _positive_int(path: Path, field: str, value: Any) -> int:
    try:
        f = _number(value)
    except (TypeError, ValueError):
        raise CalibrationError(f"expected a positive integer, got {value!r}", path=path,
                               field=field) from None
    if not (math.isfinite(f) and f == int(f) and f > 0):
        raise CalibrationError(f"expected a positive integer, got {value!r}", path=path,
                               field=field)
    return int(f)


_note = functools.partial(note, log=log)
"""``note`` on this module's logger."""


@dataclasses.dataclass(frozen=True, eq=False)
class Intrinsics:
    """The content of a ``camera_intrinsic`` file.

    Attributes:
      K: (3, 3) pinhole intrinsics (from ``cam_K``, else from ``P``).
      distortion: (5,) ``cam_D`` (zeros when absent).
      image_size: (width, height), or None when the file has no ``width``/``height``.
      P: (3, 4) the file's ``P``, or None.
      P_K_max_abs_diff: ``max |P[:, :3] - K|`` in pixels, or None without ``P``.
    """

    K: np.ndarray
    distortion: np.ndarray
    image_size: tuple[int, int] | None
    P: np.ndarray | None
    P_K_max_abs_diff: float | None


def _check_K(path: Path, field: str, K: np.ndarray) -> None:
    fx, fy = K[0, 0], K[1, 1]
    if not (fx > 0 and fy > 0):
        raise CalibrationError(f"focal lengths must be positive, got fx={fx:g}, fy={fy:g}",
                               path=path, field=field)
    if abs(K[1, 0]) > 1e-9 or np.max(np.abs(K[2] - (0.0, 0.0, 1.0))) > 1e-9:
        raise CalibrationError(f"not a pinhole matrix [[fx,s,cx],[0,fy,cy],[0,0,1]]: "
                               f"rows 2-3 are {K[1].tolist()}, {K[2].tolist()}", path=path,
                               field=field)


def read_intrinsics(path: str | Path, *, notes: list[str] | None = None) -> Intrinsics:
    """Reads ``calib/camera_intrinsic/{id}.json`` (module docstring for the rules)."""
    path = Path(path)
    d = read_json(path, field="calib_camera_intrinsic_path")
    if not isinstance(d, dict):
        raise DataFormatError(f"expected a JSON object, got {type(d).__name__}", path=path,
                              field="calib_camera_intrinsic_path")
    P = None
    if "P" in d and d["P"] is not None:
        P = _matrix(path, "P", d["P"], ((12,), (3, 4)), (3, 4), bound=MAX_PIXELS)
    if "cam_K" in d:
        K = _matrix(path, "cam_K", d["cam_K"], ((9,), (3, 3)), (3, 3), bound=MAX_PIXELS)
        _check_K(path, "cam_K", K)
    elif P is not None:
        K = P[:, :3].copy()
        _check_K(path, "P", K)
        _note(notes, f"{path}: cam_K: missing; K taken from P[:, :3]")
    else:
        raise MissingDataError("missing (and no P to take K from)", path=path, field="cam_K")
    diff = None
    if P is not None:
        diff = float(np.max(np.abs(P[:, :3] - K)))
        if diff > P_TOLERANCE * max(K[0, 0], K[1, 1]):
            _note(notes, f"{path}: P: P[:, :3] differs from cam_K by up to {diff:.4g} px; "
                  "projecting with cam_K (as the official DAIR tools do)")
        if np.any(P[:, 3] != 0):
            _note(notes, f"{path}: P: non-zero fourth column {P[:, 3].tolist()}; projecting "
                  "with K [R|t] ignores it")
    dist = np.zeros(5)
    if d.get("cam_D") is not None:
        D = _matrix(path, "cam_D", d["cam_D"], ((5,), (1, 5), (4,), (5, 1)), (-1,))
        dist[: D.size] = D
    image_size = None
    if "width" in d or "height" in d:
        for key in ("width", "height"):
            if key not in d:
                raise MissingDataError("missing (the other of width/height is present)",
                                       path=path, field=key)
        image_size = (_positive_int(path, "width", d["width"]),
                      _positive_int(path, "height", d["height"]))
    return Intrinsics(K=K, distortion=dist, image_size=image_size, P=P, P_K_max_abs_diff=diff)


@dataclasses.dataclass(frozen=True, eq=False)
class Extrinsic:
    """The content of a ``virtuallidar_to_*`` file.

    Attributes:
      T: (4, 4) ``[R | t]`` exactly as given (``p_dst = R p_src + t``).
      relative_error: (delta_x, delta_y) in metres (``""`` read as 0; (0, 0) when absent).
      det: determinant of R.
      orthonormality_error: ``max |R Rᵀ - I|``.
    """

    T: np.ndarray
    relative_error: tuple[float, float]
    det: float
    orthonormality_error: float


def read_extrinsic(path: str | Path, *, field: str | None = None,
                   notes: list[str] | None = None) -> Extrinsic:
    """Reads a ``rotation``/``translation`` file (``transform`` wrapper unwrapped).

    Raises:
      CalibrationError: NaN, wrong shapes, a reflected or singular rotation.
    """
    path = Path(path)
    d = read_json(path, field=field)
    if not isinstance(d, dict):
        raise DataFormatError(f"expected a JSON object, got {type(d).__name__}", path=path,
                              field=field or "top level")
    body = d["transform"] if isinstance(d.get("transform"), dict) else d
    prefix = "transform." if body is not d else ""
    for key in ("rotation", "translation"):
        if key not in body:
            raise MissingDataError("missing", path=path, field=prefix + key)
    R = _matrix(path, prefix + "rotation", body["rotation"], ((3, 3), (9,)), (3, 3),
                bound=MAX_ROTATION_ENTRY)
    t = _matrix(path, prefix + "translation", body["translation"], ((3, 1), (3,), (1, 3)), (3,),
                bound=MAX_TRANSLATION_M)
    det = float(np.linalg.det(R))
    try:
        geometry.orthonormalize(R)
    except ValueError as e:
        raise CalibrationError(f"{e}; not a usable rotation", path=path,
                               field=prefix + "rotation") from None
    err = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if err > ORTHONORMAL_TOLERANCE:
        _note(notes, f"{path}: {prefix}rotation: not orthonormal (det {det:.4f}, max |R·Rᵀ - I| "
              f"{err:.3g}); kept as given for projection, orthonormalized copy for rigid use")
    rel = (0.0, 0.0)
    re_ = d.get("relative_error", body.get("relative_error"))
    if re_ not in (None, ""):
        if not isinstance(re_, dict):
            raise DataFormatError(f"expected an object with delta_x/delta_y or \"\", got {re_!r}",
                                  path=path, field="relative_error")
        vals = []
        for k in ("delta_x", "delta_y"):
            v = re_.get(k, "")
            try:
                vals.append(0.0 if v in ("", None) else _number(v))
            except (TypeError, ValueError):
                raise DataFormatError(f"expected a number or \"\", got {v!r}", path=path,
                                      field=f"relative_error.{k}") from None
        rel = (vals[0], vals[1])
    return Extrinsic(T=geometry.make_transform(R, t), relative_error=rel, det=det,
                     orthonormality_error=err)


def read_calibration(
    intrinsic_path: str | Path,
    lidar_to_camera_path: str | Path,
    lidar_to_world_path: str | Path | None = None,
    *,
    image_size: tuple[int, int] | list[int] | None = None,
    notes: list[str] | None = None,
    distortion: str = "ignore",
) -> Calibration:
    """Reads the calibration files of one frame into a ``Calibration``.

    irujax projects with the pinhole ``K [R|t]`` alone, as the official DAIR tools do, so a
    non-zero ``cam_D`` that moves pixels by more than ``DISTORTION_TOLERANCE_PX``
    (``distortion_shift_px``) is never passed over silently: ``distortion="error"`` (what
    ``irujax map`` asks for unless ``--ignore-distortion``) refuses it, ``"ignore"`` keeps it
    in ``Calibration.distortion`` and adds a note saying by how much projections are off if
    the images are not already undistorted.

    Args:
      intrinsic_path: ``calib/camera_intrinsic/{id}.json``.
      lidar_to_camera_path: ``calib/virtuallidar_to_camera/{id}.json``.
      lidar_to_world_path: ``calib/virtuallidar_to_world/{id}.json``, or None (DAIR-V2X-I).
      image_size: (width, height) to use when the intrinsics have no ``width``/``height``
        (e.g. taken from the image header); ignored otherwise.
      notes: receives warning lines (non-orthonormal rotations, P vs cam_K, ...).
      distortion: ``"error"`` or ``"ignore"`` (above).

    Raises:
      MissingDataError: a file or a required key is missing.
      CalibrationError: unusable values (NaN, zero focal length, reflected/singular rotation),
        or non-zero distortion with ``distortion="error"``.
    """
    if distortion not in DISTORTION_POLICIES:
        raise ValueError(f"distortion must be one of {DISTORTION_POLICIES}, got {distortion!r}")
    intr = read_intrinsics(intrinsic_path, notes=notes)
    size = intr.image_size
    if size is None:
        if image_size is None:
            raise MissingDataError("missing (and no image to take the size from)",
                                   path=intrinsic_path, field="width")
        size = (int(image_size[0]), int(image_size[1]))
        _note(notes, f"{intrinsic_path}: width/height: missing; taken from the image "
              f"({size[0]}x{size[1]})")
    _check_distortion(intrinsic_path, intr, size, distortion, notes)
    cam = read_extrinsic(lidar_to_camera_path, field="calib_virtuallidar_to_camera_path",
                         notes=notes)
    world = None
    if lidar_to_world_path is not None:
        world = read_extrinsic(lidar_to_world_path, field="calib_virtuallidar_to_world_path",
                               notes=notes).T
        up = float(geometry.orthonormalize(world[:3, :3])[2, 2])  # world-z of the sensor's z
        tilt = math.degrees(math.acos(min(1.0, max(-1.0, up))))
        if tilt > MAX_WORLD_TILT_DEG:
            raise CalibrationError(
                f"the virtual-LiDAR z axis is {tilt:.0f}° from world up (more than "
                f"{MAX_WORLD_TILT_DEG:g}°); the virtual-LiDAR frame has z up and its x-y plane "
                "parallel to the ground", path=lidar_to_world_path, field="rotation")
    return Calibration(K=intr.K, image_size=size, T_cam_lidar=cam.T, distortion=intr.distortion,
                       T_world_lidar=world, P=intr.P)


def _check_distortion(path: str | Path, intr: Intrinsics, size: tuple[int, int], policy: str,
                      notes: list[str] | None) -> None:  # fmt: skip
    shift = distortion_shift_px(intr.K, intr.distortion, size)
    if shift == 0.0:
        return
    coeffs = ", ".join(f"{v:g}" for v in intr.distortion)
    if shift <= DISTORTION_TOLERANCE_PX:
        _note(notes, f"{path}: cam_D: distortion [{coeffs}] moves pixels by at most {shift:.2f} "
              "px; negligible, ignored")
        return
    what = (f"non-zero distortion [{coeffs}] (OpenCV's k1, k2, p1, p2, k3) moves image points by "
            f"up to {shift:.1f} px")
    if policy == "error":
        raise CalibrationError(f"{what}; irujax projects with the pinhole cam_K alone (as the "
                               "official DAIR tools do). If the images are already undistorted, "
                               "pass --ignore-distortion; otherwise undistort them "
                               "(cv2.undistort) and write cam_D as zeros", path=path,
                               field="cam_D")  # fmt: skip
    _note(notes, f"{path}: cam_D: {what}; ignored: projecting with the pinhole cam_K alone, "
          "which is right only if the images are already undistorted")


def calibration_checks(calibration: Calibration) -> dict[str, Any]:
    """Sanity numbers of a calibration, JSON-able (for ``irujax info``).

    Keys: ``fx fy cx cy width height``; ``cam_lidar_det``, ``cam_lidar_orthonormality_error``
    (``max |R Rᵀ - I|``), ``camera_center_lidar`` (rigid), ``camera_height_above_lidar``;
    ``world_lidar_det`` / ``world_lidar_orthonormality_error`` (None without a world pose);
    ``P_K_max_abs_diff`` (None without P).
    """
    K = calibration.K

    def rot(T: np.ndarray | None) -> tuple[float | None, float | None]:
        if T is None:
            return None, None
        R = T[:3, :3]
        return float(np.linalg.det(R)), float(np.max(np.abs(R @ R.T - np.eye(3))))

    c_det, c_err = rot(calibration.T_cam_lidar)
    w_det, w_err = rot(calibration.T_world_lidar)
    center = calibration.camera_center_lidar
    return {
        "fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
        "width": calibration.image_size[0], "height": calibration.image_size[1],
        "cam_lidar_det": c_det, "cam_lidar_orthonormality_error": c_err,
        "camera_center_lidar": [float(v) for v in center],
        "world_lidar_det": w_det, "world_lidar_orthonormality_error": w_err,
        "P_K_max_abs_diff": None if calibration.P is None
        else float(np.max(np.abs(calibration.P[:, :3] - K))),
    }


def _floats(a: np.ndarray) -> list:
    return [float(v) for v in np.ravel(a)]


def intrinsic_json(calibration: Calibration) -> dict[str, Any]:
    """The ``camera_intrinsic`` file content the SPD writer emits.

    ``cam_K`` flat row-major 9, ``cam_D`` the calibration's distortion (zeros for undistorted
    images), ``width``, ``height``, ``P = [K | 0]`` flat 12, so that readers that prefer
    ``P`` (UniV2X) and readers that use ``cam_K`` (DAIR tools) agree.
    """
    K = calibration.K
    return {
        "cam_K": _floats(K),
        "cam_D": _floats(calibration.distortion),
        "width": int(calibration.image_size[0]),
        "height": int(calibration.image_size[1]),
        "P": _floats(np.c_[K, np.zeros(3)]),
    }


def extrinsic_json(T: np.ndarray) -> dict[str, Any]:
    """A ``virtuallidar_to_*`` file content: ``rotation`` 3x3 lists, ``translation`` 3x1 lists."""
    T = np.asarray(T, dtype=np.float64)
    return {
        "rotation": [[float(v) for v in row] for row in T[:3, :3]],
        "translation": [[float(v)] for v in T[:3, 3]],
    }
