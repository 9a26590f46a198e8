"""Unit quaternions in [w, x, y, z] order (the nuScenes and Waymo convention).

All functions are pure, compute in float64 and never change their inputs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nova_data.errors import GeometryError
from nova_data.geometry._checks import FloatArray, as_float64

__all__ = [
    "normalize_quaternion",
    "quaternion_from_rotation",
    "quaternion_from_yaw",
    "rotation_from_quaternion",
    "yaw_from_rotation",
]

# Below this norm a quaternion carries no usable rotation: rejecting it beats guessing.
_MIN_NORM = 1e-9


def normalize_quaternion(q_wxyz: Any, *, name: str = "quaternion") -> FloatArray:
    """Return the unit quaternion (4,) float64 pointing the same way as ``q_wxyz``.

    Args:
        q_wxyz: (4,) quaternion [w, x, y, z]; any non-zero norm.
        name: what to call the value in error messages (a token, a file).

    Raises:
        GeometryError: wrong shape, NaN/inf, or a norm below 1e-9.
    """
    q = as_float64(name, q_wxyz, (4,))
    norm = float(np.linalg.norm(q))
    if norm < _MIN_NORM:
        raise GeometryError(f"{name}: zero-norm quaternion {q.tolist()} has no rotation")
    return q / norm


def rotation_from_quaternion(q_wxyz: Any, *, name: str = "quaternion") -> FloatArray:
    """Rotation matrix (3, 3) float64 of the quaternion [w, x, y, z] (normalised first).

    The matrix maps vectors of the rotated frame into the reference frame
    (``ref_R_rot @ v_rot``), as in nuScenes' ``Quaternion(q).rotation_matrix``.
    """
    w, x, y, z = normalize_quaternion(q_wxyz, name=name)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def quaternion_from_rotation(rotation: Any, *, name: str = "rotation") -> FloatArray:
    """Unit quaternion (4,) [w, x, y, z] of a rotation matrix (3, 3), with w >= 0.

    Uses Shepperd's method (largest diagonal pivot) so it is stable near 180 degrees.
    The input is re-orthonormalised through the nearest rotation (SVD) first.

    Raises:
        GeometryError: wrong shape, NaN/inf, or a matrix far from a rotation
            (determinant not near +1).
    """
    m = as_float64(name, rotation, (3, 3))
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0 or not np.allclose(m, r, atol=1e-3):
        raise GeometryError(f"{name}: not a rotation matrix (det={np.linalg.det(m):.4f})")
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    out = np.array(q, dtype=np.float64)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def quaternion_from_yaw(yaw_rad: float) -> FloatArray:
    """Unit quaternion (4,) [w, x, y, z] of a rotation of ``yaw_rad`` about +z (CCW)."""
    if not math.isfinite(yaw_rad):
        raise GeometryError(f"yaw_rad: not finite ({yaw_rad})")
    half = 0.5 * yaw_rad
    return np.array([math.cos(half), 0.0, 0.0, math.sin(half)], dtype=np.float64)


def yaw_from_rotation(rotation: Any) -> float:
    """Heading (rad, CCW from +x, in (-pi, pi]) of a rotation matrix (3, 3).

    ``atan2(R[1, 0], R[0, 0])``: the direction of the rotated x axis projected onto the
    xy plane; small roll and pitch (as in nuScenes ego poses) do not change it.
    """
    r = as_float64("rotation", rotation, (3, 3))
    return math.atan2(r[1, 0], r[0, 0])
