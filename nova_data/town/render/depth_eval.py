"""Depth completion measured against the town: held-out LiDAR points and exact depth.

One function serves the test (bounds) and the benchmark (figures): render a town frame,
hold out a random 15 % of the LiDAR returns and every 4th ring, complete the depth from
the rest, and compare with the held-out returns and with the renderer's exact depth.
"""

from __future__ import annotations

import numpy as np

from nova_data.features.depth import (
    DepthConfig,
    complete_depth,
    depth_tokens,
    lidar_in_camera,
    project_sparse,
)
from nova_data.town.config import TownConfig
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.world.drive import record_drive
from nova_data.town.world.town import Town, World

__all__ = ["completion_quality"]


def completion_quality(
    seed: int = 1, size: tuple[int, int] = (1280, 720), vehicles: int = 20
) -> dict[str, float]:
    """Metrics of ``complete_depth`` on one town frame (errors in metres / percent)."""
    cfg = TownConfig(image_size=size, vehicles=vehicles)
    town = Town.generate(cfg, seed)
    rig = SensorRig(town, paint_ground(town.layout, town.network), cfg)
    log = record_drive(World(town, scene_seed=0), 3.0)
    pose, actors = log.world_from_ego(2.0), log.boxes(2.0)
    exact, scan = rig.camera(pose, actors, 2.0).depth_m, rig.lidar(pose, actors).points_lidar
    held = (np.random.default_rng(0).random(len(scan)) < 0.15) | (scan[:, 4] % 4 == 0)

    def sparse_of(pts):
        pc = lidar_in_camera(pts, rig.ego_from_lidar, pose, pose, rig.ego_from_camera)
        return project_sparse(pc, rig.K, size[0], size[1])[0]

    dense, valid = complete_depth(
        sparse_of(scan[~held]), DepthConfig(width=size[0], height=size[1])
    )
    truth = sparse_of(scan[held])
    m = (truth > 0) & valid
    err = np.abs(dense[m] - truth[m])
    on = valid & (exact > 0)
    rel_exact = np.abs(dense[on] - exact[on]) / exact[on]
    _, coverage = depth_tokens(dense, valid, 16)
    return {
        "held-out points scored": int(m.sum()),
        "held-out points in coverage %": float(100 * m.sum() / max((truth > 0).sum(), 1)),
        "MAE m": float(err.mean()),
        "RMSE m": float(np.sqrt((err**2).mean())),
        "median abs error m": float(np.median(err)),
        "within 5 % (%)": float(100 * np.mean(err / truth[m] < 0.05)),
        "vs exact depth: median rel error %": float(100 * np.median(rel_exact)),
        "vs exact depth: within 5 % (%)": float(100 * np.mean(rel_exact < 0.05)),
        "covered but sky %": float(100 * (valid & (exact == 0)).mean()),
        "mean patch coverage %": float(100 * coverage.mean()),
    }
