"""The vector-map columns drawn on the map raster's pixel grid: to check them against a
record's own raster (per layer) and to show them over it (the inspect sheet).

The grid is the raster's (:mod:`nova_data.features.map_raster`): ``size_px`` square over
[-R, R] m of the ego frame, row 0 ahead, column 0 left; the vectors' window may reach
past it (it is cut off) or fall short of it (60 x 30 m against the raster's 50 x 50 m).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from nova_data.features.map_raster import MapRasterConfig
from nova_data.map_elements import MAP_VECTOR_CLASSES

__all__ = ["RASTER_LAYER_CLASSES", "ego_to_px", "vector_masks"]

_SHIFT = 4  # cv2 sub-pixel bits, as the raster draws with
# Raster layer -> the vector classes drawn into it, and how: lanes as their centreline
# swept to a lane's width, dividers as lines of the raster's line width, outlines filled.
RASTER_LAYER_CLASSES = {
    "lane": ("lane_centerline",),
    "divider": ("lane_divider", "road_divider"),
    "ped_crossing": ("ped_crossing",),
    "stop_line": ("stop_line",),
}
_FILLED = ("ped_crossing", "stop_line")


def ego_to_px(points: NDArray, cfg: MapRasterConfig) -> NDArray[np.float64]:
    """(..., 2) ego-frame (x forward, y left) metres -> (..., 2) raster (col, row) pixel
    coordinates (pixel centres at integers)."""
    r, res = cfg.radius_m, cfg.resolution_m
    pts = np.asarray(points, np.float64)
    return np.stack([(r - pts[..., 1]) / res - 1.0, (r - pts[..., 0]) / res - 1.0], axis=-1)


def vector_masks(
    points: NDArray[np.float32],
    valid: NDArray[np.bool_],
    classes: NDArray[np.int8],
    cfg: MapRasterConfig,
    lane_width_m: float = 3.5,
) -> dict[str, NDArray[np.bool_]]:
    """Raster layer name -> (N, N) bool: a record's ``map_vec_points`` / ``_valid`` /
    ``_class`` drawn as :data:`RASTER_LAYER_CLASSES` says (``lane_width_m``: the width a
    lane centreline is swept to)."""
    n = cfg.size_px
    widths = {"lane": lane_width_m, "divider": cfg.line_width_m}
    out = {}
    for layer, names in RASTER_LAYER_CLASSES.items():
        mask = np.zeros((n, n), np.uint8)
        wanted = [MAP_VECTOR_CLASSES.index(c) for c in names]
        rows = np.flatnonzero(valid & np.isin(classes, wanted))
        polys = [np.round(ego_to_px(points[k], cfg) * (1 << _SHIFT)).astype(np.int32) for k in rows]
        if polys and layer in _FILLED:
            for p in polys:
                cv2.fillPoly(mask, [p], 1, cv2.LINE_8, _SHIFT)
        elif polys:
            thick = max(1, round(widths[layer] / cfg.resolution_m))
            cv2.polylines(mask, polys, False, 1, thick, cv2.LINE_8, _SHIFT)
        out[layer] = mask.astype(bool)
    return out
