"""Sensor rig of the ego: where the camera and LiDAR sit and what they see at a time.

Uses the real nuScenes CAM_FRONT / LIDAR_TOP calibration of the configured location, so
the synthetic logs carry real extrinsics and intrinsics. Frames: ego (x forward, y left,
z up, rear axle on the ground); camera OpenCV; nuScenes LiDAR x right, y forward, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.geometry import SE3, quaternion_from_yaw
from nova_data.town.config import TownConfig
from nova_data.town.render.camera_render import CameraImage, RenderBox, render_camera
from nova_data.town.render.lidar_render import BoxSet, RayHits, cast_rays, nuscenes_beam_directions
from nova_data.town.render.surround import SURROUND
from nova_data.town.render.texture import GroundTexture
from nova_data.town.world.drive import actor_colour
from nova_data.town.world.signals import (
    HOUSING_LWH,
    HOUSING_RGB,
    LAMP_RGB,
    PLATE_LWH,
    light_phase,
    signal_heads,
)
from nova_data.town.world.town import ActorBox, Town

__all__ = ["LidarScan", "SensorRig"]

NUSCENES_LIDAR_RANGE_M = 70.0
BUILDING_RGB = ((150, 140, 130), (170, 160, 150), (120, 118, 125), (160, 120, 100))
SIGNAL_INSTANCE = 200000  # render ids of signal housings and plates (buildings: 100000 + i)


@dataclass(frozen=True)
class LidarScan:
    """points_lidar (N, 5) float32: x, y, z (LiDAR frame, m), intensity 0-255, ring 0-31;
    actor_index (N,) int: row in the actor list per point (-1 ground/building)."""

    points_lidar: NDArray[np.float32]
    actor_index: NDArray[np.int64]


def _scaled_intrinsics(fx: float, cx: float, cy: float, sx: float, sy: float) -> np.ndarray:
    """(3, 3) K of a 1600x900 calibration (fx = fy, principal point px) for an image
    scaled by ``sx`` / ``sy`` (pixel centres scale about the image corner)."""
    return np.array(
        [
            [fx * sx, 0.0, (cx + 0.5) * sx - 0.5],
            [0.0, fx * sy, (cy + 0.5) * sy - 0.5],
            [0.0, 0.0, 1.0],
        ]
    )


class SensorRig:
    """Renders the front camera and the roof LiDAR of the ego for a :class:`Town`."""

    def __init__(self, town: Town, texture: GroundTexture, config: TownConfig) -> None:
        spec = config.spec
        self.town = town
        self.texture = texture
        self.image_size = config.image_size
        sx = config.image_size[0] / 1600.0
        sy = config.image_size[1] / 900.0
        # Real CAM_FRONT intrinsics, scaled if a smaller image is asked for.
        self.K = _scaled_intrinsics(spec.cam_fx, spec.cam_cx, spec.cam_cy, sx, sy)
        self.ego_from_camera = SE3.from_quaternion(spec.cam_rotation_wxyz, spec.cam_translation)
        # channel -> (K, ego_from_camera) of every camera the config writes.
        self.cameras = {"CAM_FRONT": (self.K, self.ego_from_camera)}
        if config.cameras == "all":
            for channel, cal in SURROUND.items():
                K = _scaled_intrinsics(cal.fx, cal.cx, cal.cy, sx, sy)
                pose = SE3.from_quaternion(cal.rotation_wxyz, cal.translation)
                self.cameras[channel] = (K, pose)
        # LIDAR_TOP is mounted yawed -90 deg: its x points right, y forward.
        self.ego_from_lidar = SE3.from_quaternion(
            quaternion_from_yaw(-np.pi / 2), spec.lidar_translation
        )
        self._beam_dirs, self._rings = nuscenes_beam_directions()
        b = town.layout.buildings
        self._building_boxes = [
            RenderBox(x.center, x.size_lwh, x.yaw_rad, BUILDING_RGB[i % 4], 100000 + i)
            for i, x in enumerate(b)
        ]
        self.signal_heads = signal_heads(town.network)
        # What the LiDAR hits besides the actors: the buildings and the signal housings
        # (each lamp plate, 6 cm proud of its housing's face, is left out: a return from
        # the front lands at most 6 cm behind the plate).
        centers = [x.center for x in b] + [h.center for h in self.signal_heads]
        sizes = [x.size_lwh for x in b] + [HOUSING_LWH] * len(self.signal_heads)
        yaws = [x.yaw_rad for x in b] + [h.yaw_rad for h in self.signal_heads]
        intensity = [25.0] * len(b) + [30.0] * len(self.signal_heads)
        self._static = BoxSet(
            np.array(centers, np.float64).reshape(-1, 3),
            np.array(sizes, np.float64).reshape(-1, 3) / 2,
            np.array(yaws, np.float64),
            np.array(intensity, np.float64),
            np.full(len(centers), -1, np.int64),
        )

    def static_boxes(self, t_s: float) -> list[RenderBox]:
        """The buildings, then each signal head's housing and lamp plate in the colour its
        light shows at scene time ``t_s`` (s, the town's clock: :func:`light_phase`)."""
        boxes = list(self._building_boxes)
        for k, head in enumerate(self.signal_heads):
            state = light_phase(self.town.network, head.line_id, t_s)[0]
            boxes.append(
                RenderBox(
                    head.center, HOUSING_LWH, head.yaw_rad, HOUSING_RGB, SIGNAL_INSTANCE + 2 * k
                )
            )
            boxes.append(
                RenderBox(
                    head.plate_center(),
                    PLATE_LWH,
                    head.yaw_rad,
                    LAMP_RGB[state],
                    SIGNAL_INSTANCE + 2 * k + 1,
                )
            )
        return boxes

    def camera(
        self, world_from_ego: SE3, actors: list[ActorBox], t_s: float, channel: str = "CAM_FRONT"
    ) -> CameraImage:
        """A camera's image (``channel``, one of ``self.cameras``), exact depth and
        per-pixel actor index (row in ``actors``) at scene time ``t_s`` (s; it sets the
        colours the traffic lights show)."""
        K, ego_from_camera = self.cameras[channel]
        boxes = self.static_boxes(t_s) + [
            RenderBox(a.center, a.size_lwh, a.yaw_rad, actor_colour(a.actor_id, a.kind), i)
            for i, a in enumerate(actors)
        ]
        return render_camera(
            K, self.image_size, world_from_ego @ ego_from_camera, self.texture, boxes
        )

    def actor_boxset(self, actors: list[ActorBox]) -> BoxSet:
        """The buildings and signal housings, then ``actors``, as one :class:`BoxSet` (ids =
        actor row, or -1 for the static boxes)."""
        inten = {"car": 40.0, "parked_car": 40.0, "pedestrian": 15.0}
        return BoxSet(
            np.concatenate(
                [self._static.centers, np.array([a.center for a in actors]).reshape(-1, 3)]
            ),
            np.concatenate(
                [
                    self._static.half_sizes,
                    np.array([a.size_lwh for a in actors]).reshape(-1, 3) / 2,
                ]
            ),
            np.concatenate([self._static.yaws, np.array([a.yaw_rad for a in actors])]),
            np.concatenate([self._static.intensity, [inten.get(a.kind, 30.0) for a in actors]]),
            np.concatenate([self._static.ids, np.arange(len(actors))]),
        )

    def cast(
        self,
        world_from_sensor: SE3,
        dirs_sensor: NDArray[np.float64],
        actors: list[ActorBox],
        max_range_m: float,
    ) -> tuple[RayHits, BoxSet]:
        boxes = self.actor_boxset(actors)
        hits = cast_rays(
            world_from_sensor.translation,
            dirs_sensor @ world_from_sensor.rotation.T,
            boxes,
            self.texture,
            max_range_m,
        )
        return hits, boxes

    def lidar(self, world_from_ego: SE3, actors: list[ActorBox]) -> LidarScan:
        """A 32-beam LIDAR_TOP sweep: returning points only, in the LiDAR frame."""
        world_from_lidar = world_from_ego @ self.ego_from_lidar
        hits, boxes = self.cast(world_from_lidar, self._beam_dirs, actors, NUSCENES_LIDAR_RANGE_M)
        keep = np.isfinite(hits.range_m)
        pts = world_from_lidar.inverse().apply(hits.points_world[keep])
        cols = np.column_stack([pts, hits.intensity[keep], self._rings[keep]]).astype(np.float32)
        box_row = hits.box[keep]
        actor = np.where(box_row >= 0, boxes.ids[np.maximum(box_row, 0)], -1)
        return LidarScan(cols, actor)
