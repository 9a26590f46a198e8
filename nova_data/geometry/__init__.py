"""Geometry core: pure float64 functions, shapes documented, inputs never changed."""

from __future__ import annotations

from nova_data.geometry.bicycle import (
    bicycle_rollout,
    curvature_from_steering,
    steering_from_curvature,
    steering_from_yaw_rate,
)
from nova_data.geometry.camera import (
    MIN_DEPTH_M,
    Projection,
    intrinsics_after_crop,
    intrinsics_after_resize,
    project_points,
)
from nova_data.geometry.quaternion import (
    normalize_quaternion,
    quaternion_from_rotation,
    quaternion_from_yaw,
    rotation_from_quaternion,
    yaw_from_rotation,
)
from nova_data.geometry.se2 import rotation_2d, wrap_angle, xy_from_frame, xy_to_frame, yaw_to_frame
from nova_data.geometry.se3 import SE3

__all__ = [
    "MIN_DEPTH_M",
    "SE3",
    "Projection",
    "bicycle_rollout",
    "curvature_from_steering",
    "intrinsics_after_crop",
    "intrinsics_after_resize",
    "normalize_quaternion",
    "project_points",
    "quaternion_from_rotation",
    "quaternion_from_yaw",
    "rotation_2d",
    "rotation_from_quaternion",
    "steering_from_curvature",
    "steering_from_yaw_rate",
    "wrap_angle",
    "xy_from_frame",
    "xy_to_frame",
    "yaw_from_rotation",
    "yaw_to_frame",
]
