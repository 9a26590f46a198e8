"""Upright boxes in the world: footprints, overlap tests (separating axes), corners."""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray

__all__ = ["box_corners_3d", "footprint", "footprint_polygon", "footprints_overlap"]


def footprint(center_xy, yaw_rad: float, length_m: float, width_m: float) -> NDArray[np.float64]:
    """(4, 2) footprint corners, counter-clockwise from front-left... front-right last."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * [
        length_m / 2,
        width_m / 2,
    ]
    rot = np.array([[c, -s], [s, c]])
    return half @ rot.T + np.asarray(center_xy, dtype=np.float64)[:2]


def footprint_polygon(
    center_xy, yaw_rad: float, length_m: float, width_m: float
) -> shapely.Polygon:
    return shapely.Polygon(footprint(center_xy, yaw_rad, length_m, width_m))


def footprints_overlap(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Whether two convex (4, 2) footprints overlap (touching counts), by separating axes."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for ex, ey in edges:
            axis = np.array([-ey, ex])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def box_corners_3d(center, size_lwh, yaw_rad: float) -> NDArray[np.float64]:
    """(8, 3) corners: bottom 4 (as :func:`footprint`), then top 4."""
    length, w, h = size_lwh
    fp = footprint(center[:2], yaw_rad, length, w)
    z0, z1 = center[2] - h / 2, center[2] + h / 2
    return np.concatenate(
        [np.column_stack([fp, np.full(4, z0)]), np.column_stack([fp, np.full(4, z1)])]
    )
