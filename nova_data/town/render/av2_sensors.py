"""Argoverse 2-like sensors for the town: the nine cameras (seven ring cameras and the
stereo pair) and the two 32-beam LiDARs merged into one ego-frame sweep.

The calibration (extrinsics, intrinsics) is the real one of the validation log
``7fab2350-7eaf-3b7e-a39d-6937a4c1bede`` (av2-api's test data); ``ring_front_center`` is
portrait (1550 x 2048), the others 2048 x 1550, scaled when a smaller image is asked for.
Frames as in AV2: ego x forward, y left, z up (the town's origin: rear axle on the
ground); cameras OpenCV (x right, y down, z out of the lens).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.geometry import SE3
from nova_data.town.render.camera_render import CameraImage, RenderBox, render_camera
from nova_data.town.render.lidar_render import nuscenes_beam_directions
from nova_data.town.render.sensors import SensorRig
from nova_data.town.world.drive import actor_colour
from nova_data.town.world.town import ActorBox

__all__ = [
    "AV2_CAMERAS",
    "AV2_LIDARS",
    "RING_SIZE",
    "AV2Camera",
    "AV2Rig",
]

RING_SIZE = (2048, 1550)  # (w, h) of every camera but ring_front_center, which is portrait
LIDAR_RANGE_M = 200.0
SWEEP_S = 0.1  # both units spin at 10 Hz
# name: (qw, qx, qy, qz) ego_from_camera, (tx, ty, tz) m, fx = fy, cx, cy px at full size.
AV2_CAMERAS = {
    "ring_front_center": (
        (0.501645, -0.498620, 0.501070, -0.498657),
        (1.635018, 0.002676, 1.397967),
        (1776.041484, 777.990573, 1013.524325),
    ),
    "ring_front_left": (
        (0.637044, -0.668888, 0.276862, -0.264784),
        (1.545780, 0.203698, 1.394255),
        (1687.527783, 1031.443711, 768.253849),
    ),
    "ring_front_right": (
        (0.264029, -0.277286, 0.670261, -0.635729),
        (1.551260, -0.199230, 1.397918),
        (1685.884090, 1028.006768, 766.158223),
    ),
    "ring_rear_left": (
        (0.601889, -0.603460, -0.369956, 0.369727),
        (1.090193, 0.126106, 1.418716),
        (1683.942719, 1029.043729, 765.769259),
    ),
    "ring_rear_right": (
        (-0.368356, 0.368223, 0.603709, -0.603541),
        (1.100521, -0.127168, 1.415009),
        (1689.244769, 1027.011771, 770.819067),
    ),
    "ring_side_left": (
        (0.687734, -0.721480, -0.059285, 0.054543),
        (1.305545, 0.275683, 1.407449),
        (1688.195049, 1027.715709, 765.545220),
    ),
    "ring_side_right": (
        (-0.056086, 0.053602, 0.723359, -0.686100),
        (1.305500, -0.278796, 1.395995),
        (1686.763847, 1028.958596, 764.848277),
    ),
    "stereo_front_left": (
        (0.500842, -0.499026, 0.500668, -0.499461),
        (1.625064, 0.250715, 1.190953),
        (1689.592559, 1024.542828, 763.972562),
    ),
    "stereo_front_right": (
        (0.503349, -0.499190, 0.498505, -0.498941),
        (1.630594, -0.247706, 1.190142),
        (1690.515378, 1023.948054, 767.021130),
    ),
}
# name: (qw, qx, qy, qz) ego_from_lidar, (tx, ty, tz) m; down_lidar is mounted upside down.
AV2_LIDARS = {
    "up_lidar": ((0.999987, 0.0, 0.0, -0.005085), (1.350180, 0.0, 1.640420)),
    "down_lidar": ((-0.000538, -0.994920, 0.100671, -0.000141), (1.346761, 0.004567, 1.525496)),
}


@dataclass(frozen=True)
class AV2Camera:
    """One camera: ``name``, ``size`` (w, h) px, ``K`` (3, 3) OpenCV pixel centres,
    ``ego_from_camera`` (OpenCV axes) and ``offset_s``: when it fires after a sweep
    starts (mod 50 ms: the cameras run at 20 Hz, each as the LiDAR passes its view)."""

    name: str
    size: tuple[int, int]
    K: NDArray[np.float64]
    ego_from_camera: SE3
    offset_s: float


def _camera(name: str, ring_size: tuple[int, int]) -> AV2Camera:
    q, t, (f, cx, cy) = AV2_CAMERAS[name]
    portrait = name == "ring_front_center"
    full = RING_SIZE[::-1] if portrait else RING_SIZE
    size = ring_size[::-1] if portrait else ring_size
    sx, sy = size[0] / full[0], size[1] / full[1]
    # Pixel centres scale about the image corner.
    K = np.array(
        [[f * sx, 0.0, (cx + 0.5) * sx - 0.5], [0.0, f * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1.0]]
    )
    pose = SE3.from_quaternion(q, t)
    # The LiDAR starts a sweep looking backwards and turns anticlockwise: a camera looking
    # along yaw fires when the beam passes it, 7 ms after that within the 50 ms shutter.
    yaw = math.atan2(pose.rotation[1, 2], pose.rotation[0, 2])
    offset = (0.007 + (yaw + math.pi) / (2 * math.pi) * SWEEP_S) % 0.05
    return AV2Camera(name, tuple(int(v) for v in size), K, pose, round(offset, 4))


class AV2Rig:
    """Renders the ring cameras and the merged LiDAR sweep of the ego in a town.

    ``cameras``: "front" renders ring_front_center, "all" the nine (the seven ring
    cameras and the stereo pair); ``ring_size``: (w, h) of the landscape cameras
    (ring_front_center gets (h, w))."""

    def __init__(self, base: SensorRig, ring_size: tuple[int, int], cameras: str) -> None:
        self.base = base
        self.calibrated = {n: _camera(n, ring_size) for n in AV2_CAMERAS}
        rendered = tuple(AV2_CAMERAS) if cameras == "all" else ("ring_front_center",)
        self.cameras = [self.calibrated[n] for n in rendered]
        self.lidars = {n: SE3.from_quaternion(q, t) for n, (q, t) in AV2_LIDARS.items()}
        dirs, rings = nuscenes_beam_directions()
        self._dirs, self._rings = dirs, rings.astype(np.uint8)
        self._azimuth = np.arctan2(dirs[:, 1], dirs[:, 0])

    def image(
        self, world_from_ego: SE3, actors: list[ActorBox], t_s: float, camera: AV2Camera
    ) -> CameraImage:
        boxes = self.base.static_boxes(t_s) + [
            RenderBox(a.center, a.size_lwh, a.yaw_rad, actor_colour(a.actor_id, a.kind), i)
            for i, a in enumerate(actors)
        ]
        return render_camera(
            camera.K, camera.size, world_from_ego @ camera.ego_from_camera, self.base.texture, boxes
        )

    def sweep(self, world_from_ego: SE3, actors: list[ActorBox]) -> dict[str, NDArray]:
        """Both units' returns at one pose, in the ego frame: ``xyz`` (N, 3) float64 m,
        ``intensity`` / ``laser_number`` (N,) uint8 (0-31 up_lidar, 32-63 down_lidar),
        ``offset_ns`` (N,) int32 from the sweep's start (the beam's azimuth; down_lidar
        half a turn behind) and ``actor`` (N,) int64 (row in ``actors``, -1 otherwise)."""
        parts = []
        for k, name in enumerate(("up_lidar", "down_lidar")):
            world_from_lidar = world_from_ego @ self.lidars[name]
            hits, boxes = self.base.cast(world_from_lidar, self._dirs, actors, LIDAR_RANGE_M)
            keep = np.isfinite(hits.range_m)
            xyz = world_from_ego.inverse().apply(hits.points_world[keep])
            turn = ((self._azimuth[keep] + math.pi) / (2 * math.pi) + 0.5 * k) % 1.0
            row = hits.box[keep]
            parts.append(
                {
                    "xyz": xyz,
                    "intensity": np.clip(hits.intensity[keep], 0, 255).astype(np.uint8),
                    "laser_number": (self._rings[keep] + 32 * k).astype(np.uint8),
                    "offset_ns": (turn * SWEEP_S * 1e9).astype(np.int32),
                    "actor": np.where(row >= 0, boxes.ids[np.maximum(row, 0)], -1),
                }
            )
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
