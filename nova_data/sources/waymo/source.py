"""Waymo source: one v2 segment at a time as a :class:`Scene` (same contract as nuScenes).

Per frame (10 Hz, every frame is a key frame): the FRONT camera (JPEG bytes, pose at its
own timestamp, Waymo intrinsics / distortion converted to OpenCV), the TOP range image
turned into vehicle-frame points with its per-pixel poses (shared/reference/waymo-format.md),
the lidar boxes as world-frame agents. Maps come from the segment's v1 TFRecord. Waymo
has no CAN bus: steering and speed come from the poses (Jaguar I-PACE wheelbase 2.99 m).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pyarrow as pa

from nova_data.errors import SourceError
from nova_data.geometry import SE3
from nova_data.log_objects import (
    AgentBox,
    CameraFrame,
    EgoPose,
    Frame,
    LidarSweep,
    PoseTrack,
    Scene,
)
from nova_data.sources.waymo.components import (
    BOX,
    CAL,
    CAM,
    FRONT,
    INTRINSICS,
    LCAL,
    LID,
    TOP,
    Segment,
    as_matrix,
    discover,
    read_columns,
)
from nova_data.sources.waymo.map_features import read_map

__all__ = ["WAYMO_WHEELBASE_M", "WaymoSource", "range_image_to_points"]

WAYMO_WHEELBASE_M = 2.99  # Jaguar I-PACE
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


class WaymoSource:
    """Segments under a Waymo v2 root. ``allow_empty_map``: build without a TFRecord map."""

    def __init__(
        self, root: Path, *, allow_empty_map: bool = False, dataset: str = "waymo"
    ) -> None:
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
        names = sorted(self.segments)
        if select is None:
            return names
        wanted = [select] if isinstance(select, str) else list(select)
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            raise SourceError(f"{self.root}: unknown segment(s) {', '.join(unknown)}")
        return [n for n in names if n in set(wanted)]

    def log_of(self, name: str) -> dict:
        return {"logfile": name, "split": self.segments[name].split}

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
        vmap = None
        if with_map:
            vmap = read_map(seg.tfrecord, name) if seg.tfrecord is not None else None
            if vmap is None and not self.allow_empty_map:
                raise SourceError(
                    f"segment {name}: no map features (v1 TFRecord under {self.root}); "
                    "pass --allow-empty-map to build with empty map layers"
                )
        poses = read_columns(
            seg,
            "vehicle_pose",
            {
                "key.frame_timestamp_micros": pa.int64(),
                "[VehiclePoseComponent].world_from_vehicle.transform": None,
            },
        )
        frame_pose = {
            t: as_matrix(m, f"{seg.file('vehicle_pose')} at {t}")
            for t, m in zip(
                poses["key.frame_timestamp_micros"],
                poses["[VehiclePoseComponent].world_from_vehicle.transform"],
            )
        }
        camera = self._camera(seg)
        lidar = self._lidar(seg, frame_pose)
        boxes = self._boxes(seg, frame_pose)
        frames = []
        for index, t in enumerate(sorted(frame_pose)):
            if t not in camera or t not in lidar:
                raise SourceError(
                    f"segment {name}: frame {t} lacks a FRONT image or a TOP range image"
                )
            ego = EgoPose(int(t), SE3.from_matrix(frame_pose[t], name=f"vehicle_pose {t}"))
            lidar_sweep = LidarSweep(
                "TOP",
                int(t),
                lidar[t],
                SE3.identity(),
                ego,
                source_path=seg.file("lidar"),
            )
            frames.append(
                Frame(index, int(t), f"{name}/{t}", ego, camera[t], lidar_sweep, boxes.get(t, ()))
            )
        times = np.array(sorted(frame_pose), np.int64)
        xyz = np.array([frame_pose[t][:3, 3] for t in times])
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
            self.root,
        )

    def _camera(self, seg: Segment) -> dict[int, CameraFrame]:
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
        try:
            i = cal["key.camera_name"].index(FRONT)
        except ValueError:
            raise SourceError(
                f"{seg.file('camera_calibration')}: segment {seg.name} has no FRONT calibration"
            ) from None
        g = {k.split(".")[-1]: v[i] for k, v in cal.items()}
        K = np.array(
            [[g["f_u"], 0.0, g["c_u"] - 0.5], [0.0, g["f_v"], g["c_v"] - 0.5], [0.0, 0.0, 1.0]]
        )
        ego_from_cam = SE3.from_matrix(
            as_matrix(cal[CAL + "extrinsic.transform"][i], "FRONT extrinsic") @ WAYMO_FROM_OPENCV
        )
        dist = np.array([g["k1"], g["k2"], g["p1"], g["p2"], g["k3"]])
        img = read_columns(
            seg,
            "camera_image",
            {
                "key.frame_timestamp_micros": pa.int64(),
                "key.camera_name": pa.int8(),
                CAM + "image": None,
                CAM + "pose.transform": None,
                CAM + "pose_timestamp": F64,
            },
        )
        out = {}
        for t, cam, jpeg, pose, pose_t in zip(*img.values()):
            if cam != FRONT:
                continue
            ego = EgoPose(round(pose_t * 1e6), SE3.from_matrix(as_matrix(pose, f"camera pose {t}")))
            out[t] = CameraFrame(
                "FRONT",
                ego.timestamp_us,
                K,
                int(g["width"]),
                int(g["height"]),
                ego_from_cam,
                ego,
                token=f"{seg.name} FRONT {t}",
                image_jpeg=jpeg,
                distortion=dist,
            )
        return out

    def _lidar(self, seg: Segment, frame_pose: dict) -> dict[int, np.ndarray]:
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
        i = cal["key.laser_name"].index(TOP)
        extrinsic = as_matrix(cal[LCAL + "extrinsic.transform"][i], "TOP extrinsic")
        values = cal[LCAL + "beam_inclination.values"][i]
        ri_cols = {
            "key.frame_timestamp_micros": pa.int64(),
            "key.laser_name": pa.int8(),
            LID + "range_image_return1.values": pa.list_(pa.float32()),
            LID + "range_image_return1.shape": None,
        }
        rows = read_columns(seg, "lidar", ri_cols)
        pose_rows = read_columns(
            seg,
            "lidar_pose",
            {
                "key.frame_timestamp_micros": pa.int64(),
                "[LiDARPoseComponent].range_image_return1.values": pa.list_(pa.float32()),
            },
            required=False,
        )
        pixel_poses = {} if pose_rows is None else dict(zip(*pose_rows.values()))
        out = {}
        for t, laser, vals, shape in zip(*rows.values()):
            if laser != TOP:
                continue
            where = f"{seg.file('lidar')} segment {seg.name} frame {t}"
            if vals is None or not len(vals) or shape is None or int(np.prod(shape)) != len(vals):
                raise SourceError(f"{where}: empty or misshaped TOP range image")
            H = int(shape[0])
            incl = (
                np.asarray(values)
                if values is not None and len(values)
                else np.linspace(
                    cal[LCAL + "beam_inclination.min"][i], cal[LCAL + "beam_inclination.max"][i], H
                )
            )
            ri = np.asarray(vals, np.float32).reshape(shape)
            pp = pixel_poses.get(t)
            pp = None if pp is None else np.asarray(pp, np.float32).reshape(H, int(shape[1]), 6)
            pts, extra = range_image_to_points(ri, extrinsic, incl, frame_pose.get(t), pp)
            if not len(pts):
                raise SourceError(f"{where}: TOP range image has no returns")
            out[t] = np.column_stack([pts, extra]).astype(np.float32)
        return out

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
