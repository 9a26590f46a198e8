"""Load a nuScenes export with the official nuscenes-devkit and report what it sees (JSON).

Runs in the devkit's own virtual environment (numpy < 2), not in nova-data's:
``python check_nuscenes.py DATAROOT VERSION LOCATION`` prints one JSON object on stdout.
Every figure is the devkit's own: its table loader, points_in_box, map API (get_next_roads,
connectivity), CAN bus API and split lists; tests/town/test_town_devkit.py asserts on them.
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
from nuscenes.utils.splits import create_splits_scenes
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
    report.update(box_point_counts(nusc))
    report.update(can_against_ego_pose(nusc, can))
    report.update(instance_chains(nusc))
    report.update(next_roads(nmap))
    report["can_messages"] = {
        scene["name"]: {m: _count(can.get_messages(scene["name"], m)) for m in can.all_messages}
        for scene in nusc.scene
    }
    report["can_meta_keys"] = sorted(
        {k for m in can.get_messages(nusc.scene[0]["name"], "meta").values() for k in m}
    )
    report["official_splits"] = create_splits_scenes()
    report["load_gt_samples"] = detection_gt(nusc, report["official_splits"])
    report.update(map_api_walk(nmap, pose["translation"][:2]))
    report["can_pose_and_route"] = [
        [len(a) for a in can.get_pose_and_route(scene["name"])] for scene in nusc.scene
    ]
    report["cameras"] = cameras(nusc)
    report["camera_frames"] = camera_frames(nusc)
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


def _count(messages) -> int:
    return len(messages)


def box_point_counts(nusc) -> dict:
    """Every annotation's num_lidar_pts against the devkit's points_in_box count on its key
    LIDAR_TOP sweep (the box from get_sample_data, in the sensor frame)."""
    diffs, empty, n = [], 0, 0
    for sample in nusc.sample:
        lidar_token = sample["data"]["LIDAR_TOP"]
        _, boxes, _ = nusc.get_sample_data(lidar_token)
        pc = LidarPointCloud.from_file(nusc.get_sample_data_path(lidar_token))
        for box in boxes:
            inside = int(points_in_box(box, pc.points[:3]).sum())
            claimed = nusc.get("sample_annotation", box.token)["num_lidar_pts"]
            diffs.append(abs(inside - claimed))
            empty += claimed == 0
            n += 1
    return {"boxes": n, "box_count_max_diff": max(diffs, default=0), "boxes_without_points": empty}


def can_against_ego_pose(nusc, can) -> dict:
    """At every key frame: distance from the LIDAR_TOP ego_pose to the CAN pose nearest in
    utime, and the time between them."""
    worst_m, worst_us = 0.0, 0
    for scene in nusc.scene:
        poses = can.get_messages(scene["name"], "pose")
        utimes = np.array([m["utime"] for m in poses])
        token = scene["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            sd = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
            ego = nusc.get("ego_pose", sd["ego_pose_token"])
            i = int(np.argmin(np.abs(utimes - ego["timestamp"])))
            dist = float(np.linalg.norm(np.array(poses[i]["pos"][:2]) - ego["translation"][:2]))
            worst_m = max(worst_m, dist)
            worst_us = max(worst_us, abs(int(utimes[i]) - ego["timestamp"]))
            token = sample["next"]
    return {"can_pose_max_m": worst_m, "can_pose_max_dt_us": worst_us}


def instance_chains(nusc) -> dict:
    """Instances whose prev / next chain does not run from first to last annotation over
    nbr_annotations consecutive samples."""
    broken = []
    for inst in nusc.instance:
        token, seen, samples = inst["first_annotation_token"], 0, []
        last = ""
        while token:
            ann = nusc.get("sample_annotation", token)
            samples.append(ann["sample_token"])
            seen, last, token = seen + 1, token, ann["next"]
        consecutive = all(
            nusc.get("sample", a)["next"] == b for a, b in zip(samples[:-1], samples[1:])
        )
        whole = seen == inst["nbr_annotations"] and last == inst["last_annotation_token"]
        if not (whole and consecutive):
            broken.append(inst["token"])
    return {"instances": len(nusc.instance), "broken_instance_chains": len(broken)}


def next_roads(nmap) -> dict:
    """For every lane, from a point inside it: does get_next_roads name what the lane flows
    into? A successor lane by itself, a lane connector (not a road layer) by the road
    segment its middle lies in (the intersection)."""
    missing, lanes = [], 0
    for lane in nmap.lane:
        lanes += 1
        x, y = _inside_point(nmap, "lane", lane["token"])
        found = nmap.get_next_roads(x, y)
        for succ in nmap.connectivity.get(lane["token"], {}).get("outgoing", []):
            if any(r["token"] == succ for r in nmap.lane):
                ok = succ in found["lane"]
            else:
                px, py = _inside_point(nmap, "lane_connector", succ)
                ok = nmap.layers_on_point(px, py)["road_segment"] in found["road_segment"]
            if not ok:
                missing.append(lane["token"])
    return {"lanes": lanes, "lanes_without_next_road": len(set(missing))}


def detection_gt(nusc, splits: dict) -> dict:
    """Samples the detection benchmark's own ground-truth loader selects per mini split
    (only splits that hold an exported scene: the loader asserts on an empty one)."""
    from nuscenes.eval.common.loaders import load_gt
    from nuscenes.eval.detection.data_classes import DetectionBox

    names = {s["name"] for s in nusc.scene}
    out = {}
    for split in ("mini_train", "mini_val"):
        if names & set(splits[split]):
            gt = load_gt(nusc, split, DetectionBox, verbose=False)
            out[split] = len(gt.sample_tokens)
    return out


def map_api_walk(nmap, xy) -> dict:
    """The lane-graph API from the ego's first position: the closest lane, its arcline
    path, and outgoing / incoming lanes that agree with each other."""
    lane = nmap.get_closest_lane(float(xy[0]), float(xy[1]), radius=5)
    outgoing = nmap.get_outgoing_lane_ids(lane) if lane else []
    back = all(lane in nmap.get_incoming_lane_ids(o) for o in outgoing)
    near = nmap.get_records_in_radius(float(xy[0]), float(xy[1]), 30, ["lane", "road_segment"])
    return {
        "closest_lane": lane,
        "closest_lane_arclines": len(nmap.get_arcline_path(lane)) if lane else 0,
        "closest_lane_outgoing": len(outgoing),
        "outgoing_incoming_agree": bool(back),
        "records_in_radius": {k: len(v) for k, v in near.items()},
    }


def _inside_point(nmap, layer: str, token: str) -> tuple[float, float]:
    """A point inside the element: the middle of its discretised centre line."""
    poses = nmap.discretize_lanes([token], 0.5)[token]
    x, y, _ = poses[len(poses) // 2]
    return float(x), float(y)


def cameras(nusc) -> dict:
    """Per camera channel of the first sample: its image size, the boxes get_sample_data
    gives, and how many LiDAR points map_pointcloud_to_image puts in its image."""
    out = {}
    sample = nusc.sample[0]
    for channel, token in sample["data"].items():
        sd = nusc.get("sample_data", token)
        if not channel.startswith("CAM"):
            continue
        _, boxes, K = nusc.get_sample_data(token)
        points, _, _ = nusc.explorer.map_pointcloud_to_image(sample["data"]["LIDAR_TOP"], token)
        out[channel] = {
            "size": [sd["width"], sd["height"]],
            "boxes": len(boxes),
            "projected_points": int(points.shape[1]),
            "fx": float(np.array(K)[0, 0]),
        }
    return out


def camera_frames(nusc) -> dict:
    """Per camera channel, per sample (by its timestamp): the key camera sample_data's timestamp,
    the intrinsics get_sample_data gives and its calibrated_sensor's translation and
    rotation (camera -> ego, [w, x, y, z])."""
    out: dict = {}
    for sample in nusc.sample:
        for channel, token in sample["data"].items():
            if not channel.startswith("CAM"):
                continue
            sd = nusc.get("sample_data", token)
            _, _, K = nusc.get_sample_data(token)
            cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
            out.setdefault(channel, {})[str(sample["timestamp"])] = {
                "timestamp": sd["timestamp"],
                "K": np.array(K).tolist(),
                "size": [sd["width"], sd["height"]],
                "translation": list(cs["translation"]),
                "rotation": list(cs["rotation"]),
            }
    return out


if __name__ == "__main__":
    print(json.dumps(main(*sys.argv[1:4])))
