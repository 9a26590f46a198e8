"""One synthetic scene as nuScenes records and sensor files.

Timing follows nuScenes: LIDAR_TOP sweeps at 20 Hz with every 10th a key frame (2 Hz
samples; ``sample.timestamp`` = the key LiDAR time), CAM_FRONT at 12 Hz with its key frame
35 ms before the LiDAR's. Every sample_data has its own ego_pose (same token).
"""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path

import cv2
import numpy as np
import shapely

from nova_data.geometry import quaternion_from_yaw
from nova_data.town.config import TownConfig
from nova_data.town.export.tokens import Tokens
from nova_data.town.render.sensors import SensorRig
from nova_data.town.world.boxes import box_corners_3d
from nova_data.town.world.drive import DriveLog

__all__ = ["CAMERA_LEAD_S", "SceneWriter"]

CAMERA_LEAD_S = 0.035
KEY_EVERY = 10  # LiDAR sweeps per key frame
ANNOTATION_RANGE_M = 60.0
# Each face of a written box stands this far out from the object the LiDAR hits (m), so
# the box encloses its returns after float32 rounding, as real annotations do.
BOX_MARGIN_M = 0.05
JPEG_QUALITY = 92


def _q(yaw: float) -> list[float]:
    return [float(v) for v in quaternion_from_yaw(yaw)]


class SceneWriter:
    def __init__(
        self,
        root: Path,
        tables: dict[str, list],
        tok: Tokens,
        rig: SensorRig,
        config: TownConfig,
        index: int,
        start_us: int,
        name: str,
    ) -> None:
        """``name``: the scene's name (an official nuScenes one, nuscenes_export)."""
        self.root, self.tables, self.tok, self.rig = root, tables, tok, rig
        self.config, self.index, self.start_us = config, index, start_us
        self.name = name
        stamp = dt.datetime.fromtimestamp(start_us / 1e6, dt.timezone(dt.timedelta(hours=-4)))
        self.logfile = f"{config.spec.log_prefix}-{stamp:%Y-%m-%d-%H-%M-%S}-0400"

    def _ts(self, t: float) -> int:
        return self.start_us + round(t * 1e6)

    def write(self, log: DriveLog) -> tuple[float, float, float]:
        """Write the scene; returns the (first, last) scene time covered and the first
        key frame's time, s."""
        n_lidar = round(self.config.scene_duration_s * self.config.lidar_hz) + 1
        n_lidar = (n_lidar - 1) // KEY_EVERY * KEY_EVERY + 1
        dt_l = 1.0 / self.config.lidar_hz
        t_first = CAMERA_LEAD_S + 0.05
        lidar_t = [t_first + k * dt_l for k in range(n_lidar)]
        key_t = lidar_t[::KEY_EVERY]
        log_token = self._log_and_samples(key_t)
        sample_tokens = [self.tok("sample", self.index, k) for k in range(len(key_t))]
        cams = self._calibration(log_token)
        lidar_scans = self._lidar(log, lidar_t, key_t, sample_tokens, cams)
        visible = self._cameras(log, t_first, lidar_t[-1], key_t, sample_tokens, cams)
        self._annotations(log, key_t, sample_tokens, lidar_scans, visible)
        return t_first - CAMERA_LEAD_S, lidar_t[-1], key_t[0]

    def _log_and_samples(self, key_t: list[float]) -> str:
        """The log row, one sample per key frame time (s) and the scene row; returns the
        log token."""
        tok, T = self.tok, self.tables
        log_token = tok("log", self.index)
        date = self.logfile.split("-")[1:4]
        T["log"].append(
            {
                "token": log_token,
                "logfile": self.logfile,
                "vehicle": self.config.spec.log_prefix,
                "date_captured": "-".join(date),
                "location": self.config.location,
            }
        )
        sample_tokens = [tok("sample", self.index, k) for k in range(len(key_t))]
        for k, t in enumerate(key_t):
            T["sample"].append(
                {
                    "token": sample_tokens[k],
                    "timestamp": self._ts(t),
                    "scene_token": tok("scene", self.index),
                    "prev": sample_tokens[k - 1] if k else "",
                    "next": sample_tokens[k + 1] if k + 1 < len(key_t) else "",
                }
            )
        T["scene"].append(
            {
                "token": tok("scene", self.index),
                "name": self.name,
                "description": f"Synthetic town drive {self.index} (seed {self.rig.town.seed})",
                "log_token": log_token,
                "nbr_samples": len(key_t),
                "first_sample_token": sample_tokens[0],
                "last_sample_token": sample_tokens[-1],
            }
        )
        return log_token

    def _lidar(self, log: DriveLog, lidar_t, key_t, sample_tokens, cams) -> dict:
        """LIDAR_TOP's files and sample_data rows at ``lidar_t`` (s); returns the key
        frames' scans by key frame number."""
        lidar_scans = {}
        for k, t in enumerate(lidar_t):
            key = k % KEY_EVERY == 0
            fname = self._file("LIDAR_TOP", t, key, "pcd.bin")
            # Without sweep files a sweep keeps its rows (and so the 20 Hz pose track) but
            # is not rendered: the scan is a pure function of the pose and the boxes, so
            # the key frames come out the same either way.
            if key or self.config.lidar_sweep_files:
                scan = self.rig.lidar(log.world_from_ego(t), log.boxes(t))
                (self.root / fname).write_bytes(scan.points_lidar.astype("<f4").tobytes())
                if key:
                    lidar_scans[k // KEY_EVERY] = scan
            self._sample_data(
                "LIDAR_TOP", k, t, key, fname, sample_tokens, key_t, cams["LIDAR_TOP"], log, 0, 0
            )
        return lidar_scans

    def _cameras(self, log: DriveLog, t_first, t_last, key_t, sample_tokens, cams) -> dict:
        """Every camera's JPEGs and sample_data rows from ``t_first - CAMERA_LEAD_S`` to
        ``t_last`` (s); returns CAM_FRONT's instance image at each key frame."""
        cam_dt = 1.0 / self.config.camera_hz
        per_key = round(self.config.camera_hz / 2.0)
        n_cam = math.floor((t_last - t_first + CAMERA_LEAD_S + 1e-9) / cam_dt) + 1
        n_cam = (n_cam - 1) // per_key * per_key + 1
        visible: dict[int, np.ndarray] = {}
        w, h = self.config.image_size
        # Channel by channel (CAM_FRONT first), so each channel's rows chain in order.
        for channel in self.rig.cameras:
            for j in range(n_cam):
                t = t_first - CAMERA_LEAD_S + j * cam_dt
                actors = log.boxes(t)
                img = self.rig.camera(log.world_from_ego(t), actors, t, channel)
                key = j % per_key == 0
                fname = self._file(channel, t, key, "jpg")
                _ok, buf = cv2.imencode(
                    ".jpg", img.rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
                )
                (self.root / fname).write_bytes(buf.tobytes())
                self._sample_data(
                    channel, j, t, key, fname, sample_tokens, key_t, cams[channel], log, w, h
                )
                if key and channel == "CAM_FRONT":
                    visible[j // per_key] = img.instance
        return visible

    def _file(self, channel: str, t: float, key: bool, ext: str) -> str:
        folder = "samples" if key else "sweeps"
        name = f"{folder}/{channel}/{self.logfile}__{channel}__{self._ts(t)}.{ext}"
        (self.root / folder / channel).mkdir(parents=True, exist_ok=True)
        return name

    def _calibration(self, log_token: str) -> dict[str, str]:
        rig, out = self.rig, {}
        # CAM_FRONT and LIDAR_TOP first, in the order front-only exports have always had.
        sensors = [
            ("CAM_FRONT", rig.ego_from_camera, rig.K.tolist()),
            ("LIDAR_TOP", rig.ego_from_lidar, []),
        ]
        sensors += [
            (ch, pose, K.tolist()) for ch, (K, pose) in rig.cameras.items() if ch != "CAM_FRONT"
        ]
        for channel, pose, K in sensors:
            token = self.tok("calibrated_sensor", self.index, channel)
            self.tables["calibrated_sensor"].append(
                {
                    "token": token,
                    "sensor_token": self.tok("sensor", channel),
                    "translation": [float(v) for v in pose.translation],
                    "rotation": [float(v) for v in pose.quaternion],
                    "camera_intrinsic": K,
                }
            )
            out[channel] = token
        return out

    def _sample_data(
        self, channel, k, t, key, fname, sample_tokens, key_t, calib, log, w, h
    ) -> None:
        tok = self.tok
        token = tok("sample_data", self.index, channel, k)
        x, y, yaw = (float(v) for v in log.ego_state(t)[:3])
        self.tables["ego_pose"].append(
            {
                "token": token,
                "timestamp": self._ts(t),
                "translation": [x, y, 0.0],
                "rotation": _q(yaw),
            }
        )
        # A sweep belongs to the next sample in time (nuScenes' convention).
        s_idx = min(int(np.searchsorted(np.asarray(key_t), t - 0.04)), len(key_t) - 1)
        self.tables["sample_data"].append(
            {
                "token": token,
                "sample_token": sample_tokens[s_idx],
                "ego_pose_token": token,
                "calibrated_sensor_token": calib,
                "timestamp": self._ts(t),
                "fileformat": "jpg" if channel.startswith("CAM") else "pcd",
                "is_key_frame": bool(key),
                "height": h,
                "width": w,
                "filename": fname,
                "prev": tok("sample_data", self.index, channel, k - 1) if k else "",
                "next": "",
            }
        )
        if k:
            self.tables["sample_data"][-2]["next"] = token

    def _annotations(self, log, key_t, sample_tokens, lidar_scans, visible) -> None:
        """sample_annotation and instance rows. An instance is annotated at every key frame
        from the first to the last at which the LiDAR hits it (within range), so its chain
        is whole and boxes with no point between are kept with ``num_lidar_pts = 0``. The
        written box is the object grown by ``BOX_MARGIN_M`` on every face, as annotators
        draw them round their points; ``num_lidar_pts`` counts the key sweep's float32
        points inside it, as the devkit's ``points_in_box`` does."""
        tok, T = self.tok, self.tables
        hit = np.zeros((len(key_t), len(log.actor_ids)), bool)
        boxes = [log.boxes(t) for t in key_t]
        for k, t in enumerate(key_t):
            seen = lidar_scans[k].actor_index
            hit[k, np.unique(seen[seen >= 0])] = True
            ego = log.ego_state(t)
            for a_idx, box in enumerate(boxes[k]):
                hit[k, a_idx] &= math.dist(box.center[:2], ego[:2]) <= ANNOTATION_RANGE_M
        per_instance: dict[str, list[str]] = {}
        kinds = {}
        rows = []
        for a_idx in range(len(log.actor_ids)):
            frames = np.flatnonzero(hit[:, a_idx])
            if len(frames):
                rows += [(int(k), a_idx) for k in range(frames[0], frames[-1] + 1)]
        points_world: dict[int, np.ndarray] = {}
        for k, a_idx in sorted(rows):
            t = key_t[k]
            box = boxes[k][a_idx]
            length, w, h = (v + 2 * BOX_MARGIN_M for v in box.size_lwh)
            if k not in points_world:
                # The float32 points of the file, moved to the world in float64.
                world_from_lidar = log.world_from_ego(t) @ self.rig.ego_from_lidar
                pts = lidar_scans[k].points_lidar[:, :3].astype(np.float64)
                points_world[k] = world_from_lidar.apply(pts)
            n_points = _points_in_box(points_world[k], box.center, (length, w, h), box.yaw_rad)
            ann = tok("sample_annotation", self.index, box.actor_id, k)
            per_instance.setdefault(box.actor_id, []).append(ann)
            kinds[box.actor_id] = box.kind
            speed = math.hypot(*box.velocity)
            T["sample_annotation"].append(
                {
                    "token": ann,
                    "sample_token": sample_tokens[k],
                    "instance_token": tok("instance", self.index, box.actor_id),
                    "visibility_token": self._visibility(
                        log, t - CAMERA_LEAD_S, a_idx, visible.get(k), n_points
                    ),
                    "attribute_tokens": [tok("attribute", _attribute(box.kind, speed))],
                    "translation": list(box.center),
                    "size": [w, length, h],
                    "rotation": _q(box.yaw_rad),
                    "prev": "",
                    "next": "",
                    "num_lidar_pts": n_points,
                    "num_radar_pts": 0,
                }
            )
        by_token = {r["token"]: r for r in T["sample_annotation"]}
        for actor_id, anns in per_instance.items():
            for a, b in zip(anns[:-1], anns[1:]):
                by_token[a]["next"], by_token[b]["prev"] = b, a
            category = (
                "human.pedestrian.adult" if kinds[actor_id] == "pedestrian" else "vehicle.car"
            )
            T["instance"].append(
                {
                    "token": tok("instance", self.index, actor_id),
                    "category_token": tok("category", category),
                    "nbr_annotations": len(anns),
                    "first_annotation_token": anns[0],
                    "last_annotation_token": anns[-1],
                }
            )

    def _visibility(self, log, cam_t, a_idx, instance, n_points) -> str:
        """Visibility level: visible share of the box's silhouette in CAM_FRONT; boxes out
        of that camera's view fall back to their LiDAR point count (docs/synthetic-town.md)."""
        if instance is not None:
            box = log.boxes(cam_t)[a_idx]
            corners = box_corners_3d(box.center, box.size_lwh, box.yaw_rad)
            cam = (log.world_from_ego(cam_t) @ self.rig.ego_from_camera).inverse().apply(corners)
            if cam[:, 2].min() > 0.5:
                uv = (
                    cam[:, :2] / cam[:, 2:3] @ np.diag([self.rig.K[0, 0], self.rig.K[1, 1]])
                    + self.rig.K[:2, 2]
                )
                h, w = instance.shape
                hull = shapely.MultiPoint(uv).convex_hull.intersection(shapely.box(0, 0, w, h))
                if hull.area > 4.0:
                    share = float((instance == a_idx).sum()) / hull.area
                    return str(1 + sum(share >= f for f in (0.4, 0.6, 0.8)))
        return str(1 + sum(n_points >= n for n in (3, 10, 30)))


def _points_in_box(points_world: np.ndarray, center, size_lwh, yaw_rad: float) -> int:
    """How many of the (N, 3) world points (m, float64) lie inside the upright box (world
    centre, length / width / height, yaw), boundary included: the devkit's
    ``points_in_box`` on the key sweep's float32 points and the box ``get_sample_data``
    moves into the sensor frame (the same test in another rigid frame)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    d = points_world - np.asarray(center, np.float64)
    along = d[:, 0] * c + d[:, 1] * s
    across = -d[:, 0] * s + d[:, 1] * c
    half = np.asarray(size_lwh, np.float64) / 2
    inside = (np.abs(along) <= half[0]) & (np.abs(across) <= half[1]) & (np.abs(d[:, 2]) <= half[2])
    return int(inside.sum())


def _attribute(kind: str, speed: float) -> str:
    if kind == "pedestrian":
        return "pedestrian.moving" if speed > 0.2 else "pedestrian.standing"
    if kind == "parked_car":
        return "vehicle.parked"
    return "vehicle.moving" if speed > 0.5 else "vehicle.stopped"
