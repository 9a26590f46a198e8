"""The ground texture: the town's map layers painted north-up at a fixed resolution.

The camera samples it where a pixel's ray meets the ground, and the LiDAR reads its
intensity channel, so markings in the image, LiDAR intensity and the map agree by
construction. Raster convention: pixel (row, col) centre sits at
x = x_min + (col + 0.5) * res, y = y_max - (row + 0.5) * res.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import shapely
import shapely.ops
from numpy.typing import NDArray

from nova_data.town.world.layout import TownLayout
from nova_data.town.world.network import RoadNetwork
from nova_data.town.world.polyline import offset_polyline, project_to_polyline

__all__ = ["GRASS_RGB", "GroundTexture", "paint_ground"]

GRASS_RGB = (88, 104, 70)
ASPHALT_RGB = (74, 74, 78)
WALKWAY_RGB = (168, 166, 158)
PARKING_RGB = (84, 82, 86)
WHITE_RGB = (225, 225, 220)
YELLOW_RGB = (220, 180, 50)
# LiDAR intensity (0-255) of each surface: paint reflects far more than asphalt.
INTENSITY = {"grass": 8, "asphalt": 6, "walkway": 18, "paint": 90}
_SHIFT = 3


@dataclass(frozen=True)
class GroundTexture:
    """rgb (H, W, 3) uint8 and intensity (H, W) uint8 rasters, ``res_m`` metres per pixel."""

    rgb: NDArray[np.uint8]
    intensity: NDArray[np.uint8]
    x_min: float
    y_max: float
    res_m: float

    def pixel_coords(
        self, x: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Fractional (col, row) float32 for cv2.remap of world points, x and y (m) of
        any one shape. Taken as two arrays rather than one (..., 2): the camera has one of
        each per pixel, and stacking them first cost a full-frame copy (about 4 % of a
        1600 x 900 render)."""
        col = (x - self.x_min) / self.res_m - 0.5
        row = (self.y_max - y) / self.res_m - 0.5
        return col.astype(np.float32), row.astype(np.float32)


def paint_ground(layout: TownLayout, net: RoadNetwork, res_m: float = 0.1) -> GroundTexture:
    x0, y0, x1, y1 = layout.bounds
    w, h = int(np.ceil((x1 - x0) / res_m)), int(np.ceil((y1 - y0) / res_m))
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[:] = GRASS_RGB
    inten = np.full((h, w), INTENSITY["grass"], np.uint8)

    def to_px(coords) -> NDArray[np.int32]:
        c = np.asarray(coords, dtype=np.float64)
        px = np.stack([(c[:, 0] - x0) / res_m - 0.5, (y1 - c[:, 1]) / res_m - 0.5], axis=1)
        return np.round(px * (1 << _SHIFT)).astype(np.int32)

    def fill(geom, colour, value) -> None:
        for poly in getattr(geom, "geoms", [geom]):
            if poly.is_empty:
                continue
            rings = [to_px(poly.exterior.coords)] + [to_px(r.coords) for r in poly.interiors]
            cv2.fillPoly(rgb, rings, colour, cv2.LINE_AA, _SHIFT)
            cv2.fillPoly(inten, rings, value, cv2.LINE_8, _SHIFT)

    def line(coords, colour, width_m, value) -> None:
        px = to_px(coords)
        thick = max(1, round(width_m / res_m))
        cv2.polylines(rgb, [px], False, colour, thick, cv2.LINE_AA, _SHIFT)
        cv2.polylines(inten, [px], False, value, thick, cv2.LINE_8, _SHIFT)

    for walk in layout.walkways:
        fill(walk, WALKWAY_RGB, INTENSITY["walkway"])
    fill(layout.drivable_area, ASPHALT_RGB, INTENSITY["asphalt"])
    for poly, _, _ in layout.carparks:
        fill(poly, PARKING_RGB, INTENSITY["asphalt"])
    paint = INTENSITY["paint"]
    for divider in layout.lane_dividers:
        for dash in _dashes(divider, 3.0, 6.0):
            line(dash.coords, WHITE_RGB, 0.15, paint)
    for divider, _ in layout.road_dividers:
        coords = np.asarray(divider.coords)
        for off in (-0.15, 0.15):
            line(offset_polyline(coords, off), YELLOW_RGB, 0.12, paint)
    for _, poly, rid in layout.ped_crossings:
        for bar in _zebra_bars(poly, net.roads[rid].centerline, net.roads[rid].half_width_m):
            fill(bar, WHITE_RGB, paint)
    for stop in net.stop_lines.values():
        fill(stop.polygon, WHITE_RGB, paint)
    # Fine asphalt grain so image features are not flat (seeded: same bytes each run).
    grain = np.random.default_rng(7).integers(-6, 7, size=(h, w, 1), dtype=np.int16)
    rgb = np.clip(rgb.astype(np.int16) + grain, 0, 255).astype(np.uint8)
    return GroundTexture(rgb, inten, x0, y1, res_m)


def _dashes(line: shapely.LineString, dash_m: float, gap_m: float) -> list[shapely.LineString]:
    out, s = [], 0.0
    while s < line.length:
        out.append(shapely.ops.substring(line, s, min(s + dash_m, line.length)))
        s += dash_m + gap_m
    return out


def _zebra_bars(poly, center: NDArray[np.float64], half_width_m: float):
    """Bars 0.5 m wide parallel to the road, every 1 m across it, inside the crosswalk."""
    s_mid, _ = project_to_polyline(center, np.array(poly.centroid.coords[0])[None])
    s_mid = float(s_mid[0])
    bars = []
    for off in np.arange(-half_width_m + 0.5, half_width_m - 0.2, 1.0):
        lane = shapely.LineString(offset_polyline(center, off))
        piece = shapely.ops.substring(lane, s_mid - 1.4, s_mid + 1.4)
        bars.append(piece.buffer(0.25, cap_style="flat"))
    return bars
