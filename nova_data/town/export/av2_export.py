"""Write synthetic drives as Argoverse 2 Sensor logs (``nova-data synth --format av2``).

``<out>/sensor/<split>/<log_id>/`` as the dataset has it: ``city_SE3_egovehicle.feather``
(a pose at every sensor timestamp and every 10 ms between), ``calibration/`` (the nine
cameras' and both LiDARs' real calibration of an AV2 log, the intrinsics scaled to the
written size), ``sensors/lidar/<ns>.feather`` at 10 Hz (both units merged, ego frame,
float16 xyz), ``sensors/cameras/<camera>/<ns>.jpg`` at 20 Hz (ring_front_center, or all
nine cameras with ``TownConfig.cameras = "all"``; each fires as the LiDAR passes its
view, :mod:`nova_data.town.render.av2_sensors`), ``annotations.feather`` (cuboids of the
actors the sweep hits, not in the test split) and ``map/`` (:mod:`.av2_map`, city PIT).
Timestamps are nanoseconds on AV2's clock (about 3.16e17).
"""

from __future__ import annotations

import json
import math
import uuid
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather

from nova_data.geometry import SE3
from nova_data.town.config import TownConfig
from nova_data.town.export.atomic_dir import export_scenes, town_output_key
from nova_data.town.export.av2_map import map_archive, write_ground_height
from nova_data.town.render.av2_sensors import AV2_CAMERAS, AV2_LIDARS, AV2Rig
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.world.drive import DriveLog, record_drive
from nova_data.town.world.town import Town, World

__all__ = ["AV2_CITY", "BASE_TIMESTAMP_NS", "export_av2", "log_id"]

AV2_CITY = "PIT"
BASE_TIMESTAMP_NS = 315966265259836000  # the clock of the real validation snippet
CATEGORY = {"car": "REGULAR_VEHICLE", "parked_car": "REGULAR_VEHICLE", "pedestrian": "PEDESTRIAN"}
POSE_STEP_S = 0.01
_POSE = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")


def export_av2(
    out_dir: Path,
    config: TownConfig,
    seed: int,
    scenes: int,
    *,
    split: str = "val",
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Synthesise ``scenes`` logs of the town of ``seed`` into ``out_dir`` (atomic; a
    killed run is resumed by the same call, town.export.atomic_dir)."""
    key = town_output_key("av2", config, seed, scenes, split=split)
    args = (config, seed, split)
    return export_scenes(Path(out_dir), key, scenes, _setup, args, _log_job, workers, progress)


def _setup(config: TownConfig, seed: int, split: str, root: Path) -> dict:
    town = Town.generate(config, seed)
    base = SensorRig(town, paint_ground(town.layout, town.network), config)
    return {
        "town": town,
        "rig": AV2Rig(base, config.av2_image_size, config.cameras),
        "archive": json.dumps(map_archive(town)),
        "config": config,
        "root": root,
        "split": split,
        "seed": seed,
    }


def log_id(seed: int, index: int) -> str:
    """The log's UUID (version 4 layout), fixed by the seed and the log's index."""
    rng = np.random.default_rng([seed, index, 0xA2])
    return str(uuid.UUID(bytes=rng.bytes(16), version=4))


def _log_job(ctx: dict, i: int) -> str:
    config = ctx["config"]
    name = log_id(ctx["seed"], i)
    drive = record_drive(World(ctx["town"], scene_seed=i), config.scene_duration_s + 0.2)
    log_dir = ctx["root"] / "sensor" / ctx["split"] / name
    start_ns = BASE_TIMESTAMP_NS + i * 3_600_000_000_000
    _write_log(log_dir, name, drive, ctx, start_ns)
    return name


def _ns(start_ns: int, t_s: float) -> int:
    return start_ns + round(t_s * 1e9)


def _pose_columns(poses: list[SE3]) -> dict[str, list[float]]:
    q = np.array([p.quaternion for p in poses]).reshape(-1, 4)
    t = np.array([p.translation for p in poses]).reshape(-1, 3)
    return dict(zip(_POSE, [*q.T.tolist(), *t.T.tolist()]))


def _write_feather(path: Path, columns: dict[str, pa.Array]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    feather.write_feather(pa.table(columns), path, compression="lz4")


def _write_log(log_dir: Path, name: str, drive: DriveLog, ctx: dict, start_ns: int) -> None:
    rig: AV2Rig = ctx["rig"]
    n = max(1, round(drive.t_s[-1] * 10.0) - 2)
    sweep_t = [0.1 + k * 0.1 for k in range(n)]
    end = sweep_t[-1] + 0.05
    camera_t = {
        c.name: [t for t in np.arange(c.offset_s, end, 0.05) if t >= 0.05] for c in rig.cameras
    }
    stamps = {_ns(start_ns, t): t for t in np.arange(0.05, end, POSE_STEP_S)}
    for t in [*sweep_t, *(t for ts in camera_t.values() for t in ts)]:
        stamps[_ns(start_ns, t)] = t
    pose_ns = sorted(stamps)
    poses = [drive.world_from_ego(stamps[ns]) for ns in pose_ns]
    _write_feather(
        log_dir / "city_SE3_egovehicle.feather",
        {"timestamp_ns": pa.array(pose_ns, pa.int64()), **_pose_columns(poses)},
    )
    _write_calibration(log_dir / "calibration", rig)
    for cam in rig.cameras:
        folder = log_dir / "sensors" / "cameras" / cam.name
        folder.mkdir(parents=True, exist_ok=True)
        for t in camera_t[cam.name]:
            img = rig.image(drive.world_from_ego(t), drive.boxes(t), t, cam)
            _, jpeg = cv2.imencode(".jpg", img.rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])
            (folder / f"{_ns(start_ns, t)}.jpg").write_bytes(jpeg.tobytes())
    rows: list[dict] = []
    for t in sweep_t:
        pose, actors = drive.world_from_ego(t), drive.boxes(t)
        sweep = rig.sweep(pose, actors)
        _write_feather(
            log_dir / "sensors" / "lidar" / f"{_ns(start_ns, t)}.feather",
            {
                "x": pa.array(sweep["xyz"][:, 0].astype(np.float16)),
                "y": pa.array(sweep["xyz"][:, 1].astype(np.float16)),
                "z": pa.array(sweep["xyz"][:, 2].astype(np.float16)),
                "intensity": pa.array(sweep["intensity"], pa.uint8()),
                "laser_number": pa.array(sweep["laser_number"], pa.uint8()),
                "offset_ns": pa.array(sweep["offset_ns"], pa.int32()),
            },
        )
        rows += _cuboids(_ns(start_ns, t), pose, actors, sweep["actor"])
    if ctx["split"] != "test":
        _write_annotations(log_dir / "annotations.feather", rows)
    map_dir = log_dir / "map"
    map_dir.mkdir(parents=True, exist_ok=True)
    (map_dir / f"log_map_archive_{name}____{AV2_CITY}_city_0.json").write_text(ctx["archive"])
    write_ground_height(ctx["town"], map_dir, name, AV2_CITY)


def _write_calibration(folder: Path, rig: AV2Rig) -> None:
    names = [*AV2_CAMERAS, *AV2_LIDARS]
    poses = [rig.calibrated[n].ego_from_camera for n in AV2_CAMERAS]
    poses += [rig.lidars[n] for n in AV2_LIDARS]
    _write_feather(
        folder / "egovehicle_SE3_sensor.feather",
        {"sensor_name": pa.array(names, pa.string()), **_pose_columns(poses)},
    )
    cams = [rig.calibrated[n] for n in AV2_CAMERAS]
    _write_feather(
        folder / "intrinsics.feather",
        {
            "sensor_name": pa.array([c.name for c in cams], pa.string()),
            "fx_px": pa.array([c.K[0, 0] for c in cams], pa.float64()),
            "fy_px": pa.array([c.K[1, 1] for c in cams], pa.float64()),
            "cx_px": pa.array([c.K[0, 2] for c in cams], pa.float64()),
            "cy_px": pa.array([c.K[1, 2] for c in cams], pa.float64()),
            # The town's lenses have no distortion (the released AV2 images have none).
            **{k: pa.array([0.0] * len(cams), pa.float64()) for k in ("k1", "k2", "k3")},
            "height_px": pa.array([c.size[1] for c in cams], pa.uint16()),
            "width_px": pa.array([c.size[0] for c in cams], pa.uint16()),
        },
    )


def _cuboids(ts_ns: int, pose: SE3, actors, actor_of_point: np.ndarray) -> list[dict]:
    """Cuboid rows (ego frame at the sweep) of the actors with at least one return."""
    counts = np.bincount(actor_of_point[actor_of_point >= 0], minlength=len(actors))
    inv = pose.inverse()
    out = []
    for k, a in enumerate(actors):
        if counts[k] == 0:
            continue
        yaw = math.remainder(a.yaw_rad - pose.yaw_rad, 2 * math.pi)
        out.append(
            {
                "timestamp_ns": ts_ns,
                "track_uuid": str(uuid.uuid5(uuid.NAMESPACE_OID, a.actor_id)),
                "category": CATEGORY[a.kind],
                "size": a.size_lwh,
                "q": (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)),
                "t": inv.apply(np.array([a.center]))[0],
                "points": int(counts[k]),
            }
        )
    return out


def _write_annotations(path: Path, rows: list[dict]) -> None:
    cols: dict[str, pa.Array] = {
        "timestamp_ns": pa.array([r["timestamp_ns"] for r in rows], pa.int64()),
        "track_uuid": pa.array([r["track_uuid"] for r in rows], pa.string()),
        "category": pa.array([r["category"] for r in rows], pa.string()),
    }
    for i, key in enumerate(("length_m", "width_m", "height_m")):
        cols[key] = pa.array([float(r["size"][i]) for r in rows], pa.float64())
    for i, key in enumerate(("qw", "qx", "qy", "qz")):
        cols[key] = pa.array([float(r["q"][i]) for r in rows], pa.float64())
    for i, key in enumerate(("tx_m", "ty_m", "tz_m")):
        cols[key] = pa.array([float(r["t"][i]) for r in rows], pa.float64())
    cols["num_interior_pts"] = pa.array([r["points"] for r in rows], pa.int64())
    _write_feather(path, cols)
