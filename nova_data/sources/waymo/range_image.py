"""Waymo TOP range images -> vehicle-frame points (shared/reference/waymo-format.md).

Inclinations reversed (row 0 = highest beam), azimuth per column minus the extrinsic yaw,
then, with per-pixel poses, each return moved through its own pose to the frame's vehicle
pose (the TOP laser sweeps while the car moves). Returns with range <= 0 are dropped.
"""

from __future__ import annotations

import math

import numpy as np

from nova_data.errors import SourceError
from nova_data.sources.waymo.components import Segment

__all__ = ["range_image_to_points", "top_points"]


def _rot_zyx(roll, pitch, yaw) -> np.ndarray:
    """(..., 3, 3) Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


def range_image_to_points(
    ri: np.ndarray,
    extrinsic: np.ndarray,
    inclinations: np.ndarray,
    frame_pose: np.ndarray | None = None,
    pixel_pose: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle-frame points (N, 3) float64 and their (N, 2) [intensity, row] from a range
    image (H, W, >=2); ``inclinations`` ascending (H,), rad; ``extrinsic`` lidar->vehicle
    (4, 4). With ``pixel_pose`` (H, W, 6: roll, pitch, yaw, x, y, z) and ``frame_pose``
    (world_from_vehicle, 4x4), points are moved to the frame's vehicle pose (TOP)."""
    H, W = ri.shape[:2]
    r = ri[..., 0].astype(np.float64)
    incl = np.asarray(inclinations, np.float64)[::-1][:, None]  # row 0 = highest beam
    az = ((np.arange(W, 0, -1) - 0.5) / W * 2 - 1) * np.pi - math.atan2(
        extrinsic[1, 0], extrinsic[0, 0]
    )
    cos_i = np.cos(incl)
    p = np.stack([np.cos(az)[None] * cos_i * r, np.sin(az)[None] * cos_i * r, np.sin(incl) * r], -1)
    p = p @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    keep = r > 0
    pts = p[keep]
    if pixel_pose is not None and frame_pose is not None:
        pp = pixel_pose[keep].astype(np.float64)
        world = np.einsum("nij,nj->ni", _rot_zyx(pp[:, 0], pp[:, 1], pp[:, 2]), pts) + pp[:, 3:6]
        pts = (world - frame_pose[:3, 3]) @ frame_pose[:3, :3]
    rows = np.broadcast_to(np.arange(H)[:, None], (H, W))[keep]
    return pts, np.column_stack([ri[..., 1][keep], rows])


def top_points(payloads, seg: Segment, t: int, top: tuple, frame_pose: np.ndarray) -> np.ndarray:
    """(N, 5) float32 vehicle-frame points of frame ``t``'s TOP first return: x, y, z,
    intensity, row. Reads the frame's range image and pixel poses now."""
    extrinsic, values, lo, hi = top
    ri_values, shape, pp_values = payloads.top(t)
    where = f"{seg.file('lidar')} segment {seg.name} frame {t}"
    if (
        ri_values is None
        or not len(ri_values)
        or shape is None
        or int(np.prod(shape)) != len(ri_values)
    ):
        raise SourceError(f"{where}: empty or misshaped TOP range image")
    H, W = int(shape[0]), int(shape[1])
    # Uniform beams (no values): row centres, as Waymo's compute_inclination.
    incl = np.asarray(values) if values is not None else lo + (np.arange(H) + 0.5) / H * (hi - lo)
    ri = ri_values.reshape(shape)
    pp = None
    if pp_values is not None:
        if len(pp_values) != H * W * 6:
            raise SourceError(f"{where}: TOP pixel poses are not {H}x{W}x6")
        pp = pp_values.reshape(H, W, 6)
    pts, extra = range_image_to_points(ri, extrinsic, incl, frame_pose, pp)
    if not len(pts):
        raise SourceError(f"{where}: TOP range image has no returns")
    return np.column_stack([pts, extra]).astype(np.float32)
