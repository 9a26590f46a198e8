"""Write synthetic drives as Waymo Open Dataset v2 Parquet plus a v1 TFRecord with the map.

``<out>/<split>/<component>/<segment>.parquet`` for camera_image, camera_calibration,
lidar, lidar_calibration, lidar_pose, vehicle_pose, lidar_box and stats, with Waymo's
column names; ``<out>/tfrecord/<split>/segment-<segment>_with_camera_labels.tfrecord``
holds the same segment as v1 ``Frame`` messages (calibrations, camera images, TOP range
images with per-pixel poses, laser labels, map_pose_offset; the map features in the first;
nova_data/town/export/waymo_v1.py), as a v1 download has it. The cameras are FRONT, or all five
with ``TownConfig.cameras = "all"``; of the lasers only TOP is synthesised.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.geometry import SE3
from nova_data.town.config import TownConfig
from nova_data.town.export.atomic_dir import export_scenes, town_output_key
from nova_data.town.export.waymo_v1 import write_v1_segment
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.render.waymo_sensors import RANGE_IMAGE_SHAPE, WaymoRig
from nova_data.town.world.drive import DriveLog, record_drive
from nova_data.town.world.town import Town, World

__all__ = ["COMPONENTS", "export_waymo"]

COMPONENTS = (
    "camera_image",
    "camera_calibration",
    "lidar",
    "lidar_calibration",
    "lidar_pose",
    "vehicle_pose",
    "lidar_box",
    "stats",
)
BASE_TIMESTAMP_US = 1557855899000000  # 2019-05-14, the era of the real perception segments
TOP = 1  # LaserName.TOP
WAYMO_TYPE = {"car": 1, "parked_car": 1, "pedestrian": 2}
CAM, LID = "[CameraImageComponent].", "[LiDARComponent]."
MAP_POSE_OFFSET = np.array([-1000.0, -500.0, 0.0])


def _transforms(mats: list[np.ndarray]) -> pa.Array:
    return pa.FixedSizeListArray.from_arrays(
        pa.array(np.concatenate([m.ravel() for m in mats]) if mats else [], pa.float64()), 16
    )


def _shapes(n: int, shape) -> pa.Array:
    return pa.FixedSizeListArray.from_arrays(pa.array(np.tile(shape, n), pa.int32()), 3)


def _write(root: Path, split: str, component: str, segment: str, columns: dict) -> None:
    path = root / split / component / f"{segment}.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), path, compression="zstd", row_group_size=20)


def export_waymo(
    out_dir: Path,
    config: TownConfig,
    seed: int,
    scenes: int,
    *,
    split: str = "training",
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Synthesise ``scenes`` segments of the town of ``seed`` into ``out_dir`` (atomic; a
    killed run is resumed by the same call, town.export.atomic_dir)."""
    key = town_output_key("waymo", config, seed, scenes, split=split)
    args = (config, seed, split)
    return export_scenes(Path(out_dir), key, scenes, _setup, args, _segment_job, workers, progress)


def _setup(config: TownConfig, seed: int, split: str, root: Path) -> dict:
    town = Town.generate(config, seed)
    base = SensorRig(town, paint_ground(town.layout, town.network), config)
    return {
        "town": town,
        "rig": WaymoRig(base, config.waymo_image_size, config.cameras),
        "config": config,
        "root": root,
        "split": split,
        "seed": seed,
    }


def segment_name(seed: int, index: int, duration_s: float) -> str:
    """A Waymo-style context name, ``<19 digits>_<start>_000_<end>_000``, fixed by seed."""
    rng = np.random.default_rng([seed, index, 0xA7])
    start_s = int(rng.integers(100, 9000))
    digits = f"{int(rng.integers(10**17, 9 * 10**17))}{int(rng.integers(10, 99))}"
    return f"{digits}_{start_s}_000_{start_s + round(duration_s)}_000"


def _segment_job(ctx: dict, i: int) -> str:
    config = ctx["config"]
    segment = segment_name(ctx["seed"], i, config.scene_duration_s)
    log = record_drive(World(ctx["town"], scene_seed=i), config.scene_duration_s + 0.2)
    start_us = BASE_TIMESTAMP_US + i * 3_600_000_000
    _write_segment(ctx["root"], ctx["split"], segment, log, ctx["rig"], start_us, ctx["town"])
    return segment


@dataclass
class _SensedFrames:
    """A segment's frames as sensed: per frame (10 Hz) the JPEG of every camera, the
    vehicle velocity (m/s, world x / y) and yaw rate (rad/s), both LiDAR returns' range
    images (flattened float32), the per-pixel pose, the labels and the object types each
    camera sees."""

    images: list[list[bytes]] = field(default_factory=list)
    vel: list[tuple[float, float]] = field(default_factory=list)
    ang: list[float] = field(default_factory=list)
    ranges: list[np.ndarray] = field(default_factory=list)
    ranges2: list[np.ndarray] = field(default_factory=list)
    pose_px: list[np.ndarray] = field(default_factory=list)
    boxes: list[list[dict]] = field(default_factory=list)
    camera_types: list[list[int]] = field(default_factory=list)


def _sense(log: DriveLog, rig: WaymoRig, times, poses, start_us) -> _SensedFrames:
    """Render every camera and the TOP LiDAR at each of ``times`` (s) and ``poses``."""
    out = _SensedFrames()
    for t, pose in zip(times, poses):
        actors = log.boxes(t)
        jpegs, seen = [], set()
        for camera in rig.cameras:
            img = rig.camera(pose, actors, t, camera)
            jpegs.append(
                cv2.imencode(".jpg", img.rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])[
                    1
                ].tobytes()
            )
            ids = img.instance[(img.instance >= 0) & (img.instance < len(actors))]
            seen.update(int(k) for k in np.unique(ids))
        out.images.append(jpegs)
        out.camera_types.append([WAYMO_TYPE[actors[k].kind] for k in sorted(seen)])
        x, y, yaw, v, _, _, r = log.ego_state(t)
        out.vel.append((v * math.cos(yaw), v * math.sin(yaw)))
        out.ang.append(r)
        ri, actor_px = rig.range_image(pose, actors)
        out.ranges.append(ri.ravel())
        out.ranges2.append(np.where(np.arange(ri.size) % 4 == 0, -1.0, 0.0).astype(np.float32))
        px = np.zeros((*RANGE_IMAGE_SHAPE, 6), np.float32)
        px[..., 2], px[..., 3], px[..., 4] = yaw, x, y
        out.pose_px.append(px.ravel())
        out.boxes.append(_boxes(actors, actor_px, pose, t, start_us))
    return out


def _write_segment(root, split, segment, log: DriveLog, rig: WaymoRig, start_us, town) -> None:
    """One segment: every v2 component table, then its v1 TFRecord."""
    n = max(1, round(log.t_s[-1] * 10.0) - 2)
    times = [0.1 + k * 0.1 for k in range(n)]
    ts = [start_us + round(t * 1e6) for t in times]
    poses = [log.world_from_ego(t) for t in times]
    sensed = _sense(log, rig, times, poses, start_us)
    mats = [p.matrix for p in poses]
    columns = _camera_image_columns(segment, ts, rig, sensed.images, mats, sensed.vel, sensed.ang)
    _write(root, split, "camera_image", segment, columns)
    _write(root, split, "camera_calibration", segment, _calibration_columns(segment, rig))
    _write_lidar_tables(root, split, segment, ts, sensed, rig)
    _write(
        root,
        split,
        "vehicle_pose",
        segment,
        {
            "key.segment_context_name": pa.array([segment] * n),
            "key.frame_timestamp_micros": pa.array(ts, pa.int64()),
            "[VehiclePoseComponent].world_from_vehicle.transform": _transforms(mats),
        },
    )
    _write(root, split, "lidar_box", segment, _box_columns(segment, sensed.boxes))
    stats = _stats_columns(segment, ts, sensed.boxes, sensed.camera_types)
    _write(root, split, "stats", segment, stats)
    v1 = [
        {
            "ts": t,
            "pose": m,
            "jpegs": jpegs,
            "velocity": v,
            "yaw_rate": w,
            "ri": r.reshape(*RANGE_IMAGE_SHAPE, 4),
            "ri2": r2.reshape(*RANGE_IMAGE_SHAPE, 4),
            "pixel_pose": p.reshape(*RANGE_IMAGE_SHAPE, 6),
            "boxes": b,
        }
        for t, m, jpegs, v, w, r, r2, p, b in zip(
            ts,
            mats,
            sensed.images,
            sensed.vel,
            sensed.ang,
            sensed.ranges,
            sensed.ranges2,
            sensed.pose_px,
            sensed.boxes,
        )
    ]
    path = root / "tfrecord" / split / f"segment-{segment}_with_camera_labels.tfrecord"
    write_v1_segment(path, segment, v1, rig, town, MAP_POSE_OFFSET)


def _write_lidar_tables(root, split, segment, ts, sensed: _SensedFrames, rig: WaymoRig) -> None:
    """The lidar, lidar_calibration and lidar_pose tables of a segment (TOP alone)."""
    n = len(ts)
    seg_col, ts_col = pa.array([segment] * n), pa.array(ts, pa.int64())
    shape = [*RANGE_IMAGE_SHAPE, 4]
    _write(
        root,
        split,
        "lidar",
        segment,
        {
            "key.segment_context_name": seg_col,
            "key.frame_timestamp_micros": ts_col,
            "key.laser_name": pa.array([TOP] * n, pa.int8()),
            LID + "range_image_return1.values": pa.array(sensed.ranges, pa.list_(pa.float32())),
            LID + "range_image_return1.shape": _shapes(n, shape),
            LID + "range_image_return2.values": pa.array(sensed.ranges2, pa.list_(pa.float32())),
            LID + "range_image_return2.shape": _shapes(n, shape),
        },
    )
    lcal = "[LiDARCalibrationComponent]."
    _write(
        root,
        split,
        "lidar_calibration",
        segment,
        {
            "key.segment_context_name": pa.array([segment]),
            "key.laser_name": pa.array([TOP], pa.int8()),
            lcal + "extrinsic.transform": _transforms([rig.vehicle_from_top.matrix]),
            lcal + "beam_inclination.min": pa.array([float(rig.inclinations[0])], pa.float64()),
            lcal + "beam_inclination.max": pa.array([float(rig.inclinations[-1])], pa.float64()),
            lcal + "beam_inclination.values": pa.array(
                [rig.inclinations.tolist()], pa.list_(pa.float64())
            ),
        },
    )
    _write(
        root,
        split,
        "lidar_pose",
        segment,
        {
            "key.segment_context_name": seg_col,
            "key.frame_timestamp_micros": ts_col,
            "key.laser_name": pa.array([TOP] * n, pa.int8()),
            "[LiDARPoseComponent].range_image_return1.values": pa.array(
                sensed.pose_px, pa.list_(pa.float32())
            ),
            "[LiDARPoseComponent].range_image_return1.shape": _shapes(n, [*RANGE_IMAGE_SHAPE, 6]),
        },
    )


def _boxes(actors, actor_px, pose: SE3, t, start_us) -> list[dict]:
    """Labels of actors with >= 1 TOP return, in the vehicle frame at ``pose``."""
    counts = np.bincount(actor_px[actor_px >= 0], minlength=len(actors))
    inv = pose.inverse()
    out = []
    for k, a in enumerate(actors):
        if counts[k] == 0:
            continue
        c = inv.apply(np.array([a.center]))[0]
        vx, vy = inv.rotation[:2, :2] @ np.array(a.velocity)
        out.append(
            {
                "ts": start_us + round(t * 1e6),
                "id": a.actor_id,
                "center": c,
                "size": a.size_lwh,
                "heading": a.yaw_rad - pose.yaw_rad,
                "type": WAYMO_TYPE[a.kind],
                "points": int(counts[k]),
                "speed": (vx, vy),
            }
        )
    return out


def _box_columns(segment: str, per_frame: list[list[dict]]) -> dict:
    rows = [b for frame in per_frame for b in frame]
    B = "[LiDARBoxComponent]."
    col = {
        "key.segment_context_name": pa.array([segment] * len(rows), pa.string()),
        "key.frame_timestamp_micros": pa.array([r["ts"] for r in rows], pa.int64()),
        "key.laser_object_id": pa.array([r["id"] for r in rows], pa.string()),
    }
    for i, axis in enumerate("xyz"):
        col[B + f"box.center.{axis}"] = pa.array(
            [float(r["center"][i]) for r in rows], pa.float64()
        )
    for i, axis in enumerate("xyz"):
        col[B + f"box.size.{axis}"] = pa.array([float(r["size"][i]) for r in rows], pa.float64())
    col[B + "box.heading"] = pa.array(
        [math.remainder(r["heading"], 2 * math.pi) for r in rows], pa.float64()
    )
    col[B + "type"] = pa.array([r["type"] for r in rows], pa.int8())
    col[B + "num_lidar_points_in_box"] = pa.array([r["points"] for r in rows], pa.int32())
    col[B + "num_top_lidar_points_in_box"] = pa.array([r["points"] for r in rows], pa.int32())
    for i, axis in enumerate("xy"):
        col[B + f"speed.{axis}"] = pa.array([float(r["speed"][i]) for r in rows], pa.float64())
    col[B + "speed.z"] = pa.array([0.0] * len(rows), pa.float64())
    for axis in "xyz":
        col[B + f"acceleration.{axis}"] = pa.array([0.0] * len(rows), pa.float64())
    col[B + "difficulty_level.detection"] = pa.array([1] * len(rows), pa.int8())
    col[B + "difficulty_level.tracking"] = pa.array([1] * len(rows), pa.int8())
    return col


def _object_counts(per_frame: list[list[int]]) -> tuple[list[list[int]], list[list[int]]]:
    """Per frame: the object types present (ascending) and how many of each."""
    types, counts = [], []
    for frame in per_frame:
        kinds = sorted(set(frame))
        types.append(kinds)
        counts.append([frame.count(k) for k in kinds])
    return types, counts


def _camera_image_columns(
    segment: str,
    ts: list[int],
    rig: WaymoRig,
    images: list[list[bytes]],
    mats: list[np.ndarray],
    vel: list[tuple[float, float]],
    ang: list[float],
) -> dict:
    """camera_image rows, frame by frame and in each frame camera by camera (FRONT first):
    ``images`` per frame one JPEG per ``rig.cameras``; ``mats`` (4, 4) world_from_vehicle,
    ``vel`` (vx, vy) m/s world frame, ``ang`` yaw rate rad/s, per frame. Every camera of a
    frame carries that frame's pose and velocity."""
    n_cam = len(rig.cameras)

    def each(values: list) -> list:
        return [v for v in values for _ in range(n_cam)]

    times = each(ts)
    return {
        "key.segment_context_name": pa.array([segment] * len(times)),
        "key.frame_timestamp_micros": pa.array(times, pa.int64()),
        "key.camera_name": pa.array([c.name for _ in ts for c in rig.cameras], pa.int8()),
        CAM + "image": pa.array([jpeg for frame in images for jpeg in frame], pa.binary()),
        CAM + "pose.transform": _transforms(each(mats)),
        CAM + "velocity.linear_velocity.x": pa.array([a for a, _ in each(vel)], pa.float32()),
        CAM + "velocity.linear_velocity.y": pa.array([b for _, b in each(vel)], pa.float32()),
        CAM + "velocity.linear_velocity.z": pa.array([0.0] * len(times), pa.float32()),
        CAM + "velocity.angular_velocity.x": pa.array([0.0] * len(times), pa.float64()),
        CAM + "velocity.angular_velocity.y": pa.array([0.0] * len(times), pa.float64()),
        CAM + "velocity.angular_velocity.z": pa.array(each(ang), pa.float64()),
        CAM + "pose_timestamp": pa.array([v / 1e6 for v in times], pa.float64()),
        CAM + "rolling_shutter_params.shutter": pa.array([0.0] * len(times), pa.float64()),
        CAM + "rolling_shutter_params.camera_trigger_time": pa.array(
            [v / 1e6 for v in times], pa.float64()
        ),
        CAM + "rolling_shutter_params.camera_readout_done_time": pa.array(
            [v / 1e6 for v in times], pa.float64()
        ),
    }


def _calibration_columns(segment: str, rig: WaymoRig) -> dict:
    cal = "[CameraCalibrationComponent]."
    cams = rig.cameras
    return {
        "key.segment_context_name": pa.array([segment] * len(cams)),
        "key.camera_name": pa.array([c.name for c in cams], pa.int8()),
        **{
            cal + f"intrinsic.{k}": pa.array([c.intrinsic[k] for c in cams], pa.float64())
            for k in cams[0].intrinsic
        },
        cal + "extrinsic.transform": _transforms([c.vehicle_from_camera.matrix for c in cams]),
        cal + "width": pa.array([c.size[0] for c in cams], pa.int32()),
        cal + "height": pa.array([c.size[1] for c in cams], pa.int32()),
        # GLOBAL_SHUTTER
        cal + "rolling_shutter_direction": pa.array([5] * len(cams), pa.int8()),
    }


def _stats_columns(
    segment: str, ts: list[int], per_frame: list[list[dict]], camera_types: list[list[int]]
) -> dict:
    """The stats component; lidar_object_counts count the labelled boxes (those with a
    TOP return), camera_object_counts the objects with a pixel in a written camera."""
    S = "[StatsComponent]."
    types, counts = _object_counts([[b["type"] for b in frame] for frame in per_frame])
    cam_types, cam_counts = _object_counts(camera_types)
    n = len(ts)
    return {
        "key.segment_context_name": pa.array([segment] * n),
        "key.frame_timestamp_micros": pa.array(ts, pa.int64()),
        S + "time_of_day": pa.array(["Day"] * n),
        S + "location": pa.array(["location_synthetic"] * n),
        S + "weather": pa.array(["sunny"] * n),
        S + "lidar_object_counts.types": pa.array(types, pa.list_(pa.int8())),
        S + "lidar_object_counts.counts": pa.array(counts, pa.list_(pa.int32())),
        S + "camera_object_counts.types": pa.array(cam_types, pa.list_(pa.int8())),
        S + "camera_object_counts.counts": pa.array(cam_counts, pa.list_(pa.int32())),
    }
