"""Load a nuScenes export with the official nuscenes-devkit and report what it sees (JSON).

Runs in the devkit's own virtual environment (numpy < 2), not in nova-data's:
``python check_nuscenes.py DATAROOT VERSION LOCATION`` prints one JSON object on stdout.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.map_expansion.map_api import NuScenesMap
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.data_classes import LidarPointCloud
from nuscenes.utils.geometry_utils import BoxVisibility, points_in_box, view_points
from pyquaternion import Quaternion


def lidar_points_in_camera(nusc, lidar_token, cam_token, points):
    """The devkit's own chain (as map_pointcloud_to_image): lidar -> ego -> global -> ego -> cam."""
    pc = LidarPointCloud(np.vstack([points, np.zeros((1, points.shape[1]))]))
    lidar = nusc.get("sample_data", lidar_token)
    cam = nusc.get("sample_data", cam_token)
    cs = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
    pc.rotate(Quaternion(cs["rotation"]).rotation_matrix)
    pc.translate(np.array(cs["translation"]))
    pose = nusc.get("ego_pose", lidar["ego_pose_token"])
    pc.rotate(Quaternion(pose["rotation"]).rotation_matrix)
    pc.translate(np.array(pose["translation"]))
    pose = nusc.get("ego_pose", cam["ego_pose_token"])
    pc.translate(-np.array(pose["translation"]))
    pc.rotate(Quaternion(pose["rotation"]).rotation_matrix.T)
    cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    pc.translate(-np.array(cs["translation"]))
    pc.rotate(Quaternion(cs["rotation"]).rotation_matrix.T)
    uv = view_points(pc.points[:3], np.array(cs["camera_intrinsic"]), normalize=True)
    return uv[:2], pc.points[2]


def main(dataroot: str, version: str, location: str) -> dict:
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    nmap = NuScenesMap(dataroot=dataroot, map_name=location)
    can = NuScenesCanBus(dataroot=dataroot)
    scene = nusc.scene[0]
    report = {
        "scenes": len(nusc.scene),
        "samples": len(nusc.sample),
        "sample_data": len(nusc.sample_data),
        "annotations": len(nusc.sample_annotation),
    }
    for message in ("pose", "vehicle_monitor", "steeranglefeedback"):
        report[f"can_{message}"] = len(can.get_messages(scene["name"], message))
    sample = nusc.get("sample", scene["first_sample_token"])
    lidar_token, cam_token = sample["data"]["LIDAR_TOP"], sample["data"]["CAM_FRONT"]
    pose = nusc.get("ego_pose", nusc.get("sample_data", lidar_token)["ego_pose_token"])
    yaw = Quaternion(pose["rotation"]).yaw_pitch_roll[0]
    layers = ["drivable_area", "lane", "ped_crossing", "walkway", "stop_line", "carpark_area"]
    mask = nmap.get_map_mask(
        (pose["translation"][0], pose["translation"][1], 50, 50),
        np.degrees(yaw),
        layers,
        (256, 256),
    )
    report["mask_shape"] = list(mask.shape)
    report["mask_fraction"] = {name: float(m.mean()) for name, m in zip(layers, mask)}
    report["ego_on_drivable"] = int(mask[0, 128, 128])
    report["ego_on_lane"] = int(
        mask[1, 128, 128] or nmap.layers_on_point(*pose["translation"][:2])["lane"] != ""
    )
    points, _depths, _ = nusc.explorer.map_pointcloud_to_image(lidar_token, cam_token)
    report["projected_points"] = int(points.shape[1])
    # Over all key frames: the annotated box fully inside CAM_FRONT with the most LiDAR points.
    best = None
    for sample in nusc.sample:
        lidar_token, cam_token = sample["data"]["LIDAR_TOP"], sample["data"]["CAM_FRONT"]
        _, cam_boxes, K = nusc.get_sample_data(cam_token, box_vis_level=BoxVisibility.ALL)
        _, lidar_boxes, _ = nusc.get_sample_data(lidar_token)
        lidar_by_token = {b.token: b for b in lidar_boxes}
        pc = LidarPointCloud.from_file(nusc.get_sample_data_path(lidar_token))
        for box in cam_boxes:
            inside = points_in_box(lidar_by_token[box.token], pc.points[:3])
            if best is None or inside.sum() > best[1].sum():
                best = (box, inside, pc, lidar_token, cam_token, K)
    report["box_points"] = 0
    if best is not None and best[1].sum() > 0:
        box, inside, pc, lidar_token, cam_token, K = best
        uv, _ = lidar_points_in_camera(nusc, lidar_token, cam_token, pc.points[:3, inside])
        corners = view_points(box.corners(), np.array(K), normalize=True)[:2]
        lo, hi = corners.min(axis=1) - 3, corners.max(axis=1) + 3
        ok = np.all((uv >= lo[:, None]) & (uv <= hi[:, None]), axis=0)
        report["box_points"] = int(inside.sum())
        report["box_points_in_box_image"] = float(ok.mean())
        report["box_category"] = nusc.get("sample_annotation", box.token)["category_name"]
    return report


if __name__ == "__main__":
    print(json.dumps(main(*sys.argv[1:4])))
