"""Small host-side rigid-transform helpers (NumPy, float64).

Transforms are 4x4 homogeneous matrices named ``T_dst_src``: ``p_dst = T_dst_src @ p_src``.
Composition reads right to left: ``T_c_a = T_c_b @ T_b_a``.
"""

import numpy as np
from numpy.typing import ArrayLike


def make_transform(R: ArrayLike, t: ArrayLike) -> np.ndarray:
    """The 4x4 transform with rotation block ``R`` (3x3) and translation ``t`` (3,) or (3, 1).

    >>> make_transform(np.eye(3), [1, 2, 3])[:3, 3]
    array([1., 2., 3.])
    """
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64).reshape(3, 3)
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def orthonormalize(R: ArrayLike) -> np.ndarray:
    """The proper rotation nearest to ``R`` in Frobenius norm (polar decomposition ``U Vᵀ``).

    Matches what UniV2X does for DAIR's non-orthonormal calibrations. A reflection (negative
    determinant) cannot be repaired into a rotation and raises ``ValueError``; so does a
    singular matrix.

    >>> R = np.diag([1.0, 0.9, 1.1])
    >>> np.allclose(orthonormalize(R), np.eye(3))
    True
    """
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    if not np.all(np.isfinite(R)):
        raise ValueError("rotation has non-finite entries")
    U, s, Vt = np.linalg.svd(R)
    if s[-1] <= 1e-9 * max(s[0], 1e-300):
        raise ValueError(f"rotation is singular (singular values {s.round(6).tolist()})")
    if np.linalg.det(R) < 0:
        raise ValueError(f"rotation is a reflection (det {np.linalg.det(R):.4f})")
    return U @ Vt


def rigidify(T: ArrayLike) -> np.ndarray:
    """``T`` with its rotation block replaced by ``orthonormalize`` of it; translation kept."""
    T = np.asarray(T, dtype=np.float64)
    return make_transform(orthonormalize(T[:3, :3]), T[:3, 3])


def invert(T: ArrayLike) -> np.ndarray:
    """Inverse of a 4x4 transform with a general 3x3 block: ``R⁻¹`` and ``-R⁻¹ t``.

    A general inverse, not the transpose, as the official DAIR tools do, because the given
    rotations are not always orthonormal.
    """
    T = np.asarray(T, dtype=np.float64)
    Rinv = np.linalg.inv(T[:3, :3])
    return make_transform(Rinv, -Rinv @ T[:3, 3])


def apply(T: ArrayLike, points: ArrayLike) -> np.ndarray:
    """Maps (N, 3) points by the 4x4 ``T``; returns (N, 3) float64."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rotation_z(yaw: float) -> np.ndarray:
    """The 3x3 rotation by ``yaw`` radians about +z (counter-clockwise seen from above)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
