"""Planar (bird's-eye view) helpers: x, y in metres, yaw in radians, CCW positive."""

from __future__ import annotations

from typing import Any

import numpy as np

from nova_data.geometry._checks import FloatArray, as_float64

__all__ = ["rotation_2d", "wrap_angle", "xy_from_frame", "xy_to_frame", "yaw_to_frame"]


def wrap_angle(angle_rad: Any) -> Any:
    """Wrap angles (scalar or array, rad) into [-pi, pi)."""
    return (np.asarray(angle_rad, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def rotation_2d(yaw_rad: float) -> FloatArray:
    """(2, 2) float64 matrix rotating vectors by ``yaw_rad`` CCW."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def xy_to_frame(points_xy: Any, origin_xy: Any, yaw_rad: float) -> FloatArray:
    """Express (N, 2) world points in a frame at ``origin_xy`` (2,) with heading ``yaw_rad``.

    Returns (N, 2) float64: x along the heading, y to its left.
    """
    pts = as_float64("points_xy", points_xy, (None, 2))
    origin = as_float64("origin_xy", origin_xy, (2,))
    return (pts - origin) @ rotation_2d(yaw_rad)


def xy_from_frame(points_xy: Any, origin_xy: Any, yaw_rad: float) -> FloatArray:
    """Inverse of :func:`xy_to_frame`: (N, 2) frame points to (N, 2) world points."""
    pts = as_float64("points_xy", points_xy, (None, 2))
    origin = as_float64("origin_xy", origin_xy, (2,))
    return pts @ rotation_2d(yaw_rad).T + origin


def yaw_to_frame(yaw_rad: Any, frame_yaw_rad: float) -> Any:
    """Headings (rad) relative to a frame with heading ``frame_yaw_rad``, wrapped to [-pi, pi)."""
    return wrap_angle(np.asarray(yaw_rad, dtype=np.float64) - frame_yaw_rad)
