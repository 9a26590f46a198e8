"""Reference features from the official nuscenes-devkit, for nova-data's tests to compare.

Runs in the devkit's own venv: ``python devkit_features.py DATAROOT VERSION LOCATION OUT``
writes OUT/sample_<k>.npz for the first key frames: ``mask`` = get_map_mask over a 50 m
patch at the LiDAR ego pose (256 x 256, the layers in ``layers``), ``pose`` = (x, y, yaw),
``uv`` = map_pointcloud_to_image pixel positions (2, N) of LIDAR_TOP in CAM_FRONT.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.nuscenes import NuScenes
from pyquaternion import Quaternion

LAYERS = ["drivable_area", "lane", "ped_crossing", "walkway", "stop_line", "carpark_area"]


def main(dataroot: str, version: str, location: str, out: str, count: int = 3) -> None:
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    nmap = NuScenesMap(dataroot=dataroot, map_name=location)
    Path(out).mkdir(parents=True, exist_ok=True)
    for k, sample in enumerate(nusc.sample[:count]):
        lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        pose = nusc.get("ego_pose", lidar["ego_pose_token"])
        yaw = Quaternion(pose["rotation"]).yaw_pitch_roll[0]
        x, y = pose["translation"][:2]
        mask = nmap.get_map_mask((x, y, 50.0, 50.0), np.degrees(yaw), LAYERS, (256, 256))
        points, _, _ = nusc.explorer.map_pointcloud_to_image(
            sample["data"]["LIDAR_TOP"], sample["data"]["CAM_FRONT"]
        )
        np.savez(
            Path(out) / f"sample_{k}.npz",
            mask=mask.astype(np.uint8),
            pose=np.array([x, y, yaw]),
            uv=points[:2].astype(np.float64),
            sample_token=sample["token"],
            layers=np.array(LAYERS),
        )


if __name__ == "__main__":
    main(*sys.argv[1:5])
