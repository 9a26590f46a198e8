"""LiDAR depth for the camera: projection, deterministic z-buffer, completion, tokens.

Pose chain (as nuScenes' devkit): lidar -> ego (at LiDAR time) -> world -> ego (at camera
time) -> camera (OpenCV). Points with camera z <= ``MIN_DEPTH_M`` are culled. The z-buffer
keeps, per pixel, the nearest point, decided by sorting on an int64 key (pixel index in the
high bits, float32 depth bits in the low bits), so ties resolve the same way every run.

Completion (IP-Basic style, OpenCV morphology) runs at 1 / ``completion_scale`` of the
depth resolution, where the ring gaps of a 32-beam LiDAR (~23 px at 1280x720) shrink to a
few pixels, then is upsampled. ``valid`` marks pixels inside LiDAR coverage: within a ring
gap of a real return; completed depth is zero outside it, never invented.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from nova_data.config.settings import setting
from nova_data.geometry import MIN_DEPTH_M, SE3

__all__ = [
    "PNG_FILTERS",
    "DepthConfig",
    "complete_depth",
    "depth_png16",
    "depth_tokens",
    "lidar_in_camera",
    "project_sparse",
]

_DIAMOND5 = np.array(
    [[0, 0, 1, 0, 0], [0, 1, 1, 1, 0], [1, 1, 1, 1, 1], [0, 1, 1, 1, 0], [0, 0, 1, 0, 0]], np.uint8
)


# PNG row filters of the depth image (``DepthConfig.png_filter``): the same lossless KITTI
# PNG16 either way, different bytes. "up" predicts every row from the one above (3.4x
# faster to encode and 2.2x faster to decode than "adaptive", 1.4x the bytes: measured in
# docs/benchmarks.md); "adaptive" lets libpng choose a filter per row with run-length
# deflate, the bytes every converter version before the option wrote.
PNG_FILTERS = {
    "up": [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP],
    "adaptive": [
        cv2.IMWRITE_PNG_COMPRESSION,
        1,
        cv2.IMWRITE_PNG_STRATEGY,
        cv2.IMWRITE_PNG_STRATEGY_RLE,
    ],
}


@dataclass(frozen=True)
class DepthConfig:
    """width/height: depth image px (same field of view as the camera); grid: tokens per side;
    max_depth_m: clip (16-bit KITTI encoding tops out at 255.99 m); png_filter: how
    ``depth_u16`` is PNG-filtered, a key of :data:`PNG_FILTERS` (decoded values identical)."""

    width: int = setting(1280, "Depth image width, px.", low=1, high=16384, cli=None)
    height: int = setting(720, "Depth image height, px.", low=1, high=16384, cli=None)
    grid: int = setting(16, "Depth tokens per side.", low=1, high=1024, cli=None)
    max_depth_m: float = setting(80.0, "Depth clip, m.", low=1e-3, cli=None)
    completion_scale: int = setting(
        4, "Completion runs at 1 / this resolution.", low=1, high=64, cli=None
    )
    # At completion scale: the ring gap a pixel may sit in and be valid.
    coverage_gap_px: int = setting(
        7, "Widest ring gap a valid pixel may sit in, px at completion scale.", low=0, cli=None
    )
    png_filter: str = setting(
        "up", "PNG row filter of depth_u16.", choices=tuple(PNG_FILTERS), cli=None
    )


def lidar_in_camera(
    points_lidar: NDArray,
    ego_from_lidar: SE3,
    world_from_ego_lidar: SE3,
    world_from_ego_camera: SE3,
    ego_from_camera: SE3,
) -> NDArray[np.float64]:
    """(N, 3) float64 points in the camera frame (m) from (N, >=3) LiDAR-frame points."""
    camera_from_lidar = (
        ego_from_camera.inverse()
        @ world_from_ego_camera.inverse()
        @ world_from_ego_lidar
        @ ego_from_lidar
    )
    return camera_from_lidar.apply(np.asarray(points_lidar)[:, :3].astype(np.float64))


def project_sparse(
    points_cam: NDArray[np.float64], K: NDArray[np.float64], width: int, height: int
) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Sparse depth (H, W) float32 (0 = no return) by nearest-point z-buffer, and the
    (M, 2) float64 pixel positions (u, v) of the points kept in front of the camera."""
    z = points_cam[:, 2]
    front = z > MIN_DEPTH_M
    p = points_cam[front]
    uv = p[:, :2] / p[:, 2:3] @ np.diag([K[0, 0], K[1, 1]]) + K[:2, 2]
    u, v = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v, depth = u[inside], v[inside], p[inside, 2].astype(np.float32)
    pix = v * width + u
    key = (pix << 32) | depth.view(np.uint32).astype(np.int64)
    order = np.argsort(key, kind="stable")
    pix_sorted = pix[order]
    # The first of each pixel's run (none at all when no point lands in the image).
    first = np.concatenate([[True], pix_sorted[1:] != pix_sorted[:-1]])[: len(pix_sorted)]
    sparse = np.zeros(height * width, np.float32)
    sparse[pix_sorted[first]] = depth[order][first]
    return sparse.reshape(height, width), uv[inside]


def _min_pool(
    sparse: NDArray[np.float32], s: int, returns: NDArray[np.intp]
) -> NDArray[np.float32]:
    """Nearest return per s x s block (0 where a block has none), from the few non-zeros
    (``returns``: their flat indices, ascending)."""
    h, w = sparse.shape
    hs, ws = h // s, w // s
    rows, cols = np.divmod(returns, w)
    inside = (rows < hs * s) & (cols < ws * s)
    rows, cols = rows[inside], cols[inside]
    pooled = np.full(hs * ws, np.inf, np.float32)
    np.minimum.at(pooled, (rows // s) * ws + cols // s, sparse.ravel()[returns[inside]])
    pooled[~np.isfinite(pooled)] = 0.0
    return pooled.reshape(hs, ws)


def complete_depth(
    sparse: NDArray[np.float32], cfg: DepthConfig
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Dense depth (H, W) float32 m (0 outside coverage) and the coverage mask (H, W) bool."""
    h, w = sparse.shape
    s = cfg.completion_scale
    returns = np.flatnonzero(sparse > 0)  # ~30,000 of ~900,000 pixels: index them once
    small = np.minimum(_min_pool(sparse, s, returns), cfg.max_depth_m)
    hit = small > 0.1
    # Invert so that near points win the max-based morphology (IP-Basic).
    inv = np.where(hit, cfg.max_depth_m + 1.0 - small, 0.0).astype(np.float32)
    inv = cv2.dilate(inv, _DIAMOND5)
    inv = cv2.morphologyEx(inv, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    # Ring gaps: normalised convolution (mean of the covered neighbours) interpolates the
    # ground smoothly between rings where a max-dilation would smear the nearer ring.
    kernel = (3, cfg.coverage_gap_px)
    known = (inv > 0.1).astype(np.float32)
    mean = cv2.blur(inv * known, kernel) / np.maximum(cv2.blur(known, kernel), 1e-6)
    inv = np.where(known > 0, inv, mean).astype(np.float32)
    inv = cv2.medianBlur(inv, 5)
    covered = cv2.dilate(hit.astype(np.uint8), np.ones((cfg.coverage_gap_px, 5), np.uint8)) > 0
    covered &= inv > 0.1
    dense_small = np.where(covered, cfg.max_depth_m + 1.0 - inv, 0.0).astype(np.float32)
    dense = cv2.resize(dense_small, (w, h), interpolation=cv2.INTER_NEAREST)
    # Real returns are kept exactly at full resolution.
    dense.flat[returns] = np.minimum(sparse.ravel()[returns], cfg.max_depth_m)
    # Coverage is where depth is: dense_small = max + 1 - inv >= 0.1 wherever covered (inv
    # stays within [0, max + 1 - 0.1] through the max / min / mean / median filters) and 0
    # elsewhere, and a return is > 0; so one comparison replaces resizing the mask.
    return dense, dense > 0


def depth_tokens(
    dense: NDArray[np.float32], valid: NDArray[np.bool_], grid: int
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(grid, grid) mean completed depth over valid pixels (0 without coverage) and the
    (grid, grid) valid fraction per patch; patches split the image as evenly as possible.

    One band of patch rows at a time (no full-image temporary); sums in float64 by numpy's
    pairwise reduction, equal to an exact sum rounded to float32 on the town's depth.
    """
    h, w = dense.shape
    rows = np.linspace(0, h, grid + 1).round().astype(int)
    cols = np.linspace(0, w, grid + 1).round().astype(int)
    column_sums = np.empty((grid, w), np.float64)
    column_counts = np.empty((grid, w), np.int32)
    for band, (top, bottom) in enumerate(zip(rows[:-1], rows[1:])):
        inside = valid[top:bottom]
        kept = np.where(inside, dense[top:bottom], np.float32(0.0))
        np.add.reduce(kept, axis=0, dtype=np.float64, out=column_sums[band])
        np.add.reduce(inside.view(np.uint8), axis=0, dtype=np.int32, out=column_counts[band])
    vsum = np.add.reduceat(column_sums, cols[:-1], 1)
    vcnt = np.add.reduceat(column_counts, cols[:-1], 1).astype(np.float64)
    area = np.outer(np.diff(rows), np.diff(cols))
    tokens = np.where(vcnt > 0, vsum / np.maximum(vcnt, 1), 0.0)
    return tokens.astype(np.float32), (vcnt / area).astype(np.float32)


def depth_png16(dense: NDArray[np.float32], png_filter: str = "up") -> bytes:
    """KITTI convention: uint16 = round(depth_m * 256), 0 = invalid; lossless PNG of
    (H, W) float32 metres, rows filtered as ``png_filter`` (a key of :data:`PNG_FILTERS`)."""
    # In float32: depth * 256 is exact (a power of two), so rounding matches float64's.
    scaled = np.asarray(dense, np.float32) * np.float32(256.0)
    value = np.clip(np.rint(scaled, out=scaled), 0, 65535, out=scaled).astype(np.uint16)
    ok, buf = cv2.imencode(".png", value, PNG_FILTERS[png_filter])
    if not ok:
        raise ValueError("PNG encoding of the depth image failed")
    return buf.tobytes()
