"""Argoverse 2 Sensor source: one log at a time as a :class:`Scene`.

Key frames are the LiDAR sweeps (10 Hz) that have an image of the chosen ring camera
within 25 ms, the nearest one (av2's ``SynchronizationDB`` rule; a sweep without one is
left out and counted in the log). Per key frame: that image with the ego pose logged at
its own timestamp (AV2 logs a pose at every sensor time; none is interpolated), the
sweep (both LiDARs, already in the ego frame at the sweep's time: ``ego_from_lidar`` is
the identity and the depth projection moves the points to the image's pose as av2's
``project_ego_to_img_motion_compensated`` does), the cuboids of that sweep as world-frame
agents (velocity from the track's neighbouring sweeps), and the log's map archive. AV2
has no CAN bus: steering and speed come from the poses (Ford Fusion Hybrid, wheelbase
2.85 m).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from functools import partial
from pathlib import Path

import numpy as np

from nova_data.errors import ConfigError, SourceError
from nova_data.geometry import SE3
from nova_data.geometry.quaternion import yaw_from_rotation
from nova_data.log_objects import (
    AgentBox,
    CameraFrame,
    Deferred,
    EgoPose,
    Frame,
    LidarSweep,
    PoseTrack,
    Scene,
)
from nova_data.plausibility import MAX_SPEED_MPS, check_ego_track
from nova_data.sources.av2.layout import AV2Log, find_logs
from nova_data.sources.av2.lidar import read_sweep
from nova_data.sources.av2.tables import (
    Cuboids,
    read_annotations,
    read_calibration,
    read_intrinsics,
    read_poses,
)
from nova_data.sources.av2.vector_map import read_vector_map
from nova_data.sources.protocol import select_scenes

__all__ = [
    "AV2_CATEGORY",
    "AV2_EGO_DIMENSIONS_M",
    "AV2_WHEELBASE_M",
    "IMAGE_MATCH_NS",
    "RING_CAMERAS",
    "AV2Source",
]

log = logging.getLogger(__name__)

AV2_WHEELBASE_M = 2.85  # Ford Fusion Hybrid, the Argo fleet's car
# Length and width without mirrors (the manufacturer's); the rear overhang is half of
# length minus wheelbase (the origin of AV2's ego frame is not published).
AV2_EGO_DIMENSIONS_M = (4.871, 1.852, 1.01)
IMAGE_MATCH_NS = 25_000_000  # av2's SynchronizationDB: nearest image within 25 ms of a sweep
RING_CAMERAS = (
    "ring_front_center",
    "ring_front_left",
    "ring_front_right",
    "ring_side_left",
    "ring_side_right",
    "ring_rear_left",
    "ring_rear_right",
)
# AV2's 30 annotation categories in our (nuScenes) taxonomy.
AV2_CATEGORY = {
    "ANIMAL": "animal",
    "ARTICULATED_BUS": "vehicle.bus.bendy",
    "BICYCLE": "vehicle.bicycle",
    "BICYCLIST": "vehicle.bicycle",
    "BOLLARD": "movable_object.barrier",
    "BOX_TRUCK": "vehicle.truck",
    "BUS": "vehicle.bus.rigid",
    "CONSTRUCTION_BARREL": "movable_object.barrier",
    "CONSTRUCTION_CONE": "movable_object.trafficcone",
    "DOG": "animal",
    "LARGE_VEHICLE": "vehicle.truck",
    "MESSAGE_BOARD_TRAILER": "vehicle.trailer",
    "MOBILE_PEDESTRIAN_CROSSING_SIGN": "movable_object.pushable_pullable",
    "MOTORCYCLE": "vehicle.motorcycle",
    "MOTORCYCLIST": "vehicle.motorcycle",
    "OFFICIAL_SIGNALER": "human.pedestrian.police_officer",
    "PEDESTRIAN": "human.pedestrian.adult",
    "RAILED_VEHICLE": "vehicle.tram",
    "REGULAR_VEHICLE": "vehicle.car",
    "SCHOOL_BUS": "vehicle.bus.rigid",
    "SIGN": "static_object.sign",
    "STOP_SIGN": "static_object.sign",
    "STROLLER": "human.pedestrian.stroller",
    "TRAFFIC_LIGHT_TRAILER": "vehicle.trailer",
    "TRUCK": "vehicle.truck",
    "TRUCK_CAB": "vehicle.truck",
    "VEHICULAR_TRAILER": "vehicle.trailer",
    "WHEELCHAIR": "human.pedestrian.wheelchair",
    "WHEELED_DEVICE": "human.pedestrian.personal_mobility",
    "WHEELED_RIDER": "human.pedestrian.personal_mobility",
}


def _us(ns: int) -> int:
    return int(ns) // 1000


class AV2Source:
    """The logs under an Argoverse 2 Sensor root (:func:`find_logs`); ``camera``: the ring
    camera records use; ``max_speed_mps``: the fastest ego step between key frames that
    is not a pose glitch (:mod:`nova_data.plausibility`)."""

    dataset = "av2"
    version = None

    def __init__(
        self,
        root: Path,
        *,
        camera: str = "ring_front_center",
        max_speed_mps: float = MAX_SPEED_MPS,
    ) -> None:
        if camera not in RING_CAMERAS:
            raise ConfigError(f"camera: {camera!r} is not an AV2 ring camera ({RING_CAMERAS})")
        self.root = Path(root)
        self.camera = camera
        self.max_speed_mps = max_speed_mps
        self.logs = {x.log_id: x for x in find_logs(self.root)}

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        return select_scenes(self.logs, select, self.root, "log")

    def log_of(self, name: str) -> dict:
        return {"logfile": name, "split": self.logs[name].split}

    def official_split(self, name: str) -> tuple[str, str] | None:
        """The log's split folder (train, val, test) is its split."""
        split = self.logs[name].split
        return split, f"av2:{split}"

    def source_files(self, name: str) -> list[Path]:
        """The log's tables, map archive and the sweeps and images its key frames read."""
        av2_log = self.logs[name]
        pairs = self._pairs(av2_log)
        files = [av2_log.path / "city_SE3_egovehicle.feather", *_calibration_files(av2_log)]
        if (av2_log.path / "annotations.feather").is_file():
            files.append(av2_log.path / "annotations.feather")
        files.append(av2_log.require_map())
        for sweep_ns, image_ns in pairs:
            files += [av2_log.sweep_path(sweep_ns), self._image_path(av2_log, image_ns)]
        return files

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        if sweeps:
            raise SourceError("sweeps: AV2 sweeps are the 10 Hz key frames; none is accumulated")
        av2_log = self.logs[name]
        map_path = av2_log.require_map()
        poses = read_poses(av2_log.path / "city_SE3_egovehicle.feather")
        camera = self._camera_template(av2_log)
        cuboids = _read_cuboids(av2_log)
        pairs = self._pairs(av2_log)
        if not pairs:
            raise SourceError(
                f"{av2_log.path}: no LiDAR sweep has a {self.camera} image within "
                f"{IMAGE_MATCH_NS / 1e6:g} ms"
            )
        agents = _agents(cuboids, poses, [s for s, _ in pairs]) if cuboids is not None else {}
        frames = []
        for index, (sweep_ns, image_ns) in enumerate(pairs):
            ego = EgoPose(_us(sweep_ns), poses.at(sweep_ns))
            image_pose = EgoPose(_us(image_ns), poses.at(image_ns))
            cam = CameraFrame(
                self.camera,
                _us(image_ns),
                camera.intrinsics,
                camera.width_px,
                camera.height_px,
                camera.ego_from_camera,
                image_pose,
                image_path=self._image_path(av2_log, image_ns),
                token=f"{name} {self.camera} {image_ns}",
            )
            path = av2_log.sweep_path(sweep_ns)
            lidar = LidarSweep(
                "lidar",
                _us(sweep_ns),
                Deferred(partial(_sweep_points, path), f"{path}"),
                SE3.identity(),
                ego,
                source_path=path,
            )
            frames.append(
                Frame(
                    index,
                    _us(sweep_ns),
                    f"{name}/{sweep_ns}",
                    ego,
                    cam,
                    lidar,
                    agents.get(sweep_ns, ()),
                    agents_labelled=cuboids is not None,
                )
            )
        times = np.array([f.timestamp_us for f in frames], np.int64)
        xyz = np.array([f.ego_pose.world_from_ego.translation for f in frames])
        names = [f"sweep {s}" for s, _ in pairs]
        check_ego_track(times, xyz, names, str(poses.path), self.max_speed_mps)
        vmap = read_vector_map(map_path, av2_log.city) if with_map else None
        return Scene(
            self.dataset,
            name,
            name,
            av2_log.city,
            tuple(frames),
            _track(poses),
            vmap,
            AV2_WHEELBASE_M,
            AV2_EGO_DIMENSIONS_M,
            self.root,
        )

    def _pairs(self, av2_log: AV2Log) -> list[tuple[int, int]]:
        """(sweep ns, image ns) of every sweep with an image of the camera within 25 ms,
        the nearest (the earlier one on a tie)."""
        sweeps = av2_log.sweep_times_ns()
        images = av2_log.camera_times_ns(self.camera)
        if not len(images):
            raise SourceError(f"{av2_log.path}: no sensors/cameras/{self.camera} images")
        pairs = []
        for s in sweeps:
            i = int(np.searchsorted(images, s))
            near = [j for j in (i - 1, i) if 0 <= j < len(images)]
            j = min(near, key=lambda k: (abs(int(images[k]) - int(s)), k))
            if abs(int(images[j]) - int(s)) <= IMAGE_MATCH_NS:
                pairs.append((int(s), int(images[j])))
        if len(pairs) < len(sweeps):
            log.info(
                "%s: %d of %d sweeps have no %s image within 25 ms and are left out",
                av2_log.path,
                len(sweeps) - len(pairs),
                len(sweeps),
                self.camera,
            )
        return pairs

    def _image_path(self, av2_log: AV2Log, image_ns: int) -> Path:
        return av2_log.path / "sensors" / "cameras" / self.camera / f"{image_ns}.jpg"

    def _camera_template(self, av2_log: AV2Log) -> CameraFrame:
        """The camera's calibration (pose and image unset)."""
        extrinsics_path, intrinsics_path = _calibration_files(av2_log)
        extrinsics = read_calibration(extrinsics_path)
        intrinsics = read_intrinsics(intrinsics_path)
        for path, table in ((extrinsics_path, extrinsics), (intrinsics_path, intrinsics)):
            if self.camera not in table:
                raise SourceError(f"{path}: no {self.camera} row (has {sorted(table)})")
        k = intrinsics[self.camera]
        return CameraFrame(
            self.camera,
            0,
            k.matrix,
            k.width_px,
            k.height_px,
            extrinsics[self.camera],
            EgoPose(0, SE3.identity()),
            image_jpeg=b"",
            token=f"{av2_log.log_id} {self.camera}",
        )


def _calibration_files(av2_log: AV2Log) -> tuple[Path, Path]:
    folder = av2_log.path / "calibration"
    return folder / "egovehicle_SE3_sensor.feather", folder / "intrinsics.feather"


def _read_cuboids(av2_log: AV2Log) -> Cuboids | None:
    """The log's cuboids; None for a log without annotations (the test split)."""
    path = av2_log.path / "annotations.feather"
    return read_annotations(path) if path.is_file() else None


def _sweep_points(path: Path) -> np.ndarray:
    """(N, 4) float32 x, y, z (ego frame at the sweep, m) and intensity of a sweep."""
    sweep = read_sweep(path)
    return np.column_stack([sweep.xyz, sweep.intensity]).astype(np.float32)


def _agents(cuboids: Cuboids, poses, sweeps: list[int]) -> dict[int, tuple[AgentBox, ...]]:
    """Sweep ns -> the cuboids annotated at it in the world frame, each with its velocity
    from the same track's centres at the neighbouring annotated sweeps (zero alone)."""
    wanted = set(sweeps)
    centre_world: dict[int, np.ndarray] = {}
    yaw_world: dict[int, float] = {}
    track: dict[str, list[tuple[int, int]]] = {}
    for row in np.flatnonzero(np.isin(cuboids.timestamps_ns, list(wanted))):
        ns = int(cuboids.timestamps_ns[row])
        pose = poses.at(ns)
        centre_world[row] = pose.apply(cuboids.centres[row][None])[0]
        yaw_world[row] = yaw_from_rotation(pose.rotation @ cuboids.rotations[row])
        track.setdefault(str(cuboids.track_ids[row]), []).append((ns, int(row)))
    velocity: dict[int, np.ndarray] = {}
    for rows in track.values():
        rows.sort()
        for k, (_, row) in enumerate(rows):
            a, b = rows[max(k - 1, 0)], rows[min(k + 1, len(rows) - 1)]
            dt = (b[0] - a[0]) / 1e9
            v = (centre_world[b[1]] - centre_world[a[1]])[:2] / dt if dt > 0 else np.zeros(2)
            velocity[row] = v
    out: dict[int, list[AgentBox]] = {}
    for row in sorted(centre_world):
        category = str(cuboids.categories[row])
        if category not in AV2_CATEGORY:
            raise SourceError(f"{cuboids.path}: cuboid row {row}: unknown category {category!r}")
        out.setdefault(int(cuboids.timestamps_ns[row]), []).append(
            AgentBox(
                str(cuboids.track_ids[row]),
                AV2_CATEGORY[category],
                centre_world[row],
                cuboids.sizes[row],
                yaw_world[row],
                velocity[row],
            )
        )
    return {ns: tuple(v) for ns, v in out.items()}


def _track(poses) -> PoseTrack:
    """The ego path at AV2's pose rate (about 200 Hz), one pose per microsecond."""
    us = poses.timestamps_ns // 1000
    keep = np.concatenate([[True], np.diff(us) > 0]) if len(us) else np.zeros(0, bool)
    yaw = np.array([yaw_from_rotation(r) for r in poses.rotations[keep]])
    return PoseTrack(us[keep], poses.translations[keep], np.unwrap(yaw) if len(yaw) else yaw)
