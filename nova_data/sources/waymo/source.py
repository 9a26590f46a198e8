"""Waymo source: one segment (v2 Parquet or v1 TFRecord) at a time as a :class:`Scene`.

Per frame (10 Hz, every frame is a key frame): one camera, FRONT unless asked (JPEG bytes,
pose at its own timestamp, Waymo intrinsics / distortion converted to OpenCV), the TOP range image
turned into vehicle-frame points with its per-pixel poses (:mod:`.range_image`), the
lidar boxes as world-frame agents. The JPEG and the points are deferred: read when the
frame is converted (:mod:`.payloads`), so memory is one frame's, not the segment's.
Maps come from the segment's v1 TFRecord. Waymo has no CAN bus: steering and speed come
from the poses (Jaguar I-PACE wheelbase 2.99 m).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import pyarrow as pa

from nova_data.errors import ConfigError, SourceError
from nova_data.geometry import SE3
from nova_data.log_objects import (
    AgentBox,
    CameraFrame,
    Deferred,
    EgoPose,
    Frame,
    LidarSweep,
    PoseTrack,
    Scene,
)
from nova_data.plausibility import MAX_SPEED_MPS, check_ego_track
from nova_data.sources.protocol import folder_split, select_scenes
from nova_data.sources.waymo.columns import BOX, CAL, CAM, CAMERA_NAMES, INTRINSICS, LCAL, TOP
from nova_data.sources.waymo.components import (
    Segment,
    as_matrix,
    component_columns,
    discover,
    read_columns,
)
from nova_data.sources.waymo.map_features import read_map
from nova_data.sources.waymo.payloads import open_payloads
from nova_data.sources.waymo.range_image import range_image_to_points, top_points

__all__ = [
    "WAYMO_EGO_DIMENSIONS_M",
    "WAYMO_FROM_OPENCV",
    "WAYMO_WHEELBASE_M",
    "WaymoSource",
    "opencv_intrinsics",
    "range_image_to_points",
]

WAYMO_WHEELBASE_M = 2.99  # Jaguar I-PACE
# Jaguar I-PACE: length and width without mirrors (the manufacturer's figures); the rear
# overhang is half of length minus wheelbase (not published, within ~0.1 m).
WAYMO_EGO_DIMENSIONS_M = (4.682, 2.011, 0.846)
CATEGORY = {
    1: "vehicle.car",
    2: "human.pedestrian.adult",
    3: "static_object.sign",
    4: "vehicle.bicycle",
}
# OpenCV camera axes in Waymo's camera frame (x forward, y left, z up).
WAYMO_FROM_OPENCV = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0, 0, 0, 1.0]]
)
F64 = pa.float64()


def opencv_intrinsics(f_u: float, f_v: float, c_u: float, c_v: float) -> np.ndarray:
    """(3, 3) OpenCV K (pixel-centre origin) of Waymo's intrinsics (corner origin, px)."""
    return np.array([[f_u, 0.0, c_u - 0.5], [0.0, f_v, c_v - 0.5], [0.0, 0.0, 1.0]])


class WaymoSource:
    """Segments under a Waymo v2 root. ``allow_empty_map``: build without a TFRecord map."""

    def __init__(
        self,
        root: Path,
        *,
        allow_empty_map: bool = False,
        dataset: str = "waymo",
        camera: str = "FRONT",
        max_speed_mps: float = MAX_SPEED_MPS,
    ) -> None:
        """``camera``: the camera records use (FRONT, FRONT_LEFT, FRONT_RIGHT, SIDE_LEFT,
        SIDE_RIGHT); ``max_speed_mps``: the fastest ego step between frames that is not a
        pose glitch (:mod:`nova_data.plausibility`)."""
        self.max_speed_mps = max_speed_mps
        by_name = {v: k for k, v in CAMERA_NAMES.items()}
        if camera not in by_name:
            raise ConfigError(f"camera: {camera!r} is not a Waymo camera ({sorted(by_name)})")
        self.camera, self.camera_name = camera, by_name[camera]
        self.root = Path(root)
        self.segments = discover(self.root)
        if not self.segments:
            raise SourceError(
                f"{self.root}: no Waymo v2 components (<split>/<component>/<segment>.parquet) "
                "and no v1 segment TFRecords (segment-<name>*.tfrecord)"
            )
        self.allow_empty_map = allow_empty_map
        self.dataset = dataset

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        return select_scenes(self.segments, select, self.root, "segment")

    def log_of(self, name: str) -> dict:
        return {"logfile": name, "split": self.segments[name].split}

    def source_files(self, name: str) -> list[Path]:
        """The segment's files: its v2 components and its TFRecord (map, or v1 frames)."""
        seg = self.segments[name]
        files = [seg.components[c] for c in sorted(seg.components)]
        return files + ([seg.tfrecord] if seg.tfrecord is not None else [])

    def official_split(self, name: str) -> tuple[str, str] | None:
        """The segment's split folder (training, validation, testing) as its split."""
        return folder_split(self.segments[name].split)

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        if sweeps:
            raise SourceError("sweeps: accumulating range images is not supported for Waymo")
        seg: Segment = self.segments[name]
        try:
            return self._load(seg, with_map)
        finally:
            seg.release()

    def _load(self, seg: Segment, with_map: bool) -> Scene:
        name = seg.name
        vmap = self._map(seg) if with_map else None
        frame_pose = self._frame_poses(seg)
        # Small columns now; each frame's JPEG and TOP scan when its record is built.
        images = self._camera_images(seg)
        top_rows = _rows_of(seg, "lidar", "key.laser_name", TOP)
        pose_rows = _rows_of(seg, "lidar_pose", "key.laser_name", TOP, required=False)
        payloads = open_payloads(
            seg,
            self.camera_name,
            image_rows={t: row for t, (row, _) in images.items()},
            lidar_rows=top_rows,
            pose_rows=pose_rows,
        )
        camera = self._camera_calibration(seg)
        top = self._top_calibration(seg)
        boxes = self._boxes(seg, frame_pose)
        frames = []
        for index, t in enumerate(sorted(frame_pose)):
            if t not in images or t not in top_rows:
                raise SourceError(
                    f"segment {name}: frame {t} lacks a {self.camera} image or a TOP range image"
                )
            ego = EgoPose(int(t), SE3.from_matrix(frame_pose[t], name=f"vehicle_pose {t}"))
            jpeg = Deferred(partial(payloads.camera_jpeg, t), f"{seg.file('camera_image')} {t}")
            cam = replace(
                camera,
                timestamp_us=images[t][1].timestamp_us,
                ego_pose=images[t][1],
                token=f"{name} {self.camera} {t}",
                image_jpeg=jpeg,
            )
            points = Deferred(
                partial(top_points, payloads, seg, t, top, frame_pose[t]),
                f"{seg.file('lidar')} segment {name} frame {t} TOP",
            )
            lidar_sweep = LidarSweep(
                "TOP", int(t), points, SE3.identity(), ego, source_path=seg.file("lidar")
            )
            frames.append(
                Frame(index, int(t), f"{name}/{t}", ego, cam, lidar_sweep, boxes.get(t, ()))
            )
        times = np.array(sorted(frame_pose), np.int64)
        xyz = np.array([frame_pose[t][:3, 3] for t in times])
        poses_file = f"{seg.file('vehicle_pose')} (segment {name})"
        frames_named = [f"frame {int(t)}" for t in times]
        check_ego_track(times, xyz, frames_named, poses_file, self.max_speed_mps)
        yaw = np.array([math.atan2(frame_pose[t][1, 0], frame_pose[t][0, 0]) for t in times])
        return Scene(
            self.dataset,
            name,
            name,
            "waymo",
            tuple(frames),
            PoseTrack(times, xyz, yaw),
            vmap,
            WAYMO_WHEELBASE_M,
            WAYMO_EGO_DIMENSIONS_M,
            self.root,
        )

    def _map(self, seg: Segment):
        """The segment's map from its v1 TFRecord (None: allowed to be empty, or none)."""
        vmap = read_map(seg.tfrecord, seg.name) if seg.tfrecord is not None else None
        if vmap is None and not self.allow_empty_map:
            raise SourceError(
                f"segment {seg.name}: no map features (v1 TFRecord under {self.root}); "
                "pass --allow-empty-map to build with empty map layers"
            )
        return vmap

    def _frame_poses(self, seg: Segment) -> dict[int, np.ndarray]:
        """Frame timestamp (us) -> world_from_vehicle (4, 4), from vehicle_pose."""
        poses = read_columns(
            seg,
            "vehicle_pose",
            {
                "key.frame_timestamp_micros": pa.int64(),
                "[VehiclePoseComponent].world_from_vehicle.transform": None,
            },
        )
        return {
            t: as_matrix(m, f"{seg.file('vehicle_pose')} at {t}")
            for t, m in zip(
                poses["key.frame_timestamp_micros"],
                poses["[VehiclePoseComponent].world_from_vehicle.transform"],
            )
        }

    def _camera_calibration(self, seg: Segment) -> CameraFrame:
        """The camera's calibration as a CameraFrame template (pose and image unset)."""
        cal = read_columns(
            seg,
            "camera_calibration",
            {
                "key.camera_name": pa.int8(),
                **{CAL + f"intrinsic.{k}": F64 for k in INTRINSICS},
                CAL + "extrinsic.transform": None,
                CAL + "width": pa.int32(),
                CAL + "height": pa.int32(),
            },
        )
        i = _calibration_row(
            seg, "camera_calibration", cal["key.camera_name"], self.camera_name, self.camera
        )
        g = {k.split(".")[-1]: v[i] for k, v in cal.items()}
        K = opencv_intrinsics(g["f_u"], g["f_v"], g["c_u"], g["c_v"])
        ego_from_cam = SE3.from_matrix(
            as_matrix(cal[CAL + "extrinsic.transform"][i], f"{self.camera} extrinsic")
            @ WAYMO_FROM_OPENCV
        )
        dist = np.array([g["k1"], g["k2"], g["p1"], g["p2"], g["k3"]])
        return CameraFrame(
            self.camera,
            0,
            K,
            int(g["width"]),
            int(g["height"]),
            ego_from_cam,
            EgoPose(0, SE3.identity()),
            image_jpeg=b"",
            distortion=dist,
        )

    def _camera_images(self, seg: Segment) -> dict[int, tuple[int, EgoPose]]:
        """Frame timestamp -> (row of the camera's image in camera_image, pose at capture)."""
        img = read_columns(
            seg,
            "camera_image",
            {
                "key.frame_timestamp_micros": pa.int64(),
                "key.camera_name": pa.int8(),
                CAM + "pose.transform": None,
                CAM + "pose_timestamp": F64,
            },
        )
        out = {}
        for row, (t, cam, pose, pose_t) in enumerate(zip(*img.values())):
            if cam == self.camera_name:
                m = as_matrix(pose, f"camera pose {t}")
                out[t] = (row, EgoPose(round(pose_t * 1e6), SE3.from_matrix(m)))
        return out

    def _top_calibration(self, seg: Segment) -> tuple[np.ndarray, list | None, float, float]:
        """TOP (lidar -> vehicle extrinsic, inclination values or None, min, max)."""
        cal = read_columns(
            seg,
            "lidar_calibration",
            {
                "key.laser_name": pa.int8(),
                LCAL + "extrinsic.transform": None,
                LCAL + "beam_inclination.min": F64,
                LCAL + "beam_inclination.max": F64,
                LCAL + "beam_inclination.values": None,
            },
        )
        i = _calibration_row(seg, "lidar_calibration", cal["key.laser_name"], TOP, "TOP")
        extrinsic = as_matrix(cal[LCAL + "extrinsic.transform"][i], "TOP extrinsic")
        values = cal[LCAL + "beam_inclination.values"][i]
        lo, hi = cal[LCAL + "beam_inclination.min"][i], cal[LCAL + "beam_inclination.max"][i]
        return extrinsic, values if values else None, lo, hi

    def _boxes(self, seg: Segment, frame_pose: dict) -> dict[int, tuple[AgentBox, ...]]:
        cols = {
            "key.frame_timestamp_micros": pa.int64(),
            "key.laser_object_id": pa.string(),
            **{BOX + f"box.center.{a}": F64 for a in "xyz"},
            **{BOX + f"box.size.{a}": F64 for a in "xyz"},
            BOX + "box.heading": F64,
            BOX + "type": pa.int8(),
            BOX + "speed.x": F64,
            BOX + "speed.y": F64,
        }
        rows = read_columns(seg, "lidar_box", cols, required=False)
        out: dict[int, list[AgentBox]] = {}
        if rows is None:
            return {}
        for t, oid, cx, cy, cz, sx, sy, sz, heading, kind, vx, vy in zip(*rows.values()):
            F = frame_pose.get(t)
            if F is None or kind not in CATEGORY:
                continue
            center = F[:3, :3] @ np.array([cx, cy, cz]) + F[:3, 3]
            yaw = heading + math.atan2(F[1, 0], F[0, 0])
            velocity = F[:2, :2] @ np.array([vx, vy])
            out.setdefault(t, []).append(
                AgentBox(oid, CATEGORY[kind], center, np.array([sx, sy, sz]), yaw, velocity)
            )
        return {t: tuple(v) for t, v in out.items()}


def _calibration_row(seg: Segment, component: str, names: list, wanted: int, label: str) -> int:
    """Index of the sensor ``wanted`` in a calibration component's name column."""
    try:
        return names.index(wanted)
    except ValueError:
        raise SourceError(
            f"{seg.file(component)}: segment {seg.name} has no {label} calibration"
        ) from None


def _rows_of(
    seg: Segment, component: str, key: str, value: int, *, required: bool = True
) -> dict[int, int]:
    """Frame timestamp -> row number of the rows of ``component`` whose ``key`` is ``value``
    (every row when the file has no such key column)."""
    names = component_columns(seg, component)
    if names is None and not required:
        return {}
    cols = {"key.frame_timestamp_micros": pa.int64()}
    if names and key in names:
        cols[key] = pa.int8()
    rows = read_columns(seg, component, cols)  # a missing file: SourceError naming it
    keys = rows.get(key) or [value] * len(rows["key.frame_timestamp_micros"])
    return {
        t: row
        for row, (t, k) in enumerate(zip(rows["key.frame_timestamp_micros"], keys))
        if k == value
    }
