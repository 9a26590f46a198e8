"""Ray-cast LiDAR against the ground plane and upright boxes (vectorised slab test).

Gives nuScenes-like 32-beam sweeps (points in the LiDAR frame, 5 float32 per point) and
Waymo-like 64-beam range images. One pose per sweep: the sweep is not smeared by ego
motion during the 50-100 ms rotation (docs/synthetic-town.md lists what is not modelled).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.town.render.texture import GroundTexture

__all__ = ["BoxSet", "RayHits", "cast_rays", "nuscenes_beam_directions"]

GROUND = -1
MISS = -2


@dataclass(frozen=True)
class BoxSet:
    """B upright boxes: centers (B, 3) m, half sizes (B, 3) m, yaws (B,) rad,
    intensity (B,) 0-255, ids (B,) int (annotation ids; -1 for unannotated boxes)."""

    centers: NDArray[np.float64]
    half_sizes: NDArray[np.float64]
    yaws: NDArray[np.float64]
    intensity: NDArray[np.float64]
    ids: NDArray[np.int64]


@dataclass(frozen=True)
class RayHits:
    """range_m (R,) float64 (inf = no return), box (R,) int (row in the BoxSet, GROUND, MISS),
    points_world (R, 3), intensity (R,) float64."""

    range_m: NDArray[np.float64]
    box: NDArray[np.int64]
    points_world: NDArray[np.float64]
    intensity: NDArray[np.float64]


def nuscenes_beam_directions(n_azimuth: int = 1085) -> tuple[NDArray, NDArray]:
    """Unit directions (32 * n_azimuth, 3) in a sensor frame (x right... any: z up) and ring.

    HDL-32E layout: elevations -30.67 to +10.67 deg in 1.33 deg steps; ring 0 = lowest.
    Rays are ordered azimuth-major (as the sensor fires), azimuth from 0 rad increasing.
    """
    elev = np.deg2rad(-30.67 + 1.3333 * np.arange(32))
    az = np.arange(n_azimuth) * (2 * np.pi / n_azimuth)
    az_g, el_g = np.meshgrid(az, elev, indexing="ij")
    dirs = np.stack([np.cos(el_g) * np.cos(az_g), np.cos(el_g) * np.sin(az_g), np.sin(el_g)], -1)
    rings = np.broadcast_to(np.arange(32), az_g.shape)
    return dirs.reshape(-1, 3), rings.reshape(-1).astype(np.float64)


class _AzimuthIndex:
    """The rays sorted by azimuth, so the rays of a sector are two binary searches away.

    A box's footprint lies inside the circle of radius ``reach`` round its centre, so a
    ray that hits it has an azimuth within asin(reach / dist) of the centre's; the sector
    searched is 1e-3 rad wider than that, so a ray at its edge, which rounding may put on
    either side, cannot hit the box and the hits do not depend on it. The order of the
    returned rows does not matter either: each ray's test is independent of the others.
    """

    def __init__(self, azimuth_rad: NDArray[np.float64]) -> None:
        self.order = np.argsort(azimuth_rad, kind="stable")
        self.sorted = azimuth_rad[self.order]

    def within(self, centre_rad: float, half_rad: float) -> NDArray[np.int64]:
        """Rows of the rays with azimuth in [centre - half, centre + half] (wrapped), for
        ``centre_rad`` in [-pi, pi] and ``half_rad`` below pi."""
        lo, hi = centre_rad - half_rad, centre_rad + half_rad
        ranges = [(lo, hi)]
        if lo < -np.pi:
            ranges = [(-np.pi, hi), (lo + 2 * np.pi, np.pi)]
        elif hi > np.pi:
            ranges = [(lo, np.pi), (-np.pi, hi - 2 * np.pi)]
        parts = [
            self.order[
                np.searchsorted(self.sorted, a, "left") : np.searchsorted(self.sorted, b, "right")
            ]
            for a, b in ranges
        ]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


def cast_rays(
    origin_world: NDArray[np.float64],
    dirs_world: NDArray[np.float64],
    boxes: BoxSet,
    texture: GroundTexture,
    max_range_m: float,
) -> RayHits:
    """First hit of each unit ray from ``origin_world`` (3,) along ``dirs_world`` (R, 3)."""
    o = np.asarray(origin_world, dtype=np.float64)
    d = np.asarray(dirs_world, dtype=np.float64)
    best = np.full(len(d), np.inf)
    which = np.full(len(d), MISS, np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < -1e-9, -o[2] / d[:, 2], np.inf)
    best = np.minimum(best, t_ground)
    which[np.isfinite(t_ground)] = GROUND
    reach = np.linalg.norm(boxes.half_sizes[:, :2], axis=1)
    dist = np.linalg.norm(boxes.centers[:, :2] - o[:2], axis=1)
    sector = _AzimuthIndex(np.arctan2(d[:, 1], d[:, 0]))
    for b in np.flatnonzero(dist - reach < max_range_m):
        # Only rays within the box's azimuth sector can hit it (cheap cull, exact test after).
        if dist[b] > reach[b] + 0.1:
            centre_az = np.arctan2(*(boxes.centers[b, 1::-1] - o[1::-1]))
            half = np.arcsin(min(1.0, reach[b] / dist[b])) + 1e-3
            idx = sector.within(float(centre_az), float(half))
        else:
            idx = np.arange(len(d))
        if not len(idx):
            continue
        c, s = np.cos(boxes.yaws[b]), np.sin(boxes.yaws[b])
        rel = o - boxes.centers[b]
        ob = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2]])
        ds = d[idx]
        db = np.stack([c * ds[:, 0] + s * ds[:, 1], -s * ds[:, 0] + c * ds[:, 1], ds[:, 2]], 1)
        h = boxes.half_sizes[b]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h - ob) / db
            t2 = (h - ob) / db
        lo = np.nanmax(np.minimum(t1, t2), axis=1)
        hi = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (hi >= lo) & (lo > 0) & (lo < best[idx])
        best[idx[hit]] = lo[hit]
        which[idx[hit]] = b
    best[best > max_range_m] = np.inf
    which[~np.isfinite(best)] = MISS
    pts = o + np.where(np.isfinite(best), best, 0.0)[:, None] * d
    inten = np.zeros(len(d))
    ground = which == GROUND
    if ground.any():
        col, row = texture.pixel_coords(pts[ground, 0], pts[ground, 1])
        ci = np.clip(np.round(col).astype(int), 0, texture.intensity.shape[1] - 1)
        ri = np.clip(np.round(row).astype(int), 0, texture.intensity.shape[0] - 1)
        inten[ground] = texture.intensity[ri, ci]
    on_box = which >= 0
    inten[on_box] = boxes.intensity[which[on_box]]
    return RayHits(best, which, pts, inten)
