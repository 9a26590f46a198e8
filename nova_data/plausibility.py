"""Limits of what a vehicle log can physically hold, checked as a source reads it.

A pose glitch (a 200 m jump in one sweep) or an absurd value (a translation of 1e300 m, a
focal length of 1e300 px) is not data to convert: it would turn into wrong labels (route
length, speed) that validate, or into a feature stage sized by nonsense. Sources check
their inputs against these limits and raise a SourceError naming the table, token and
the limit.
"""

from __future__ import annotations

import numpy as np

from nova_data.errors import SourceError

__all__ = [
    "FOCAL_PX",
    "MAX_ABS_COORD_M",
    "MAX_LIDAR_RANGE_M",
    "MAX_MOUNT_M",
    "MAX_PLAN_OFFSET_M",
    "MAX_SPEED_MPS",
    "check_ego_track",
    "check_focal",
    "check_lidar_points",
    "check_mount",
    "check_pose_near_track",
    "check_sweep_sizes",
]

# 70 m/s (252 km/h): above any road vehicle in nuScenes (urban, < 20 m/s) or Waymo
# (highways, < 40 m/s), far below a glitch's speed (200 m in 50 ms: 4,000 m/s).
MAX_SPEED_MPS = 70.0
# World frames of these datasets are local (nuScenes maps span < 5 km; Waymo's frame is
# near the segment's start): a coordinate beyond 1,000 km is corrupt.
MAX_ABS_COORD_M = 1e6
# Pinhole focal lengths: real cameras have 100-10,000 px.
FOCAL_PX = (1.0, 1e5)
_SLACK_M = 2.0  # pose noise allowed on top of MAX_SPEED_MPS * dt
# A sensor sits on the vehicle: its mount is within a few metres of the rear axle.
MAX_MOUNT_M = 100.0
# Automotive LiDARs reach 75-300 m; a return beyond 1 km is corrupt.
MAX_LIDAR_RANGE_M = 1000.0
# A planned or logged future of a few seconds, in the ego frame.
MAX_PLAN_OFFSET_M = 1000.0
# A key frame's sweep with under this share of its scene's median point count is a file
# cut short (a whole number of points, so its size alone does not tell).
MIN_SWEEP_SHARE = 0.25


def check_ego_track(
    timestamps_us: np.ndarray,
    xyz: np.ndarray,
    tokens: list[str],
    where: str,
    max_speed_mps: float = MAX_SPEED_MPS,
) -> None:
    """Every ego position finite and local, and no step faster than ``max_speed_mps``
    (build-shards ``--max-speed-mps``, default MAX_SPEED_MPS).

    ``tokens``: the source token of each pose (for the message); ``where``: the table or
    file ("ego_pose.json", "vehicle_pose of segment X").
    """
    xyz = np.asarray(xyz, np.float64)
    bad = ~np.all(np.isfinite(xyz) & (np.abs(xyz) <= MAX_ABS_COORD_M), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise SourceError(
            f"{where}: pose {tokens[i]} (t={int(timestamps_us[i])} us) has translation "
            f"{xyz[i].tolist()}, beyond the limit of {MAX_ABS_COORD_M:g} m "
            "(nova_data.plausibility.MAX_ABS_COORD_M)"
        )
    if len(xyz) < 2:
        return
    step = np.linalg.norm(np.diff(xyz[:, :2], axis=0), axis=1)
    dt = np.diff(np.asarray(timestamps_us, np.int64)) / 1e6
    too_fast = step > max_speed_mps * np.maximum(dt, 0.0) + _SLACK_M
    if too_fast.any():
        i = int(np.argmax(too_fast))
        raise SourceError(
            f"{where}: the ego moves {step[i]:.1f} m in {dt[i] * 1e3:.0f} ms between pose "
            f"{tokens[i]} and pose {tokens[i + 1]} ({step[i] / max(dt[i], 1e-9):.0f} m/s), "
            f"faster than the limit of {max_speed_mps:g} m/s (build-shards "
            "--max-speed-mps): a pose glitch"
        )


def check_pose_near_track(
    timestamp_us: int,
    xyz: np.ndarray,
    track_t_us: np.ndarray,
    track_xyz: np.ndarray,
    token: str,
    where: str,
    max_speed_mps: float = MAX_SPEED_MPS,
) -> None:
    """A pose (a camera's ego pose) no farther from the ego track than the speed limit
    allows over the time to the track's nearest sample."""
    xyz = np.asarray(xyz, np.float64)
    if not np.all(np.isfinite(xyz)) or np.any(np.abs(xyz) > MAX_ABS_COORD_M):
        raise SourceError(f"{where}: pose {token} has translation {xyz.tolist()}, not finite")
    i = int(np.argmin(np.abs(track_t_us - timestamp_us)))
    dt = abs(int(track_t_us[i]) - int(timestamp_us)) / 1e6
    gap = float(np.linalg.norm(xyz[:2] - track_xyz[i, :2]))
    if gap > max_speed_mps * dt + _SLACK_M:
        raise SourceError(
            f"{where}: pose {token} (t={timestamp_us} us) is {gap:.1f} m from the ego track "
            f"{dt * 1e3:.0f} ms away, more than the limit of {max_speed_mps:g} m/s allows "
            "(build-shards --max-speed-mps): a pose glitch"
        )


def check_focal(intrinsics: np.ndarray, owner: str, size_wh: tuple[int, int] | None = None) -> None:
    """fx, fy within FOCAL_PX, the intrinsics finite and, with the image's ``size_wh``,
    the principal point within one image size of the image (cx in [-w, 2w], cy in
    [-h, 2h]: real cameras have it near the centre)."""
    K = np.asarray(intrinsics, np.float64)
    fx, fy = K[0, 0], K[1, 1]
    low, high = FOCAL_PX
    if not (np.all(np.isfinite(K)) and low <= fx <= high and low <= fy <= high):
        raise SourceError(
            f"{owner}: focal lengths fx={fx:g}, fy={fy:g} px outside [{low:g}, {high:g}] "
            "(nova_data.plausibility.FOCAL_PX) or intrinsics not finite"
        )
    if size_wh is not None:
        (w, h), (cx, cy) = size_wh, (K[0, 2], K[1, 2])
        if not (-w <= cx <= 2 * w and -h <= cy <= 2 * h):
            raise SourceError(
                f"{owner}: principal point ({cx:g}, {cy:g}) px is not near a {w}x{h} image"
            )


def check_mount(translation: np.ndarray, owner: str) -> None:
    """A sensor's mount (its translation from the ego origin) within MAX_MOUNT_M."""
    t = np.asarray(translation, np.float64)
    if not (np.all(np.isfinite(t)) and np.all(np.abs(t) <= MAX_MOUNT_M)):
        raise SourceError(
            f"{owner}: mounted at {t.tolist()} m from the ego origin, beyond the limit of "
            f"{MAX_MOUNT_M:g} m (nova_data.plausibility.MAX_MOUNT_M)"
        )


def check_lidar_points(points: np.ndarray, owner: str) -> None:
    """Every LiDAR return within MAX_LIDAR_RANGE_M on each axis (a return at 3e38 m would
    project nowhere and leave the frame without depth, unnoticed)."""
    xyz = np.asarray(points)[:, :3]
    if len(xyz) and float(np.abs(xyz).max()) > MAX_LIDAR_RANGE_M:
        far = int((np.abs(xyz) > MAX_LIDAR_RANGE_M).any(axis=1).sum())
        raise SourceError(
            f"{owner}: {far} of {len(xyz)} returns lie beyond {MAX_LIDAR_RANGE_M:g} m "
            "(nova_data.plausibility.MAX_LIDAR_RANGE_M): a corrupt sweep"
        )


def check_sweep_sizes(counts: list[int], files: list[str]) -> None:
    """No sweep of a scene with under MIN_SWEEP_SHARE of the scene's median point count:
    a file cut to a whole number of points reads without error but has lost most of them."""
    if len(counts) < 3:
        return
    median = float(np.median(counts))
    for n, name in zip(counts, files):
        if n < MIN_SWEEP_SHARE * median:
            raise SourceError(
                f"{name}: {n} points, against the scene's median of {median:.0f} per sweep "
                f"(under {MIN_SWEEP_SHARE:.0%}: a file cut short?)"
            )
