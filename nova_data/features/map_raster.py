"""Ego-centred, heading-up map raster: one bit-plane per layer.

Pixel convention (docs/map-raster.md): a tile of ``size_px`` x ``size_px`` covers
[-R, R] x [-R, R] metres of the ego frame (R = ``radius_m``; resolution 2R / size_px).
Row 0 is ahead, column 0 is left: pixel (row, col) has its centre at ego
x = R - (row + 1) * res (forward), y = R - (col + 1) * res (left), so the ego sits at the
centre of pixel (N/2 - 1, N/2 - 1). This is nuScenes' get_map_mask grid turned heading-up
(``ours = devkit[::-1, ::-1].T``), so the two agree pixel for pixel. A polygon covers the
pixels whose centres it contains (OpenCV fillPoly, 1/16 px vertex precision); lines are
drawn ``line_width_m`` wide.

Two paths give the same tile: :func:`rasterize_vector` draws the vector map per frame (the
test oracle); :class:`SceneRaster` draws a region once at twice the tile resolution,
packs up to 8 layers into the bits of one uint8 image and crops each tile with one
``cv2.warpAffine`` (nearest), which is the fast path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray

from nova_data.config.settings import setting
from nova_data.errors import ConfigError
from nova_data.log_objects import VectorMap

__all__ = [
    "DEFAULT_MAP_LAYERS",
    "LAYER_SOURCES",
    "MAX_RASTER_EXTENT_M",
    "MapRasterConfig",
    "SceneRaster",
    "SceneTiles",
    "rasterize_vector",
]

DEFAULT_MAP_LAYERS = (
    "drivable_area",
    "lane",
    "divider",
    "ped_crossing",
    "walkway",
    "stop_line",
    "traffic_control",
    "carpark_area",
)
# Raster layer -> vector-map layers drawn into it.
LAYER_SOURCES = {
    "drivable_area": ("drivable_area",),
    "lane": ("lane", "lane_connector"),
    "divider": ("road_divider", "lane_divider"),
    "ped_crossing": ("ped_crossing",),
    "walkway": ("walkway",),
    "stop_line": ("stop_line",),
    "traffic_control": ("traffic_control",),
    "carpark_area": ("carpark_area",),
    "road_segment": ("road_segment",),
}
_SHIFT = 4


@dataclass(frozen=True)
class MapRasterConfig:
    """radius_m: half the tile side (m); size_px: tile side (px); coarse ablation: size 125."""

    radius_m: float = setting(25.0, "Half the tile side, m.", low=1e-3, cli=None)
    size_px: int = setting(256, "Tile side, px.", low=8, high=8192, cli=None)
    layers: tuple[str, ...] = setting(
        DEFAULT_MAP_LAYERS, "Bit-planes, in order.", choices=tuple(LAYER_SOURCES), cli=None
    )
    line_width_m: float = setting(0.4, "Width lines are drawn with, m.", low=0.0, cli=None)

    def __post_init__(self) -> None:
        if not 1 <= len(self.layers) <= 8:
            raise ConfigError(f"map layers: need 1-8 layers, got {len(self.layers)}")

    @property
    def resolution_m(self) -> float:
        return 2.0 * self.radius_m / self.size_px


def _draw(mask: NDArray[np.uint8], geom, to_px, line_px: int, value: int = 1) -> None:
    """Draw one geometry (polygon parts one per fillPoly call; lines as polylines)."""
    for part in getattr(geom, "geoms", [geom]):
        if part.is_empty:
            continue
        if part.geom_type == "Polygon":
            rings = [to_px(np.asarray(part.exterior.coords))]
            rings += [to_px(np.asarray(r.coords)) for r in part.interiors]
            cv2.fillPoly(mask, rings, value, cv2.LINE_8, _SHIFT)
        elif part.geom_type == "LineString":
            cv2.polylines(
                mask, [to_px(np.asarray(part.coords))], False, value, line_px, cv2.LINE_8, _SHIFT
            )
        else:
            _draw(mask, part, to_px, line_px, value)


def rasterize_vector(
    vmap: VectorMap, x_m: float, y_m: float, yaw_rad: float, cfg: MapRasterConfig
) -> NDArray[np.bool_]:
    """(L, N, N) bool tile at ego pose (x, y, yaw) in the world frame, from vector geometry."""
    R, res, N = cfg.radius_m, cfg.resolution_m, cfg.size_px
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    reach = R * math.sqrt(2.0) + 1.0
    bounds = (x_m - reach, y_m - reach, x_m + reach, y_m + reach)

    def to_px(coords: NDArray[np.float64]) -> NDArray[np.int32]:
        dx, dy = coords[:, 0] - x_m, coords[:, 1] - y_m
        fwd, left = c * dx + s * dy, -s * dx + c * dy
        px = np.stack([(R - left) / res - 1.0, (R - fwd) / res - 1.0], axis=1)
        return np.round(px * (1 << _SHIFT)).astype(np.int32)

    line_px = max(1, round(cfg.line_width_m / res))
    out = np.zeros((len(cfg.layers), N, N), np.uint8)
    clip = shapely.box(*bounds)
    for k, name in enumerate(cfg.layers):
        for src in LAYER_SOURCES[name]:
            if src not in vmap.layers:
                continue
            for geom in vmap.query(src, bounds):
                _draw(out[k], geom.intersection(clip), to_px, line_px)
    return out.astype(bool)


MAX_RASTER_EXTENT_M = 600.0  # side of the largest pre-drawn map region (~38 MB packed)


class SceneTiles:
    """Map tiles of one scene from pre-drawn regions whose size is bounded by the tile's.

    A scene whose track (padded by ``pad_m``) fits in ``max_extent_m`` x ``max_extent_m``
    is drawn once over that box (one :class:`SceneRaster`). A longer one is drawn in
    square windows of ``max_extent_m`` centred where a tile is asked for and redrawn
    when a tile leaves the current one, so memory never grows with the scene's extent
    (a pose glitch of kilometres cannot ask for gigabytes).
    """

    def __init__(
        self,
        vmap: VectorMap,
        track_xy: NDArray[np.float64],
        cfg: MapRasterConfig,
        pad_m: float,
        max_extent_m: float = MAX_RASTER_EXTENT_M,
    ) -> None:
        self.vmap, self.cfg, self.max_extent_m = vmap, cfg, max_extent_m
        # What a tile reaches from its centre: its corner, plus a pixel.
        self.reach_m = cfg.radius_m * math.sqrt(2.0) + 2.0 * cfg.resolution_m
        lo, hi = track_xy.min(0) - pad_m, track_xy.max(0) + pad_m
        self._box: tuple[float, float, float, float] | None = None
        self._raster: SceneRaster | None = None
        if np.all(hi - lo <= max_extent_m):
            self._box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
            self._raster = SceneRaster(vmap, self._box, cfg)

    def tile(self, x_m: float, y_m: float, yaw_rad: float) -> NDArray[np.bool_]:
        """(L, N, N) bool tile at ego pose (x, y, yaw), as :meth:`SceneRaster.tile`."""
        x0, y0, x1, y1 = self._box or (np.inf, np.inf, -np.inf, -np.inf)
        r = self.reach_m
        if not (x0 + r <= x_m <= x1 - r and y0 + r <= y_m <= y1 - r):
            half = self.max_extent_m / 2.0
            self._box = (x_m - half, y_m - half, x_m + half, y_m + half)
            self._raster = None  # the old window's memory goes before the new one's
            self._raster = SceneRaster(self.vmap, self._box, self.cfg)
        return self._raster.tile(x_m, y_m, yaw_rad)


class SceneRaster:
    """A region of the map pre-drawn at ``cfg.resolution_m / oversample`` m/px, bit-packed.

    ``bounds`` (x0, y0, x1, y1) world metres must cover every tile asked for (pad by
    radius * sqrt(2)); tiles reaching outside are zero there.
    """

    def __init__(
        self,
        vmap: VectorMap,
        bounds: tuple[float, float, float, float],
        cfg: MapRasterConfig,
        oversample: int = 2,
    ) -> None:
        self.cfg = cfg
        self.res = cfg.resolution_m / oversample
        x0, y0, x1, y1 = bounds
        self.x0, self.y1 = x0, y1
        w, h = math.ceil((x1 - x0) / self.res), math.ceil((y1 - y0) / self.res)
        self.packed = np.zeros((h, w), np.uint8)
        line_px = max(1, round(cfg.line_width_m / self.res))
        clip = shapely.box(*bounds)

        def to_px(coords: NDArray[np.float64]) -> NDArray[np.int32]:
            px = np.stack(
                [(coords[:, 0] - x0) / self.res - 0.5, (y1 - coords[:, 1]) / self.res - 0.5], 1
            )
            return np.round(px * (1 << _SHIFT)).astype(np.int32)

        for k, name in enumerate(cfg.layers):
            plane = np.zeros((h, w), np.uint8)
            for src in LAYER_SOURCES[name]:
                if src in vmap.layers:
                    for geom in vmap.query(src, bounds):
                        _draw(plane, geom.intersection(clip), to_px, line_px)
            self.packed |= (plane > 0).astype(np.uint8) << k

    def tile(self, x_m: float, y_m: float, yaw_rad: float) -> NDArray[np.bool_]:
        """(L, N, N) bool tile at ego pose (x, y, yaw): one warpAffine, then unpack bits."""
        R, res, N = self.cfg.radius_m, self.cfg.resolution_m, self.cfg.size_px
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)

        def src_of(col: float, row: float) -> tuple[float, float]:
            fwd, left = R - (row + 1.0) * res, R - (col + 1.0) * res
            xw, yw = x_m + c * fwd - s * left, y_m + s * fwd + c * left
            return (xw - self.x0) / self.res - 0.5, (self.y1 - yw) / self.res - 0.5

        o, ex, ey = np.array(src_of(0, 0)), np.array(src_of(1, 0)), np.array(src_of(0, 1))
        M = np.column_stack([ex - o, ey - o, o])
        tile = cv2.warpAffine(
            self.packed,
            M,
            (N, N),
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        bits = np.arange(len(self.cfg.layers), dtype=np.uint8)
        return ((tile[None] >> bits[:, None, None]) & 1).astype(bool)
