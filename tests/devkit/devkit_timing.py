"""Time the devkit's get_map_mask and map_pointcloud_to_image on a dataset (devkit venv).

``python devkit_timing.py DATAROOT VERSION LOCATION REPEATS`` prints JSON medians in ms.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.nuscenes import NuScenes
from pyquaternion import Quaternion

LAYERS = ["drivable_area", "lane", "ped_crossing", "walkway", "stop_line", "carpark_area"]


def main(dataroot: str, version: str, location: str, repeats: str) -> None:
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    nmap = NuScenesMap(dataroot=dataroot, map_name=location)
    mask_ms, proj_ms = [], []
    samples = nusc.sample[: int(repeats)]
    for sample in samples:
        lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        pose = nusc.get("ego_pose", lidar["ego_pose_token"])
        yaw = np.degrees(Quaternion(pose["rotation"]).yaw_pitch_roll[0])
        t = time.perf_counter()
        nmap.get_map_mask(
            (pose["translation"][0], pose["translation"][1], 50, 50), yaw, LAYERS, (256, 256)
        )
        mask_ms.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        nusc.explorer.map_pointcloud_to_image(
            sample["data"]["LIDAR_TOP"], sample["data"]["CAM_FRONT"]
        )
        proj_ms.append((time.perf_counter() - t) * 1e3)
    lanes = len(nmap.lane) + len(nmap.lane_connector) + len(nmap.walkway)
    print(
        json.dumps(
            {
                "get_map_mask_ms": statistics.median(mask_ms),
                "map_pointcloud_to_image_ms": statistics.median(proj_ms),
                "lanes_connectors_walkways": lanes,
                "samples": len(samples),
            }
        )
    )


if __name__ == "__main__":
    main(*sys.argv[1:5])
