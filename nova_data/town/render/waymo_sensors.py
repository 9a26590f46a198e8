"""Waymo-like sensors: the FRONT camera (1920x1280; with ``cameras="all"`` also FRONT_LEFT,
FRONT_RIGHT and the 1920x886 SIDE_LEFT / SIDE_RIGHT) and the 64-beam TOP range image.

Frames as in Waymo: vehicle x forward, y left, z up; camera x forward (optical axis),
y left, z up; range image row 0 = highest beam, column 0 looks backwards and azimuth
decreases with the column (shared/reference/waymo-format.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.geometry import SE3, quaternion_from_yaw
from nova_data.town.render.camera_render import CameraImage, RenderBox, render_camera
from nova_data.town.render.sensors import SensorRig
from nova_data.town.world.drive import actor_colour
from nova_data.town.world.town import ActorBox

__all__ = ["RANGE_IMAGE_SHAPE", "WaymoCamera", "WaymoRig"]

RANGE_IMAGE_SHAPE = (64, 2650)
TOP_INCLINATION_DEG = (-17.6, 2.5)
TOP_YAW_RAD = math.radians(148.0)
TOP_TRANSLATION = (1.43, 0.0, 2.184)
FRONT_TRANSLATION = (1.54, -0.02, 2.12)
FRONT_FOCAL_PX = 2055.0
TOP_RANGE_M = 75.0
# OpenCV camera axes expressed in the Waymo camera frame (x fwd, y left, z up).
WAYMO_FROM_OPENCV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# The other four cameras: CameraName, translation (m, vehicle frame), yaw (rad, left +),
# height as a share of FRONT's (SIDE cameras are 1920x886). Typical values of the real
# rig (Waymo publishes each segment's own calibration; these are not one segment's).
SURROUND = (
    (2, (1.50, 0.10, 2.12), math.radians(45.0), 1.0),  # FRONT_LEFT
    (3, (1.50, -0.10, 2.12), math.radians(-45.0), 1.0),  # FRONT_RIGHT
    (4, (1.35, 0.12, 2.10), math.radians(90.0), 886 / 1280),  # SIDE_LEFT
    (5, (1.35, -0.12, 2.10), math.radians(-90.0), 886 / 1280),  # SIDE_RIGHT
)


@dataclass(frozen=True)
class WaymoCamera:
    """One camera: ``name`` (CameraName), ``size`` (w, h) px, ``K`` (3, 3) OpenCV pixel
    centres, ``intrinsic`` Waymo's f_u, f_v, c_u, c_v (corner origin), k1-k3, p1, p2 (all
    zero distortion), ``vehicle_from_camera`` (Waymo camera axes: x forward)."""

    name: int
    size: tuple[int, int]
    K: NDArray[np.float64]
    intrinsic: dict[str, float]
    vehicle_from_camera: SE3


def _camera(name: int, size: tuple[int, int], focal_px: float, pose: SE3) -> WaymoCamera:
    w, h = size
    intrinsic = {
        "f_u": focal_px,
        "f_v": focal_px,
        "c_u": w / 2.0,
        "c_v": h / 2.0,
        "k1": 0.0,
        "k2": 0.0,
        "p1": 0.0,
        "p2": 0.0,
        "k3": 0.0,
    }
    K = np.array([[focal_px, 0.0, w / 2.0 - 0.5], [0.0, focal_px, h / 2.0 - 0.5], [0.0, 0.0, 1.0]])
    return WaymoCamera(name, size, K, intrinsic, pose)


class WaymoRig:
    """Renders Waymo FRONT images and TOP range images, reusing a nuScenes rig's scene."""

    def __init__(
        self, base: SensorRig, image_size: tuple[int, int], cameras: str = "front"
    ) -> None:
        """``image_size``: FRONT's (w, h) px; ``cameras``: "front" or "all" (five)."""
        self.base = base
        self.image_size = image_size
        w, h = image_size
        f = FRONT_FOCAL_PX * w / 1920.0
        front = _camera(1, image_size, f, SE3(np.eye(3), np.array(FRONT_TRANSLATION)))
        self.intrinsic, self.K = front.intrinsic, front.K
        self.vehicle_from_camera = front.vehicle_from_camera
        # Every camera written, FRONT first, then by CameraName.
        self.cameras = [front]
        if cameras == "all":
            for name, t, yaw, h_share in SURROUND:
                pose = SE3.from_quaternion(quaternion_from_yaw(yaw), t)
                self.cameras.append(_camera(name, (w, round(h * h_share)), f, pose))
        self.vehicle_from_top = SE3.from_quaternion(
            quaternion_from_yaw(TOP_YAW_RAD), TOP_TRANSLATION
        )
        lo, hi = np.deg2rad(TOP_INCLINATION_DEG)
        self.inclinations = np.linspace(lo, hi, RANGE_IMAGE_SHAPE[0])  # ascending
        H, W = RANGE_IMAGE_SHAPE
        incl = self.inclinations[::-1][:, None]  # row 0 = highest beam
        az = ((W - np.arange(W) - 0.5) / W * 2.0 - 1.0) * np.pi - TOP_YAW_RAD
        az = np.broadcast_to(az[None, :], (H, W))
        self._dirs = np.stack(
            [
                np.cos(az) * np.cos(incl),
                np.sin(az) * np.cos(incl),
                np.broadcast_to(np.sin(incl), (H, W)),
            ],
            -1,
        ).reshape(-1, 3)

    def camera(
        self,
        world_from_vehicle: SE3,
        actors: list[ActorBox],
        t_s: float,
        camera: WaymoCamera | None = None,
    ) -> CameraImage:
        """The image of ``camera`` (default FRONT) at scene time ``t_s`` (s; the traffic
        lights' colours)."""
        camera = camera or self.cameras[0]
        opencv = SE3(WAYMO_FROM_OPENCV, np.zeros(3))
        boxes = self.base.static_boxes(t_s) + [
            RenderBox(a.center, a.size_lwh, a.yaw_rad, actor_colour(a.actor_id, a.kind), i)
            for i, a in enumerate(actors)
        ]
        pose = world_from_vehicle @ camera.vehicle_from_camera @ opencv
        return render_camera(camera.K, camera.size, pose, self.base.texture, boxes)

    def range_image(
        self, world_from_vehicle: SE3, actors: list[ActorBox]
    ) -> tuple[NDArray, NDArray]:
        """(64, 2650, 4) float32 range (m; -1 empty), intensity (0-1), elongation, NLZ (-1);
        and (64, 2650) int actor row per pixel (-1 none)."""
        pose = world_from_vehicle @ self.vehicle_from_top
        hits, boxes = self.base.cast(pose, self._dirs, actors, TOP_RANGE_M)
        H, W = RANGE_IMAGE_SHAPE
        ok = np.isfinite(hits.range_m)
        ri = np.zeros((H * W, 4), np.float32)
        ri[:, 0] = np.where(ok, hits.range_m, -1.0)
        ri[:, 1] = np.where(ok, hits.intensity / 255.0, 0.0)
        ri[:, 3] = -1.0
        actor = np.where(hits.box >= 0, boxes.ids[np.maximum(hits.box, 0)], -1)
        return ri.reshape(H, W, 4), actor.reshape(H, W)
