"""Pinhole camera in the OpenCV convention: x right, y down, z forward (optical axis).

Intrinsics ``K`` are (3, 3) float64 ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels,
with the pixel-centre convention of OpenCV: pixel (u, v) covers [u - 0.5, u + 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.errors import GeometryError
from nova_data.geometry._checks import FloatArray, as_float64

__all__ = [
    "MIN_DEPTH_M",
    "Projection",
    "intrinsics_after_crop",
    "intrinsics_after_resize",
    "project_points",
]

# Points closer than this to the image plane are culled: they project to huge, unstable
# pixel coordinates and belong to the ego vehicle in practice.
MIN_DEPTH_M = 1.0


@dataclass(frozen=True, eq=False)
class Projection:
    """Result of :func:`project_points` for N input points.

    Attributes:
        uv: (N, 2) float64 pixel coordinates (u = column, v = row); meaningless where not valid.
        depth_m: (N,) float64 z in the camera frame, metres.
        valid: (N,) bool: in front of the camera (z > min depth) and inside the image.
    """

    uv: FloatArray
    depth_m: FloatArray
    valid: NDArray[np.bool_]


def _check_intrinsics(intrinsics: Any) -> FloatArray:
    k = as_float64("intrinsics", intrinsics, (3, 3))
    if k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0.0, 0.0, 1.0]):
        raise GeometryError(f"intrinsics: not a pinhole matrix with fx, fy > 0: {k.tolist()}")
    return k


def project_points(
    points_cam: Any,
    intrinsics: Any,
    width_px: int,
    height_px: int,
    *,
    min_depth_m: float = MIN_DEPTH_M,
) -> Projection:
    """Project (N, 3) camera-frame points (m) through ``intrinsics`` onto a width x height image.

    A point is valid when ``z > min_depth_m`` and its pixel lies in
    ``[-0.5, width - 0.5) x [-0.5, height - 0.5)`` (inside some pixel).
    """
    pts = as_float64("points_cam", points_cam, (None, 3))
    k = _check_intrinsics(intrinsics)
    depth = pts[:, 2].copy()
    in_front = depth > min_depth_m
    safe_z = np.where(in_front, depth, 1.0)
    u = k[0, 0] * pts[:, 0] / safe_z + k[0, 1] * pts[:, 1] / safe_z + k[0, 2]
    v = k[1, 1] * pts[:, 1] / safe_z + k[1, 2]
    inside = (u >= -0.5) & (u < width_px - 0.5) & (v >= -0.5) & (v < height_px - 0.5)
    return Projection(np.stack([u, v], axis=1), depth, in_front & inside)


def intrinsics_after_resize(
    intrinsics: Any, src_size_wh: tuple[int, int], dst_size_wh: tuple[int, int]
) -> FloatArray:
    """Intrinsics (3, 3) of an image resized from ``src_size_wh`` to ``dst_size_wh`` (w, h).

    Matches ``cv2.resize`` with the pixel-centre convention: a pixel centre u maps to
    ``(u + 0.5) * sx - 0.5``, so ``cx' = (cx + 0.5) * sx - 0.5`` and ``fx' = fx * sx``.
    The scales may differ per axis (a 16:9 image resized to a square).
    """
    k = _check_intrinsics(intrinsics)
    sx = dst_size_wh[0] / src_size_wh[0]
    sy = dst_size_wh[1] / src_size_wh[1]
    out = k.copy()
    out[0, 0] *= sx
    out[0, 1] *= sx
    out[1, 1] *= sy
    out[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
    return out


def intrinsics_after_crop(intrinsics: Any, left_px: int, top_px: int) -> FloatArray:
    """Intrinsics (3, 3) of the image cropped to start at column ``left_px``, row ``top_px``."""
    k = _check_intrinsics(intrinsics)
    out = k.copy()
    out[0, 2] -= left_px
    out[1, 2] -= top_px
    return out
