"""py123d source: one converted log at a time as a :class:`Scene`, read with pyarrow
(py123d itself is not imported: docs/sources-py123d.md says why).

Key frames are the log's sync rows (py123d's iterations: nuScenes' 2 Hz samples, AV2's
10 Hz sweeps) that have an ego state, the chosen camera and the merged LiDAR. Per key
frame: the ego pose (``imu_se3`` moved to the rear axle with the vehicle's
``rear_axle_to_imu_se3``), the camera image with its own pose (``camera_to_global_se3``,
so the ego pose at the image's time is that pose times the camera's mount inverted), the
LiDAR points with the sync row's ego pose, the box detections as world-frame agents. The
ego track is the log's ego states (one per sync row: py123d keeps no faster pose stream),
so speed, steering (no CAN bus is kept) and the future come from it.

Sensor files stored by path (py123d's default for nuScenes and AV2) are read from
``sensor_root`` (the dataset the log was converted from: py123d's ``NUSCENES_DATA_ROOT``,
``AV2_DATA_ROOT/sensor``); images stored as bytes are read from the log.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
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
from nova_data.sources.protocol import select_scenes
from nova_data.sources.py123d.arrow import ModalityFile, read_modality
from nova_data.sources.py123d.labels import category_of
from nova_data.sources.py123d.layout import Py123dLog, find_logs, record_split
from nova_data.sources.py123d.lights import light_ahead
from nova_data.sources.py123d.map import read_map

__all__ = ["Py123dSource", "pose_se3"]

LIDAR = "lidar.lidar_merged"
LIGHTS = "traffic_light_detections"


def pose_se3(values, name: str = "pose") -> SE3:
    """py123d's PoseSE3 [x, y, z, qw, qx, qy, qz] as an SE3 (maps the frame into its parent)."""
    v = np.asarray(values, np.float64)
    return SE3.from_quaternion(v[3:7], v[:3], name=name)


class Py123dSource:
    """The logs under a py123d data root; ``camera``: a camera modality id (``pcam_f0``,
    py123d's front camera) or the dataset's own camera name (``CAM_FRONT``);
    ``sensor_root``: where path-stored sensor files resolve (None: the data root)."""

    dataset = "py123d"

    def __init__(
        self,
        root: Path,
        *,
        camera: str = "pcam_f0",
        sensor_root: Path | None = None,
        max_speed_mps: float = MAX_SPEED_MPS,
    ) -> None:
        self.root = Path(root)
        self.camera = camera
        self.sensor_root = Path(sensor_root) if sensor_root is not None else self.root
        self.max_speed_mps = max_speed_mps
        found = find_logs(self.root)
        self.logs = {x.log_name: x for x in found}
        if len(self.logs) != len(found):
            raise SourceError(f"{self.root}: two logs share a name across splits")
        versions = sorted({x.version for x in self.logs.values() if x.version})
        self.version = ", ".join(versions) or None

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        return select_scenes(self.logs, select, self.root, "log")

    def log_of(self, name: str) -> dict:
        return {"logfile": name, "split": self.logs[name].split_name}

    def official_split(self, name: str) -> tuple[str, str] | None:
        """The log's py123d split (``nuscenes-mini_val`` -> val) as its split."""
        split_name = self.logs[name].split_name
        role = record_split(split_name)
        return None if role is None else (role, f"py123d:{split_name}")

    def source_files(self, name: str) -> list[Path]:
        """The log's Arrow files and its map file (sensor files by path are the original
        dataset's, listed by that dataset's own build)."""
        log = self.logs[name]
        files = sorted(log.path.glob("*.arrow"))
        return files + ([log.map_path] if log.map_path is not None else [])

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        if sweeps:
            raise SourceError("sweeps: a py123d log's merged LiDAR is read one sync row at a time")
        log = self.logs[name]
        if log.problem:
            raise SourceError(log.problem)
        files = _LogFiles(log, self._camera_key(log))
        vmap = None
        if with_map and log.map_path is not None:
            vmap = read_map(log.map_path, log.location or "")
        frames = []
        for i, t in enumerate(files.sync.ints("timestamp_us").tolist()):
            rows = {k: v[i] for k, v in files.rows.items()}
            if rows["ego_state_se3"] is None or rows[files.cam_key] is None or rows[LIDAR] is None:
                continue
            frame = self._frame(files, name, len(frames), t, rows)
            frames.append(_with_light(frame, files, rows, vmap))
        if not frames:
            raise SourceError(
                f"{log.path}: no sync row has an ego state, {files.cam_key} and {LIDAR}"
            )
        ego_path = files.ego.path
        track = _track(files.ego_ts, files.world_from_rear, ego_path)
        times = np.array([f.timestamp_us for f in frames], np.int64)
        xyz = np.array([f.ego_pose.world_from_ego.translation for f in frames])
        names = [f.token for f in frames]
        check_ego_track(times, xyz, names, str(ego_path), self.max_speed_mps)
        return Scene(
            self.dataset,
            name,
            name,
            log.location or "",
            tuple(frames),
            track,
            vmap,
            files.vehicle["wheelbase_m"],
            files.vehicle["dimensions_m"],
            self.root,
        )

    def _frame(self, files: _LogFiles, name: str, index: int, t: int, rows: dict) -> Frame:
        """The key frame of one sync row (``rows``: the row in each modality's file)."""
        e, c, p = rows["ego_state_se3"], rows[files.cam_key], rows[LIDAR]
        ego = EgoPose(int(files.ego_ts[e]), files.world_from_rear[e])
        meta = files.cam_meta
        world_from_cam = pose_se3(files.cam_pose[c], f"{files.camera.path} row {c}")
        image_pose = EgoPose(
            int(files.cam_ts[c]), world_from_cam @ meta["ego_from_camera"].inverse()
        )
        cam = CameraFrame(
            meta["name"],
            int(files.cam_ts[c]),
            meta["K"],
            meta["width"],
            meta["height"],
            meta["ego_from_camera"],
            image_pose,
            token=f"{name} {files.cam_key} row {c}",
            distortion=meta["distortion"],
            **self._image(files.camera, files.cam_data[c], c),
        )
        if isinstance(files.lidar_data[p], bytes):
            raise SourceError(
                f"{files.lidar.path}: row {p}: sweeps stored as bytes (py123d's binary store, "
                "laz / draco / ipc codecs) are not read; convert with lidar_store_option: path"
            )
        path = self._sensor_path(files.lidar_data[p], files.lidar, p)
        sweep = LidarSweep(
            "lidar_merged",
            ego.timestamp_us,
            Deferred(partial(_points, path), str(path)),
            files.ego_from_lidar if path.name.endswith(".pcd.bin") else SE3.identity(),
            ego,
            source_path=path,
        )
        b = rows["box_detections_se3"]
        agents = files.boxes[b] if files.boxes is not None and b is not None else ()
        labelled = files.boxes is not None
        return Frame(
            index,
            ego.timestamp_us,
            f"{name}/{t}",
            ego,
            cam,
            sweep,
            agents,
            agents_labelled=labelled,
        )

    def _camera_key(self, log: Py123dLog) -> str:
        """``camera.<id>`` of the asked camera (by id, or by the dataset's camera name)."""
        keys = sorted(p.name[: -len(".arrow")] for p in log.path.glob("camera.*.arrow"))
        if f"camera.{self.camera}" in keys:
            return f"camera.{self.camera}"
        for key in keys:
            if (
                ModalityFile(log.path / f"{key}.arrow", key).metadata.get("camera_name")
                == self.camera
            ):
                return key
        raise ConfigError(
            f"camera: {self.camera!r} is not a camera of {log.path} (has {[k[7:] for k in keys]})"
        )

    def _sensor_path(self, rel: str | None, f: ModalityFile, row: int) -> Path:
        if not isinstance(rel, str) or not rel:
            raise SourceError(f"{f.path}: row {row} holds no sensor file path")
        path = (self.sensor_root / rel).resolve()
        if not path.is_relative_to(self.sensor_root.resolve()):
            raise SourceError(f"{f.path}: row {row}: {rel!r} leaves the sensor root")
        return path

    def _image(self, camera: ModalityFile, data, row: int) -> dict:
        """The image as CameraFrame takes it: a path (py123d's "path" store) or bytes."""
        if isinstance(data, bytes):
            return {"image_jpeg": data}
        if isinstance(data, int):
            raise SourceError(f"{camera.path}: row {row}: mp4-stored cameras are not read")
        return {"image_path": self._sensor_path(data, camera, row)}


class _LogFiles:
    """What a log's scene is built from: its sync table and each modality's file, read
    once (the sensor files stay on disk until a frame is converted)."""

    def __init__(self, log: Py123dLog, cam_key: str) -> None:
        self.sync = read_modality(log.path, "sync")
        self.ego = read_modality(log.path, "ego_state_se3")
        self.vehicle = _vehicle(self.ego)
        rear_from_imu = self.vehicle["rear_axle_to_imu"].inverse()
        self.ego_ts = self.ego.ints("timestamp_us")
        mount = self.vehicle["rear_axle_to_imu"]
        self.world_from_rear = [pose_se3(v) @ mount for v in self.ego.floats("imu_se3", 7)]
        self.cam_key = cam_key
        self.camera = read_modality(log.path, cam_key)
        self.cam_meta = _camera_meta(self.camera, rear_from_imu)
        self.cam_ts = self.camera.ints("timestamp_us")
        self.cam_pose = self.camera.floats("camera_to_global_se3", 7)
        self.cam_data = self.camera.column("data").to_pylist()
        self.lidar = read_modality(log.path, LIDAR)
        self.ego_from_lidar = _lidar_mount(self.lidar, rear_from_imu)
        self.lidar_data = self.lidar.column("data").to_pylist()
        has_boxes = (log.path / "box_detections_se3.arrow").is_file()
        self.boxes = _boxes(log.path) if has_boxes else None
        keys = ("ego_state_se3", cam_key, LIDAR, "box_detections_se3", LIGHTS)
        self.rows = {k: _sync_rows(self.sync, k) for k in keys}
        has_lights = (log.path / f"{LIGHTS}.arrow").is_file()
        self.lights = _lights(log.path) if has_lights else None


def _lights(folder: Path) -> list[dict[str, int]]:
    """Per row of traffic_light_detections: lane id -> py123d status."""
    f = read_modality(folder, LIGHTS)
    lanes, status = f.column("lane_id").to_pylist(), f.column("status").to_pylist()
    out = []
    for row, (ids, states) in enumerate(zip(lanes, status)):
        if len(ids or ()) != len(states or ()):
            raise SourceError(
                f"{f.path}: row {row} has {len(ids or ())} lanes and {len(states or ())} states"
            )
        out.append({str(i): int(s) for i, s in zip(ids or (), states or ())})
    return out


def _with_light(frame: Frame, files: _LogFiles, rows: dict, vmap) -> Frame:
    """``frame`` with its light ahead when the log states lights and the map has lanes
    (none stated at this row: none); unchanged (None: not recorded) otherwise."""
    row = rows[LIGHTS]
    if files.lights is None or vmap is None or vmap.elements is None:
        return frame
    lights = files.lights[row] if row is not None else {}
    pose = frame.ego_pose.world_from_ego
    x, y = pose.translation[:2]
    state = light_ahead(vmap.elements, float(x), float(y), pose.yaw_rad, lights)
    return replace(frame, light_ahead=state)


def _sync_rows(sync: ModalityFile, key: str) -> list[int | None]:
    if key not in sync.table.column_names:
        return [None] * sync.rows
    return sync.table.column(key).to_pylist()


def _vehicle(ego: ModalityFile) -> dict:
    m = ego.metadata
    try:
        length, width, wheelbase = float(m["length"]), float(m["width"]), float(m["wheel_base"])
        centre = pose_se3(m["center_to_imu_se3"], "center_to_imu_se3")
        rear = pose_se3(m["rear_axle_to_imu_se3"], "rear_axle_to_imu_se3")
    except (KeyError, TypeError, ValueError) as exc:
        raise SourceError(f"{ego.path}: vehicle metadata incomplete ({exc!r})") from None
    # The box's rear lies half a length behind its centre; the ego origin is the rear axle.
    centre_ahead = float((rear.inverse() @ centre).translation[0])
    return {
        "rear_axle_to_imu": rear,
        "wheelbase_m": wheelbase,
        "dimensions_m": (length, width, max(0.0, length / 2 - centre_ahead)),
    }


def _camera_meta(camera: ModalityFile, rear_from_imu: SE3) -> dict:
    m = camera.metadata
    if m.get("camera_model") != "pinhole":
        raise SourceError(f"{camera.path}: camera model {m.get('camera_model')!r} is not pinhole")
    try:
        fx, fy, cx, cy, skew = (float(v) for v in m["intrinsics"])
        mount = pose_se3(m["camera_to_imu_se3"], "camera_to_imu_se3")
        dist = np.asarray(m.get("distortion") or np.zeros(5), np.float64)
        size = int(m["width"]), int(m["height"])
    except (KeyError, TypeError, ValueError) as exc:
        raise SourceError(f"{camera.path}: camera metadata incomplete ({exc!r})") from None
    return {
        "name": str(m.get("camera_name") or camera.key[7:]),
        "K": np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]),
        "width": size[0],
        "height": size[1],
        "ego_from_camera": rear_from_imu @ mount,
        "distortion": np.zeros(5) if m.get("is_undistorted") else dist,
    }


def _lidar_mount(lidar: ModalityFile, rear_from_imu: SE3) -> SE3:
    """ego_from_lidar of a merged LiDAR of one unit (the points of a path-stored sweep
    are in that unit's frame); identity when several are merged (AV2: ego frame)."""
    units = [v for v in lidar.metadata.values() if isinstance(v, dict)]
    if len(units) != 1:
        return SE3.identity()
    try:
        return rear_from_imu @ pose_se3(units[0]["lidar_to_imu_se3"], "lidar_to_imu_se3")
    except (KeyError, TypeError, ValueError) as exc:
        raise SourceError(f"{lidar.path}: LiDAR metadata incomplete ({exc!r})") from None


def _points(path: Path) -> np.ndarray:
    """(N, 4) float32 x, y, z, intensity of a path-stored sweep: a nuScenes ``.pcd.bin``
    (its LiDAR's frame) or an AV2 ``.feather`` (the ego frame)."""
    if path.name.endswith(".pcd.bin"):
        from nova_data.sources.nuscenes.source import read_pcd_bin

        return read_pcd_bin(path)[:, :4]
    if path.suffix == ".feather":
        from nova_data.sources.av2.lidar import read_sweep

        sweep = read_sweep(path)
        return np.column_stack([sweep.xyz, sweep.intensity]).astype(np.float32)
    raise SourceError(f"{path}: a LiDAR file of a kind not read (.pcd.bin, .feather)")


def _boxes(folder: Path) -> list[tuple[AgentBox, ...]]:
    """Per row of box_detections_se3: its boxes as world-frame agents."""
    f = read_modality(folder, "box_detections_se3")
    label_class = str(f.metadata.get("box_detection_label_class", ""))
    boxes = f.column("bounding_box_se3").to_pylist()
    tracks = f.column("track_token").to_pylist()
    labels = f.column("label").to_pylist()
    velocity = f.column("velocity_3d").to_pylist()
    out = []
    for row, (bb, tt, lab, vel) in enumerate(zip(boxes, tracks, labels, velocity)):
        agents = []
        for k, (b, token, label) in enumerate(zip(bb or (), tt or (), lab or ())):
            b = np.asarray(b, np.float64)
            if len(b) != 10 or not np.isfinite(b).all():
                raise SourceError(f"{f.path}: row {row} box {k} is not 10 finite numbers")
            rot = pose_se3(b[:7], f"{f.path} row {row} box {k}").rotation
            v = np.asarray((vel or [])[k] if vel and k < len(vel) else (0.0, 0.0, 0.0))
            agents.append(
                AgentBox(
                    str(token),
                    category_of(label_class, int(label), f"{f.path} row {row} box {k}"),
                    b[:3],
                    b[7:10],
                    yaw_from_rotation(rot),
                    v[:2] if np.isfinite(v[:2]).all() else np.zeros(2),
                )
            )
        out.append(tuple(agents))
    return out


def _track(ts: np.ndarray, poses: list[SE3], where: Path) -> PoseTrack:
    order = np.argsort(ts, kind="stable")
    if np.any(np.diff(ts[order]) <= 0):
        raise SourceError(f"{where}: two ego states at one time")
    xyz = np.array([poses[i].translation for i in order])
    yaw = np.unwrap([yaw_from_rotation(poses[i].rotation) for i in order])
    return PoseTrack(ts[order], xyz, np.asarray(yaw) if len(yaw) else np.zeros(0))
