"""The town's Waymo v1 TFRecord: one full ``Frame`` per frame, as v1 downloads hold them.

Field numbers follow waymo_open_dataset's dataset.proto and label.proto (proto2):
Frame: context 1 (name 1, camera_calibrations 2, laser_calibrations 3), timestamp_micros
2, pose 3 (Transform: transform 1, 16 doubles row-major), images 4, lasers 5,
laser_labels 6, map_features 10 (first frame only), map_pose_offset 11 (Vector3d).
CameraCalibration: name 1, intrinsic 2 [f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3],
extrinsic 3, width 4, height 5, rolling_shutter_direction 6. LaserCalibration: name 1,
beam_inclinations 2, beam_inclination_min 3, max 4, extrinsic 5. CameraImage: name 1,
image 2 (JPEG), pose 3, velocity 4 (v_x 1, v_y 2, v_z 3 float; w_x 4, w_y 5, w_z 6
double), pose_timestamp 5, shutter 6, camera_trigger_time 7, camera_readout_done_time 8.
Laser: name 1, ri_return1 2, ri_return2 3; RangeImage: range_image_compressed 2 and
range_image_pose_compressed 4, each a zlib-compressed MatrixFloat (data 1 packed float32,
shape 2: MatrixShape dims 1). Label: box 1 (center_x 1, center_y 2, center_z 3, width 4,
length 5, height 6, heading 7), metadata 2 (speed_x 1, speed_y 2, accel_x 3, accel_y 4),
type 3, id 4, detection / tracking difficulty 5 / 6, num_lidar_points_in_box 7,
num_top_lidar_points_in_box 13.
"""

from __future__ import annotations

import math
import zlib
from pathlib import Path

import numpy as np

from nova_data.formats.protobuf_wire import Message
from nova_data.formats.tfrecord import write_records
from nova_data.town.export.waymo_map import map_feature_messages

__all__ = ["matrix_float", "write_v1_segment"]

TOP = 1  # LaserName.TOP
INTRINSIC_ORDER = ("f_u", "f_v", "c_u", "c_v", "k1", "k2", "p1", "p2", "k3")


def matrix_float(values: np.ndarray, shape) -> bytes:
    """A zlib-compressed serialized MatrixFloat (row-major ``values`` of ``shape``)."""
    msg = Message().bytes(1, np.asarray(values, "<f4").ravel().tobytes())
    msg.message(2, Message().packed_ints(1, list(shape)))
    return zlib.compress(msg.serialize(), 6)


def _transform(matrix: np.ndarray) -> Message:
    return Message().packed_doubles(1, np.asarray(matrix, float).ravel().tolist())


def _context(segment: str, rig) -> Message:
    context = Message().string(1, segment)
    for camera in rig.cameras:  # one CameraCalibration per camera, FRONT first
        w, h = camera.size
        cam = Message().int(1, camera.name)
        cam.packed_doubles(2, [float(camera.intrinsic[k]) for k in INTRINSIC_ORDER])
        cam.message(3, _transform(camera.vehicle_from_camera.matrix))
        cam.int(4, w).int(5, h).int(6, 5)
        context.message(2, cam)
    laser = Message().int(1, TOP).packed_doubles(2, [float(v) for v in rig.inclinations])
    laser.double(3, float(rig.inclinations[0])).double(4, float(rig.inclinations[-1]))
    laser.message(5, _transform(rig.vehicle_from_top.matrix))
    return context.message(3, laser)


def _label(box: dict) -> Message:
    c, size = box["center"], box["size"]
    geom = Message().double(1, float(c[0])).double(2, float(c[1])).double(3, float(c[2]))
    geom.double(4, float(size[1])).double(5, float(size[0])).double(6, float(size[2]))
    geom.double(7, math.remainder(box["heading"], 2 * math.pi))
    meta = Message().double(1, float(box["speed"][0])).double(2, float(box["speed"][1]))
    meta.double(3, 0.0).double(4, 0.0)
    label = Message().message(1, geom).message(2, meta).int(3, box["type"]).string(4, box["id"])
    return label.int(5, 1).int(6, 1).int(7, box["points"]).int(13, box["points"])


def write_v1_segment(
    path: Path,
    segment: str,
    frames: list[dict],
    rig,
    town,
    map_pose_offset: np.ndarray,
) -> None:
    """Write one segment's Frames to ``path``.

    ``frames``: per frame, ``ts`` (µs), ``pose`` (4x4 world_from_vehicle), ``jpegs`` (one
    per camera of ``rig.cameras``),
    ``velocity`` (vx, vy) m/s world frame, ``yaw_rate`` rad/s, ``ri`` (H, W, 4) and ``ri2``
    float32 range images, ``pixel_pose`` (H, W, 6) float32, ``boxes`` (vehicle frame).
    """
    offset = Message()
    for axis, value in enumerate(map_pose_offset, start=1):
        offset.double(axis, float(value))
    features = map_feature_messages(town, map_pose_offset)
    context = _context(segment, rig)
    records = []
    for k, f in enumerate(frames):
        t_s = f["ts"] / 1e6
        frame = Message().message(1, context).int(2, f["ts"]).message(3, _transform(f["pose"]))
        vel = Message().float(1, f["velocity"][0]).float(2, f["velocity"][1]).float(3, 0.0)
        vel.double(4, 0.0).double(5, 0.0).double(6, f["yaw_rate"])
        for camera, jpeg in zip(rig.cameras, f["jpegs"]):
            image = Message().int(1, camera.name).bytes(2, jpeg)
            image.message(3, _transform(f["pose"])).message(4, vel)
            image.double(5, t_s).double(6, 0.0).double(7, t_s).double(8, t_s)
            frame.message(4, image)
        r1 = Message().bytes(2, matrix_float(f["ri"], f["ri"].shape))
        r1.bytes(4, matrix_float(f["pixel_pose"], f["pixel_pose"].shape))
        r2 = Message().bytes(2, matrix_float(f["ri2"], f["ri2"].shape))
        frame.message(5, Message().int(1, TOP).message(2, r1).message(3, r2))
        for box in f["boxes"]:
            frame.message(6, _label(box))
        if k == 0:
            for feature in features:
                frame.message(10, feature)
        frame.message(11, offset)
        records.append(frame.serialize())
    path.parent.mkdir(parents=True, exist_ok=True)
    write_records(path, records)
