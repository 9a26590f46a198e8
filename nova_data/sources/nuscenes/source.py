"""nuScenes source: a dataroot's scenes as :class:`nova_data.log_objects.Scene` objects.

Reads the 13 tables (indexed, see :mod:`tables`), the map expansion and, when present,
the CAN bus expansion, without the devkit. One scene at a time is materialised: its key
frames (CAM_FRONT, or the camera asked for, and LIDAR_TOP, each with the ego pose at its
own timestamp), the full-rate LIDAR_TOP ego path, annotations and CAN signals aligned by
nearest utime.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from nova_data.errors import ConfigError, SourceError
from nova_data.geometry import SE3
from nova_data.log_objects import (
    AgentBox,
    CameraFrame,
    EgoPose,
    Frame,
    LidarSweep,
    PoseTrack,
    Scene,
    VectorMap,
)
from nova_data.plausibility import (
    MAX_SPEED_MPS,
    check_ego_track,
    check_pose_near_track,
    check_sweep_sizes,
)
from nova_data.sources.nuscenes.can import load_can
from nova_data.sources.nuscenes.map_cache import cached_vector_map
from nova_data.sources.nuscenes.splits import OFFICIAL_ROLE, official_split
from nova_data.sources.nuscenes.tables import NuScenesTables
from nova_data.sources.protocol import select_scenes
from nova_data.storage.cache_dir import cache_root
from nova_data.storage.confine import inside, plain_name

__all__ = ["NUSCENES_EGO_DIMENSIONS_M", "NUSCENES_WHEELBASE_M", "NuScenesSource", "read_pcd_bin"]

log = logging.getLogger(__name__)
NUSCENES_WHEELBASE_M = 2.588  # Renault Zoe
# Renault Zoe (the manufacturer's figures): length, width without mirrors, rear overhang.
NUSCENES_EGO_DIMENSIONS_M = (4.084, 1.730, 0.657)
CAMERA, LIDAR = "CAM_FRONT", "LIDAR_TOP"
CAMERA_CHANNELS = (
    "CAM_FRONT",
    "CAM_FRONT_LEFT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_BACK_RIGHT",
)


def read_pcd_bin(path: Path) -> np.ndarray:
    """(N, 5) float32 x, y, z, intensity, ring of a nuScenes ``.pcd.bin`` file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SourceError(f"{path}: LiDAR file is missing") from None
    if len(raw) == 0 or len(raw) % 20:
        raise SourceError(
            f"{path}: {len(raw)} bytes is not a whole number of 5-float points (truncated?)"
        )
    return np.frombuffer(raw, dtype="<f4").reshape(-1, 5).astype(np.float32)


def _pose(rec: dict, name: str) -> SE3:
    try:
        q = np.asarray(rec["rotation"], dtype=np.float64)
        t = np.asarray(rec["translation"], dtype=np.float64)
    except (TypeError, ValueError):
        raise SourceError(f"{name}: rotation / translation are not lists of numbers") from None
    if q.shape != (4,) or t.shape != (3,):
        raise SourceError(f"{name}: rotation {q.shape} / translation {t.shape}: need 4 / 3 numbers")
    if not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise SourceError(f"{name}: rotation {rec['rotation']} is not a unit quaternion")
    return SE3.from_quaternion(q, t, name=name)


class NuScenesSource:
    """Scenes of ``<dataroot>/<version>``. ``scenes()`` lists names; ``load(name)`` builds one."""

    def __init__(
        self,
        dataroot: Path,
        version: str = "v1.0-trainval",
        *,
        dataset: str = "nuscenes",
        camera: str = CAMERA,
        index_cache: Path | None = None,
        index_fingerprint: str = "quick",
        max_speed_mps: float = MAX_SPEED_MPS,
        index_verified: dict[str, list[int]] | None = None,
        ego_dimensions_m: tuple[float, float, float] = NUSCENES_EGO_DIMENSIONS_M,
    ) -> None:
        """``dataset`` labels the records: nuscenes, or synthetic for the town's export;
        ``ego_dimensions_m``: the ego box (length, width, rear overhang, m), which nuScenes
        tables have no field for (default: the Renault Zoe of nuScenes);
        ``camera``: the camera channel records use (CAM_FRONT, or any of the other five);
        ``index_cache`` / ``index_fingerprint``: where the table index and the parsed map
        expansions are cached and how their files are recognised (:class:`NuScenesTables`,
        :mod:`nova_data.sources.nuscenes.map_cache`); ``max_speed_mps``: the fastest
        ego step between poses that is not a glitch (:mod:`nova_data.plausibility`);
        ``index_verified``: :attr:`index_stamps` of the same source opened by the build's
        driver, so that a worker does not hash the index's files again."""
        self.max_speed_mps = max_speed_mps
        if camera not in CAMERA_CHANNELS:
            raise ConfigError(f"camera: {camera!r} is not a nuScenes camera {CAMERA_CHANNELS}")
        self.camera = camera
        self.dataset = dataset
        self.ego_dimensions_m = tuple(ego_dimensions_m)
        self.dataroot = Path(dataroot)
        self.version = version
        self._cache = (cache_root(index_cache), index_fingerprint)
        self.tables = NuScenesTables(
            self.dataroot,
            version,
            index_cache=index_cache,
            fingerprint=index_fingerprint,
            index_verified=index_verified,
        )
        self._by_name = {r["name"]: r for r in self.tables.small["scene"].values()}
        self._maps: dict[str, VectorMap | None] = {}

    @property
    def index_stamps(self) -> dict[str, list[int]]:
        """The table index's files as this process verified them (``file_stamp`` each)."""
        return self.tables.index.stamps

    def handoff(self) -> dict[str, list[int]]:
        """What the workers' copies take from the driver's: :attr:`index_stamps`, so that a
        worker checks the index's files are the ones the driver hashed instead of hashing
        them again (``index_verified``)."""
        return self.index_stamps

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        """Scene names in name order: all, a list of names, or the lines of a split file."""
        return select_scenes(self._by_name, select, self.tables.folder, "scene")

    def log_of(self, name: str) -> dict:
        scene = self._by_name[name]
        return self.tables.get("log", scene["log_token"], referrer=f"scene {name}")

    def official_split(self, name: str) -> tuple[str, str] | None:
        """The split of the official list that names scene ``name`` for this version
        (mini_train / mini_val in v1.0-mini, train / val / test otherwise), or None."""
        listed = official_split(name, self.version)
        return None if listed is None else (OFFICIAL_ROLE[listed], f"official:{listed}")

    def vector_map(self, location: str) -> VectorMap | None:
        if location not in self._maps:
            name = plain_name(location, what="log location", error=SourceError)
            path = self.dataroot / "maps" / "expansion" / f"{name}.json"
            self._maps[location] = cached_vector_map(path, *self._cache) if path.is_file() else None
            if self._maps[location] is None:
                log.warning("%s: no map expansion; records will have map_available = false", path)
        return self._maps[location]

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        """The scene ``name`` with its key frames; errors name the file or token.

        ``sweeps``: also accumulate up to this many preceding LIDAR_TOP sweeps into each key
        frame's point cloud, motion-compensated into the key sweep's LiDAR frame.
        """
        try:
            return self._load(name, with_map, sweeps)
        except (TypeError, ValueError, IndexError, AttributeError) as exc:
            # A field of the wrong type in some record (a string where numbers belong):
            # named by the scene, the chain of errors keeps where it was read.
            raise SourceError(
                f"{self.tables.folder}: scene {name}: a record field has the wrong type or "
                f"shape ({type(exc).__name__}: {exc})"
            ) from exc

    def _samples(self, name: str) -> list[dict]:
        """The scene's samples in time order."""
        if name not in self._by_name:
            raise SourceError(f"{self.tables.folder}: no scene named {name!r}")
        t, samples, token = self.tables, [], self._by_name[name]["first_sample_token"]
        while token:
            sample = t.get("sample", token, referrer=f"scene {name}")
            samples.append(sample)
            token = sample["next"]
        return samples

    def source_files(self, name: str) -> list[Path]:
        """The files scene ``name``'s records are made from: its key frames' camera and
        LIDAR_TOP files, its CAN bus files and its location's map expansion (the tables
        are recognised by the index's fingerprints instead)."""
        files = []
        for sample in self._samples(name):
            rows = self.tables.sample_data_of(sample["token"], channels=(LIDAR, self.camera))
            files += [self._file(self._key(rows, ch, sample)) for ch in (self.camera, LIDAR)]
        scene_name = plain_name(name, what="scene name", error=SourceError)
        files += sorted((self.dataroot / "can_bus").glob(f"{scene_name}_*.json"))
        location = plain_name(self.log_of(name)["location"], what="log location", error=SourceError)
        expansion = self.dataroot / "maps" / "expansion" / f"{location}.json"
        return files + ([expansion] if expansion.is_file() else [])

    def _load(self, name: str, with_map: bool, sweeps: int) -> Scene:
        t = self.tables
        log_rec = self.log_of(name)
        samples = self._samples(name)
        can = load_can(
            self.dataroot / "can_bus", plain_name(name, what="scene name", error=SourceError)
        )
        track_rows, frames, key_counts = [], [], []
        for index, sample in enumerate(samples):
            rows = t.sample_data_of(sample["token"], channels=(LIDAR, self.camera))
            for r in rows:
                if t.channel_of_calib.get(r["calibrated_sensor_token"]) == LIDAR:
                    track_rows.append(r)
            cam = self._key(rows, self.camera, sample)
            lidar = self._key(rows, LIDAR, sample)
            frame, key_points = self._frame(index, sample, cam, lidar, can, sweeps)
            frames.append(frame)
            key_counts.append(key_points)
        check_sweep_sizes(key_counts, [str(f.lidar.source_path) for f in frames])
        track_rows.sort(key=lambda r: r["timestamp"])
        poses = [
            t.get("ego_pose", r["ego_pose_token"], referrer=f"sample_data {r['token']}")
            for r in track_rows
        ]
        track_t = np.array([p["timestamp"] for p in poses], np.int64)
        track_xyz = np.array([p["translation"] for p in poses], np.float64)
        where = f"{t.folder / 'ego_pose.json'} (scene {name})"
        tokens = [p["token"] for p in poses]
        check_ego_track(track_t, track_xyz, tokens, where, self.max_speed_mps)
        for f in frames:  # the cameras' own ego poses, at their own times
            ego = f.camera.ego_pose
            xyz = ego.world_from_ego.translation
            check_pose_near_track(
                ego.timestamp_us,
                xyz,
                track_t,
                track_xyz,
                f"of {f.camera.token}",
                where,
                self.max_speed_mps,
            )
        track = PoseTrack(
            track_t,
            track_xyz,
            np.array([_pose(p, f"ego_pose {p['token']}").yaw_rad for p in poses]),
        )
        location = log_rec["location"]
        return Scene(
            self.dataset,
            log_rec["logfile"],
            name,
            location,
            tuple(frames),
            track,
            self.vector_map(location) if with_map else None,
            NUSCENES_WHEELBASE_M,
            self.ego_dimensions_m,
            self.dataroot,
        )

    def _key(self, rows: list[dict], channel: str, sample: dict) -> dict:
        for r in rows:
            if (
                r["is_key_frame"]
                and self.tables.channel_of_calib.get(r["calibrated_sensor_token"]) == channel
            ):
                return r
        raise SourceError(f"sample {sample['token']}: no key-frame {channel} sample_data")

    def _file(self, sd: dict) -> Path:
        """The file a sample_data row names, inside the dataroot (a ``../`` or absolute
        filename is a SourceError naming the row: nothing outside is read)."""
        return inside(
            self.dataroot,
            sd["filename"],
            what=f"sample_data {sd['token']} filename",
            error=SourceError,
            root_name="the dataroot",
            links=False,
        )

    def _ego(self, sd: dict) -> EgoPose:
        rec = self.tables.get(
            "ego_pose", sd["ego_pose_token"], referrer=f"sample_data {sd['token']}"
        )
        return EgoPose(int(rec["timestamp"]), _pose(rec, f"ego_pose {rec['token']}"))

    def _accumulate(
        self, key_sd: dict, key_points: np.ndarray, world_from_key: SE3, count: int
    ) -> np.ndarray:
        """Key points plus up to ``count`` earlier sweeps, each moved into the key LiDAR frame."""
        t, parts, sd = self.tables, [key_points], key_sd
        key_from_world = world_from_key.inverse()
        for _ in range(count):
            if not sd["prev"]:
                break
            sd = t.get("sample_data", sd["prev"], referrer=f"sample_data {sd['token']}")
            cal = t.get(
                "calibrated_sensor",
                sd["calibrated_sensor_token"],
                referrer=f"sample_data {sd['token']}",
            )
            world_from_sweep = self._ego(sd).world_from_ego @ _pose(
                cal, f"calibrated_sensor {cal['token']}"
            )
            pts = read_pcd_bin(self._file(sd)).copy()
            pts[:, :3] = (key_from_world @ world_from_sweep).apply(pts[:, :3].astype(np.float64))
            parts.append(pts)
        return np.concatenate(parts).astype(np.float32)

    def _frame(
        self, index: int, sample: dict, cam_sd: dict, lidar_sd: dict, can, sweeps: int = 0
    ) -> tuple[Frame, int]:
        """The key frame of ``sample`` and how many points its own LiDAR sweep holds."""
        t = self.tables
        cam_cal = t.get(
            "calibrated_sensor",
            cam_sd["calibrated_sensor_token"],
            referrer=f"sample_data {cam_sd['token']}",
        )
        lid_cal = t.get(
            "calibrated_sensor",
            lidar_sd["calibrated_sensor_token"],
            referrer=f"sample_data {lidar_sd['token']}",
        )
        camera = CameraFrame(
            self.camera,
            int(cam_sd["timestamp"]),
            np.array(cam_cal["camera_intrinsic"], np.float64),
            int(cam_sd["width"]),
            int(cam_sd["height"]),
            _pose(cam_cal, f"calibrated_sensor {cam_cal['token']}"),
            self._ego(cam_sd),
            image_path=self._file(cam_sd),
            token=cam_sd["token"],
        )
        lidar_path = self._file(lidar_sd)
        points = read_pcd_bin(lidar_path)
        key_points = len(points)
        if sweeps:
            lidar_ego = self._ego(lidar_sd).world_from_ego
            world_from_key = lidar_ego @ _pose(lid_cal, f"calibrated_sensor {lid_cal['token']}")
            points = self._accumulate(lidar_sd, points, world_from_key, sweeps)
        lidar = LidarSweep(
            LIDAR,
            int(lidar_sd["timestamp"]),
            points,
            _pose(lid_cal, f"calibrated_sensor {lid_cal['token']}"),
            self._ego(lidar_sd),
            source_path=lidar_path,
        )
        agents = tuple(self._agent(a) for a in t.annotations_of(sample["token"]))
        can_state = can.at(int(sample["timestamp"])) if can is not None else None
        frame = Frame(
            index,
            int(sample["timestamp"]),
            sample["token"],
            lidar.ego_pose,
            camera,
            lidar,
            agents,
            can_state,
        )
        return frame, key_points

    def _agent(self, ann: dict) -> AgentBox:
        t = self.tables
        inst = t.get(
            "instance", ann["instance_token"], referrer=f"sample_annotation {ann['token']}"
        )
        cat = t.get("category", inst["category_token"], referrer=f"instance {inst['token']}")
        pose = _pose(ann, f"sample_annotation {ann['token']}")
        width, length, height = ann["size"]
        return AgentBox(
            ann["instance_token"],
            cat["name"],
            np.array(ann["translation"], np.float64),
            np.array([length, width, height], np.float64),
            pose.yaw_rad,
            self._velocity(ann),
        )

    def _velocity(self, ann: dict) -> np.ndarray:
        """World-frame (vx, vy) m/s from the neighbouring annotations (as the devkit does)."""
        t = self.tables
        via = f"sample_annotation {ann['token']}"
        prev = t.get("sample_annotation", ann["prev"], referrer=via) if ann["prev"] else ann
        nxt = t.get("sample_annotation", ann["next"], referrer=via) if ann["next"] else ann
        if prev is nxt:
            return np.zeros(2)
        t0 = t.get("sample", prev["sample_token"])["timestamp"]
        t1 = t.get("sample", nxt["sample_token"])["timestamp"]
        dt = (t1 - t0) / 1e6
        if dt <= 0:
            return np.zeros(2)
        return (np.array(nxt["translation"][:2]) - np.array(prev["translation"][:2])) / dt
