"""Rigid transforms in 3-D.

Naming convention: ``dst_from_src`` maps points given in frame ``src`` into frame ``dst``
(``points_ego = ego_from_lidar.apply(points_lidar)``); composition reads right to left,
``world_from_lidar = world_from_ego @ ego_from_lidar``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nova_data.geometry._checks import FloatArray, as_float64
from nova_data.geometry.quaternion import (
    quaternion_from_rotation,
    rotation_from_quaternion,
    yaw_from_rotation,
)

__all__ = ["SE3"]


@dataclass(frozen=True, eq=False)
class SE3:
    """A rigid transform ``dst_from_src``.

    Attributes:
        rotation: (3, 3) float64 rotation matrix.
        translation: (3,) float64, metres: the origin of ``src`` expressed in ``dst``.
    """

    rotation: FloatArray
    translation: FloatArray

    def __post_init__(self) -> None:
        rotation = as_float64("SE3.rotation", self.rotation, (3, 3))
        translation = as_float64("SE3.translation", self.translation, (3,))
        rotation.setflags(write=False)
        translation.setflags(write=False)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation", translation)

    @classmethod
    def identity(cls) -> SE3:
        """The identity transform."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_quaternion(cls, q_wxyz: Any, translation: Any, *, name: str = "pose") -> SE3:
        """Build from a quaternion [w, x, y, z] (normalised) and a translation (3,) in m.

        Raises:
            GeometryError: NaN/inf, zero-norm quaternion or wrong shapes; names ``name``.
        """
        rotation = rotation_from_quaternion(q_wxyz, name=f"{name}.rotation")
        return cls(rotation, as_float64(f"{name}.translation", translation, (3,)))

    @classmethod
    def from_matrix(cls, matrix: Any, *, name: str = "pose") -> SE3:
        """Build from a homogeneous (4, 4) matrix whose last row is [0, 0, 0, 1]."""
        m = as_float64(name, matrix, (4, 4))
        return cls(m[:3, :3], m[:3, 3])

    @classmethod
    def from_xy_yaw(cls, x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> SE3:
        """A planar pose: rotation ``yaw_rad`` about +z, translation (x, y, z) in metres."""
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        return cls(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), [x_m, y_m, z_m])

    @property
    def matrix(self) -> FloatArray:
        """Homogeneous (4, 4) float64 matrix (a new array)."""
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.translation
        return out

    @property
    def quaternion(self) -> FloatArray:
        """(4,) float64 unit quaternion [w, x, y, z] with w >= 0."""
        return quaternion_from_rotation(self.rotation)

    @property
    def yaw_rad(self) -> float:
        """Heading of the transform's x axis in the destination frame (rad, CCW)."""
        return yaw_from_rotation(self.rotation)

    def inverse(self) -> SE3:
        """The inverse transform ``src_from_dst``."""
        rotation_t = self.rotation.T
        return SE3(rotation_t, -rotation_t @ self.translation)

    def compose(self, other: SE3) -> SE3:
        """``self @ other``: apply ``other`` first, then ``self``."""
        return SE3(
            self.rotation @ other.rotation, self.rotation @ other.translation + self.translation
        )

    def __matmul__(self, other: SE3) -> SE3:
        return self.compose(other)

    def apply(self, points: Any) -> FloatArray:
        """Transform (N, 3) points from ``src`` to ``dst``; returns a new (N, 3) float64 array."""
        pts = as_float64("points", points, (None, 3))
        return pts @ self.rotation.T + self.translation

    def __repr__(self) -> str:
        t = ", ".join(f"{v:.3f}" for v in self.translation)
        return f"SE3(yaw={np.degrees(self.yaw_rad):.2f} deg, t=[{t}])"
