"""Names the Waymo component tables share, whichever way a segment is stored (v2
Parquet components or a v1 TFRecord read as the same tables)."""

from __future__ import annotations

import numpy as np

__all__ = [
    "BOX",
    "CAL",
    "CAM",
    "CAMERA_NAMES",
    "FRONT",
    "INTRINSICS",
    "LCAL",
    "LID",
    "OPTIONAL",
    "REQUIRED",
    "TOP",
    "TopScan",
]

# Column-name prefixes of the v2 components, and the sensors records use.
CAM, LID = "[CameraImageComponent].", "[LiDARComponent]."
CAL, LCAL = "[CameraCalibrationComponent].", "[LiDARCalibrationComponent]."
BOX = "[LiDARBoxComponent]."
FRONT, TOP = 1, 1  # CameraName.FRONT, LaserName.TOP
# CameraName values of the five cameras (dataset.proto).
CAMERA_NAMES = {1: "FRONT", 2: "FRONT_LEFT", 3: "FRONT_RIGHT", 4: "SIDE_LEFT", 5: "SIDE_RIGHT"}
INTRINSICS = ("f_u", "f_v", "c_u", "c_v", "k1", "k2", "p1", "p2", "k3")
# One TOP return as read: (flat float32 range-image values, shape [H, W, C], flat float32
# per-pixel poses), each None when absent.
TopScan = tuple[np.ndarray | None, list[int] | None, np.ndarray | None]
REQUIRED = ("camera_image", "camera_calibration", "lidar", "lidar_calibration", "vehicle_pose")
OPTIONAL = ("lidar_pose", "lidar_box", "stats")
