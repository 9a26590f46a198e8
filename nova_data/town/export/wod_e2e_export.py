"""Write synthetic drives in WOD-E2E's format: shuffled TFRecord shards of ``E2EDFrame``.

``<out>/<prefix>.tfrecord-NNNNN-of-NNNNN`` per split (prefixes as the release names them:
``training_202504031202_202504151040``, ``val_202504211843``, ``test_202504211836-202504220845``)
and, for validation, ``val_sequence_name_to_scenario_cluster.json``. Per frame (10 Hz):
eight camera JPEGs at the release's sizes times ``image_scale`` (FRONT, FRONT_LEFT,
FRONT_RIGHT, SIDE_LEFT, SIDE_RIGHT 972x1079; REAR_LEFT, REAR_RIGHT 972x587; REAR 972x551)
with their calibrations, 16 past states (-3.75..0 s: x, y, velocity, acceleration in the
frame's ego frame), 20 future states (0.25..5 s, training and validation), and the routing
intent of the ego's route (:mod:`nova_data.features.route_goal`, looked up ahead of the
turn as the release's intents are). Validation rates one frame per sequence: the expert's
own future (score 10) and two perturbed plans scored by the published rule against it
(:mod:`nova_data.features.rater_feedback`); its other frames hold three placeholders
(score -1, no points), as the release does.

The release's traps are options of :class:`E2ETraps`, on by default: frames shuffled over
the shards, ``timestamp_micros`` 0, calibrations in another order than the images,
calibrations that change within a sequence, frame indices that do not start at 0, a short
rated trajectory, sequences of differing length, a validation sequence without a rated
frame and one with two.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from nova_data.features.goals import GoalConfig
from nova_data.features.rater_feedback import frame_rfs, normalize_rated
from nova_data.features.route_goal import route_turns
from nova_data.formats.protobuf_wire import Message
from nova_data.formats.tfrecord import read_records, write_records
from nova_data.geometry import SE3, quaternion_from_yaw
from nova_data.town.config import TownConfig
from nova_data.town.export.atomic_dir import (
    finish_output,
    map_scenes_resumable,
    start_output,
    town_output_key,
)
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.render.waymo_sensors import FRONT_TRANSLATION, WaymoCamera, WaymoRig, _camera
from nova_data.town.world.drive import record_drive
from nova_data.town.world.town import Town, World

__all__ = ["E2E_CAMERAS", "SHARD_PREFIX", "E2ETraps", "export_wod_e2e", "sequence_id"]

# CameraName, (width, height) in the release, yaw (rad, left +), translation (m).
E2E_CAMERAS = (
    (1, (972, 1079), 0.0, FRONT_TRANSLATION),
    (2, (972, 1079), math.radians(45.0), (1.50, 0.10, 2.12)),
    (3, (972, 1079), math.radians(-45.0), (1.50, -0.10, 2.12)),
    (4, (972, 1079), math.radians(90.0), (1.35, 0.12, 2.10)),
    (5, (972, 1079), math.radians(-90.0), (1.35, -0.12, 2.10)),
    (6, (972, 587), math.radians(135.0), (0.20, 0.40, 2.05)),
    (7, (972, 551), math.pi, (-0.70, 0.0, 2.05)),
    (8, (972, 587), math.radians(-135.0), (0.20, -0.40, 2.05)),
)
FOCAL_PX = 1030.0  # at the release's sizes (a typical value, not one segment's)
SHARD_PREFIX = {
    "training": "training_202504031202_202504151040",
    "validation": "val_202504211843",
    "testing": "test_202504211836-202504220845",
}
CLUSTERS = ("Intersections", "Construction", "Pedestrian", "Cyclist", "Cut_ins", "Others")
PAST, FUTURE = 16, 20
DT_STATE, DT_FRAME = 0.25, 0.1
LEAD_S = 4.0  # drive before the first frame: its past states
TAIL_S = 5.2  # drive after the last frame: its future states


@dataclass(frozen=True)
class E2ETraps:
    """What of the release's known problems the export reproduces (all on by default)."""

    shuffle: bool = True  # frames of a sequence scattered over the shards in random order
    zero_timestamps: bool = True  # timestamp_micros 0 on every frame
    calibration_order: bool = True  # calibrations listed in another order than the images
    changing_calibrations: bool = True  # FRONT's focal length changes within a sequence
    index_offset: bool = True  # frame indices start past 0
    short_rated: bool = True  # one rated trajectory of 11 points
    rated_count_off: bool = True  # sequence 1 (of every 4) has no rated frame, sequence 2 two
    differing_lengths: bool = True  # sequences of different frame counts


def sequence_id(seed: int, index: int) -> str:
    """A 32-hex sequence id, fixed by seed and sequence number."""
    rng = np.random.default_rng([seed, index, 0xE2E])
    return "".join(f"{int(v):02x}" for v in rng.integers(0, 256, 16))


def export_wod_e2e(
    out_dir: Path,
    config: TownConfig,
    seed: int,
    scenes: int,
    *,
    split: str = "validation",
    shards: int = 2,
    image_scale: float = 0.25,
    traps: E2ETraps | None = None,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Synthesise ``scenes`` sequences of the town of ``seed`` into ``out_dir`` as
    ``shards`` WOD-E2E shards of ``split`` (training | validation | testing); atomic, and a
    killed run resumes."""
    traps = traps or E2ETraps()
    if split not in SHARD_PREFIX:
        raise ValueError(f"split: {split!r} is not one of {list(SHARD_PREFIX)}")
    out_dir = Path(out_dir)
    key = town_output_key(
        "wod-e2e",
        config,
        seed,
        scenes,
        split=split,
        shards=shards,
        image_scale=image_scale,
        traps=asdict(traps),
    )
    tmp = start_output(out_dir, scenes, key)
    args = (config, seed, tmp, split, image_scale, traps)
    names = []
    for i, name in enumerate(
        map_scenes_resumable(tmp, _setup, args, _sequence_job, scenes, workers)
    ):
        names.append(name)
        if progress is not None:
            progress(i + 1)
    _write_shards(tmp, names, split, shards, seed, traps)
    return finish_output(tmp, out_dir)


def _setup(config, seed, root, split, image_scale, traps) -> dict:
    town = Town.generate(config, seed)
    base = SensorRig(town, paint_ground(town.layout, town.network), config)
    return {
        "town": town,
        "rig": WaymoRig(base, (64, 64), "front"),
        "config": config,
        "root": root,
        "split": split,
        "seed": seed,
        "scale": image_scale,
        "traps": traps,
    }


def _cameras(scale: float, focal_gain: float = 1.0) -> list[WaymoCamera]:
    out = []
    for name, (w, h), yaw, t in E2E_CAMERAS:
        size = (max(16, round(w * scale)), max(16, round(h * scale)))
        f = FOCAL_PX * scale * (focal_gain if name == 1 else 1.0)
        out.append(_camera(name, size, f, SE3.from_quaternion(quaternion_from_yaw(yaw), t)))
    return out


def _sequence_job(ctx: dict, i: int) -> str:
    config, traps = ctx["config"], ctx["traps"]
    seq = sequence_id(ctx["seed"], i)
    duration = config.scene_duration_s
    if traps.differing_lengths:
        duration = max(1.0, duration - 0.7 * (i % 3))
    log = record_drive(World(ctx["town"], scene_seed=i), LEAD_S + duration + TAIL_S)
    n = max(2, round(duration / DT_FRAME))
    offset = 8 + 3 * i if traps.index_offset else 0
    rated_at: set[int] = {n - 3} if ctx["split"] == "validation" else set()
    if rated_at and traps.rated_count_off and i % 4 in (1, 2):
        rated_at = set() if i % 4 == 1 else {n - 3, n - 8}
    goal = GoalConfig()
    turns = route_turns(log.route_xy, goal.turn_angle_deg, goal.turn_window_m)
    records, s_prev = [], 0.0
    for k in range(n):
        t = LEAD_S + k * DT_FRAME
        x, y, yaw = log.ego_state(t)[:3]
        s_prev = _station(turns.path_xy, turns.arclength_m, (x, y), s_prev)
        intent = turns.at(
            s_prev,
            (x, y),
            yaw,
            0.0,
            intent_horizon_m=goal.intent_horizon_m,
            command_lateral_m=goal.command_lateral_m,
        ).intent
        gain = 1.0 + 0.002 * (k % 5) if traps.changing_calibrations else 1.0
        cameras = _cameras(ctx["scale"], gain)
        pose = log.world_from_ego(t)
        actors = log.boxes(t)
        jpegs = []
        for cam in cameras:
            img = ctx["rig"].camera(pose, actors, t, cam)
            _, enc = cv2.imencode(".jpg", img.rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
            jpegs.append(enc.tobytes())
        past, future = _states(log, t)
        frame = _frame_message(
            f"{seq}-{offset + k}",
            0 if traps.zero_timestamps else round((offset + k) * DT_FRAME * 1e6),
            cameras,
            jpegs,
            traps.calibration_order,
        )
        msg = Message().message(1, frame)
        if ctx["split"] != "testing":
            msg.message(5, _trajectory(future[:, :2], z=np.zeros(FUTURE)))
        msg.message(6, _trajectory(past[:, :2], vel=past[:, 2:4], acc=past[:, 4:6]))
        msg.int(7, intent)
        if ctx["split"] == "validation":
            for xy, score in _preferences(future, past, k in rated_at, traps.short_rated):
                entry = Message() if xy is None else _trajectory(xy)
                msg.message(8, entry.float(8, score))
        records.append(msg.serialize())
    (ctx["root"] / "sequences").mkdir(exist_ok=True)
    write_records(ctx["root"] / "sequences" / f"{seq}.tfrecord", records)
    return seq


def _station(path: np.ndarray, s: np.ndarray, xy, s_prev: float) -> float:
    """The route arc length nearest ``xy`` within 30 m ahead of / 5 m behind ``s_prev``."""
    near = np.flatnonzero((s >= s_prev - 5.0) & (s <= s_prev + 30.0))
    if not len(near):
        near = np.arange(len(s))
    d = np.hypot(path[near, 0] - xy[0], path[near, 1] - xy[1])
    return float(s[near[int(np.argmin(d))]])


def _states(log, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(16, 6) past x, y, vx, vy, ax, ay and (20, 2) future x, y in the ego frame at ``t``."""
    x0, y0, yaw0 = log.ego_state(t)[:3]
    c, s = math.cos(yaw0), math.sin(yaw0)

    def local(px, py):
        dx, dy = px - x0, py - y0
        return c * dx + s * dy, -s * dx + c * dy

    past = np.zeros((PAST, 6))
    for j in range(PAST):
        tj = t - DT_STATE * (PAST - 1 - j)
        x, y, yaw, v, _, a, _ = log.ego_state(tj)
        lx, ly = local(x, y)
        rel = yaw - yaw0
        past[j] = (
            lx,
            ly,
            v * math.cos(rel),
            v * math.sin(rel),
            a * math.cos(rel),
            a * math.sin(rel),
        )
    past[-1, :2] = 0.0
    future = np.zeros((FUTURE, 2))
    for j in range(FUTURE):
        x, y = log.ego_state(t + DT_STATE * (j + 1))[:2]
        future[j] = local(x, y)
    return past, future


def _trajectory(xy, *, z=None, vel=None, acc=None) -> Message:
    m = Message()
    for field, values in ((1, xy[:, 0]), (2, xy[:, 1])):
        m.bytes(field, np.asarray(values, "<f4").tobytes())
    if z is not None:
        m.bytes(3, np.asarray(z, "<f4").tobytes())
    if vel is not None:
        m.bytes(4, np.asarray(vel[:, 0], "<f4").tobytes()).bytes(
            5, np.asarray(vel[:, 1], "<f4").tobytes()
        )
    if acc is not None:
        m.bytes(6, np.asarray(acc[:, 0], "<f4").tobytes()).bytes(
            7, np.asarray(acc[:, 1], "<f4").tobytes()
        )
    return m


def _preferences(future: np.ndarray, past: np.ndarray, rated: bool, short: bool) -> list:
    """(points (n, 2) or None, score) of the frame's preference entries."""
    if not rated:
        return [(None, -1.0)] * 3  # placeholders: a score of -1 and no points
    speed = math.hypot(past[-1, 2], past[-1, 3])
    lateral = np.stack([np.zeros(FUTURE), np.linspace(0.15, 3.0, FUTURE)], axis=1)
    drift = future + lateral  # drifts left, 3 m off at 5 s
    stop = np.repeat(future[:1] * 0.5, FUTURE, axis=0)  # stops within the first step
    ref_xy, ref_s, _ = normalize_rated([future], [10.0])
    out = [(future, 10.0)]
    for k, plan in enumerate((drift, stop)):
        score = round(frame_rfs(plan, ref_xy, ref_s, speed)[0], 3)
        out.append((plan[:11] if (short and k == 1) else plan, score))
    return out


def _frame_message(name: str, ts: int, cameras, jpegs, reorder: bool) -> Message:
    context = Message().string(1, name)
    order = list(reversed(cameras)) if reorder else cameras
    for cam in order:
        w, h = cam.size
        i = cam.intrinsic
        cal = Message().int(1, cam.name)
        for key in ("f_u", "f_v", "c_u", "c_v", "k1", "k2", "p1", "p2", "k3"):
            cal.double(2, float(i[key]))  # protoc's proto2 form: one fixed64 per value
        extrinsic = Message()
        for v in cam.vehicle_from_camera.matrix.ravel():
            extrinsic.double(1, float(v))
        cal.message(3, extrinsic).int(4, w).int(5, h).int(6, 5)
        context.message(2, cal)
    frame = Message().message(1, context).int(2, ts)
    for cam, jpeg in zip(cameras, jpegs):
        frame.message(4, Message().int(1, cam.name).bytes(2, jpeg))
    return frame


def _write_shards(root: Path, names: list[str], split: str, shards: int, seed: int, traps) -> None:
    """Every sequence's records, shuffled (or in order) over ``shards`` files."""
    prefix = SHARD_PREFIX[split]
    paths = [root / f"{prefix}.tfrecord-{k:05d}-of-{shards:05d}" for k in range(shards)]
    if not (root / "sequences").exists() and all(p.exists() for p in paths):
        return  # a resumed run that had written them
    records = []
    for name in names:
        records += list(read_records(root / "sequences" / f"{name}.tfrecord"))
    order = np.arange(len(records))
    if traps.shuffle:
        order = np.random.default_rng([seed, 0x5F]).permutation(len(records))
    for k, path in enumerate(paths):
        write_records(path, [records[j] for j in order[k::shards]])
    if split == "validation":
        clusters = {
            n: {"scenario_cluster": CLUSTERS[i % len(CLUSTERS)]} for i, n in enumerate(names)
        }
        (root / "val_sequence_name_to_scenario_cluster.json").write_text(
            json.dumps(clusters, indent=1, sort_keys=True)
        )
    for name in names:
        (root / "sequences" / f"{name}.tfrecord").unlink()
    (root / "sequences").rmdir()
