"""One function from a :class:`Scene` and a :class:`RecordConfig` to validated records.

``scene_records`` is what build-shards and score call: it runs every feature stage on each
key frame (camera resize + JPEG, depth + tokens, map tile, goal prompt + ids, actions,
future, agents, occupancy, rationale) and checks each record against the contract.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nova_data.config.check import check_config
from nova_data.config.settings import setting
from nova_data.contract import MAP_VECTOR_CLASSES, check_record, load_contract
from nova_data.contract.image_headers import jpeg_size
from nova_data.errors import SourceError
from nova_data.features.context import RationaleTokenizer, agents_in_ego, occupancy, rationale_text
from nova_data.features.depth import (
    DepthConfig,
    complete_depth,
    depth_png16,
    depth_tokens,
    lidar_in_camera,
    project_sparse,
)
from nova_data.features.goals import (
    GoalConfig,
    GoalTokenizer,
    next_goal,
    path_arclength,
    render_goal,
)
from nova_data.features.map_raster import MapRasterConfig, SceneTiles
from nova_data.features.map_vectors import LINKS as VECTOR_LINKS
from nova_data.features.map_vectors import MapVectorConfig, empty_vectors, map_vectors
from nova_data.features.motion import (
    MotionConfig,
    future_trajectory,
    past_speeds,
    track_kinematics,
)
from nova_data.features.route_goal import RouteTurns, route_turns
from nova_data.geometry import SE3, intrinsics_after_resize
from nova_data.log_objects import Frame, PlanLabels, Scene
from nova_data.map_elements import MapElements
from nova_data.version import __version__

__all__ = [
    "RecordConfig",
    "iter_scene_records",
    "plan_columns",
    "scene_goal_route",
    "scene_records",
]


@dataclass(frozen=True)
class RecordConfig:
    """What every record of a build holds, section by section (``[record]``, ``[depth]``,
    ``[map]``, ``[goal]``, ``[motion]`` of a build's TOML), each setting declared with its
    bounds or choices (:mod:`nova_data.config.settings`)."""

    image_size: tuple[int, int] = setting(
        (224, 224), "Camera image (width, height), px.", low=1, high=8192, cli=None
    )
    jpeg_quality: int = setting(90, "Camera JPEG quality.", low=1, high=100, cli=None)
    depth: DepthConfig = setting(default_factory=DepthConfig, help="[depth]", cli=None)
    map: MapRasterConfig = setting(default_factory=MapRasterConfig, help="[map]", cli=None)
    goal: GoalConfig = setting(default_factory=GoalConfig, help="[goal]", cli=None)
    motion: MotionConfig = setting(default_factory=MotionConfig, help="[motion]", cli=None)
    # Optional (contract v5): left out of the config and its hash unless enabled, so a
    # build without vectors is the build it was before the family existed.
    map_vectors: MapVectorConfig = setting(
        default_factory=MapVectorConfig,
        help="[map_vectors]",
        cli=None,
        hashed=lambda value: value.enabled,
    )
    goal_k: int = setting(8, "Goal token ids per record.", low=1, cli=None)
    rationale_k: int = setting(16, "Rationale token ids per record.", low=1, cli=None)

    def __post_init__(self) -> None:
        check_config(self, "record.")  # types, finite numbers, declared bounds and choices

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain values (the optional families only when enabled)."""
        out = asdict(self)
        if not self.map_vectors.enabled:
            del out["map_vectors"]
        return out

    @property
    def contract_version(self) -> int:
        """The record contract the records follow: the oldest that holds what this config
        asks for (v5 for the vector-map columns, else v4)."""
        return 5 if self.map_vectors.enabled else 4

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> RecordConfig:
        """The inverse of :meth:`to_dict` (e.g. a manifest's ``config.record``)."""
        parts = {"depth": DepthConfig, "map": MapRasterConfig, "goal": GoalConfig}
        parts["motion"] = MotionConfig
        parts["map_vectors"] = MapVectorConfig

        def tuples(value: Any) -> Any:
            return tuple(value) if isinstance(value, list) else value

        raw = dict(raw)
        if isinstance(raw.get("depth"), dict) and "png_filter" not in raw["depth"]:
            # Written before the option existed: those depth PNGs are adaptive-filtered.
            raw["depth"] = {**raw["depth"], "png_filter": "adaptive"}
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in raw:
                continue
            value = raw[f.name]
            if f.name in parts:
                value = parts[f.name](**{k: tuples(v) for k, v in value.items()})
            kwargs[f.name] = tuples(value)
        return cls(**kwargs)

    @property
    def config_hash(self) -> str:
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def dims(self) -> dict[str, int]:
        return {
            "image_width": self.image_size[0],
            "image_height": self.image_size[1],
            "depth_width": self.depth.width,
            "depth_height": self.depth.height,
            "depth_grid": self.depth.grid,
            "map_size": self.map.size_px,
            "map_layers": len(self.map.layers),
            "occupancy_layers": 2,
            "goal_k": self.goal_k,
            "rationale_k": self.rationale_k,
            "future_steps": self.motion.future_steps,
            "past_steps": self.motion.past_steps,
            **(self._vector_dims() if self.map_vectors.enabled else {}),
        }

    def _vector_dims(self) -> dict[str, int]:
        return {
            "map_vec_elements": self.map_vectors.elements,
            "map_vec_points": self.map_vectors.points,
            "map_vec_links": VECTOR_LINKS,
            "map_vec_classes": len(MAP_VECTOR_CLASSES),
        }


def _pose7(pose: SE3) -> np.ndarray:
    return np.concatenate([pose.translation, pose.quaternion])


def camera_jpeg(frame: Frame, size_wh: tuple[int, int], quality: int) -> bytes:
    """JPEG bytes of the frame's camera image resized to ``size_wh`` (INTER_AREA).

    A JPEG file is decoded at the smallest DCT scale (1, 1/2, 1/4, 1/8) that still covers
    ``size_wh`` (the record keeps only the resized image), in BGR, OpenCV's own order, so
    decode, resize and encode copy nothing between them; a distorted camera (Waymo) is
    decoded at full size and undistorted to the same K first (records are pinhole).
    """
    cam = frame.camera
    if cam.image_rgb is not None:
        bgr = np.ascontiguousarray(np.asarray(cam.image_rgb)[..., ::-1])
    else:
        bgr = _decode_bgr(frame, size_wh)
    small = cv2.resize(bgr, size_wh, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise SourceError(f"{cam.channel} image of {cam.token}: JPEG encoding failed")
    return buf.tobytes()


def _decode_bgr(frame: Frame, target_wh: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 BGR of the frame's JPEG at the scale :func:`camera_jpeg` states."""
    cam = frame.camera
    where = cam.image_path if cam.image_path is not None else f"{cam.channel} image"
    try:
        data = Path(cam.image_path).read_bytes() if cam.image_jpeg is None else cam.load_jpeg()
        size = jpeg_size(data)[:2]
    except (OSError, ValueError):
        size = None
    if size is None:
        raise SourceError(f"{where}: missing or not a decodable image ({cam.token})")
    if size != (cam.width_px, cam.height_px):
        raise SourceError(
            f"{where}: image is {size[0]}x{size[1]}, the table says {cam.width_px}x{cam.height_px}"
        )
    scale = 1
    distorted = bool(np.any(cam.distortion))
    for s in (1,) if distorted else (2, 4, 8):  # undistortion needs the full-size image
        if -(-size[0] // s) >= target_wh[0] and -(-size[1] // s) >= target_wh[1]:
            scale = s
    flag = {
        1: cv2.IMREAD_COLOR,
        2: cv2.IMREAD_REDUCED_COLOR_2,
        4: cv2.IMREAD_REDUCED_COLOR_4,
        8: cv2.IMREAD_REDUCED_COLOR_8,
    }[scale]
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if bgr is None:
        raise SourceError(f"{where}: corrupt JPEG ({cam.token})")
    if distorted:
        bgr = cv2.undistort(bgr, cam.intrinsics, cam.distortion)
    return bgr


def frame_features(
    frame: Frame,
    cfg: RecordConfig,
    raster: SceneTiles | None,
    route: RouteTurns,
    s_ego_m: float,
    ahead_m: float,
    goal_tok: GoalTokenizer,
    *,
    elements: MapElements | None = None,
) -> dict[str, Any]:
    """The sensor, map, goal and context fields of one frame: the part of a record that
    build-shards and the closed-loop scorer compute the same way.

    ``route``: the episode route (the path the goal waypoints lie on, and its turns);
    ``s_ego_m``: the ego's arc length along it; ``ahead_m``: how far along the route the
    driving command looks (:mod:`nova_data.features.route_goal`). The prompt is in
    ``cfg.goal.mode`` and ``goal_tok`` is that mode's tokenizer. ``elements``: the map's
    vector elements, for the ``map_vec_*`` columns when ``cfg.map_vectors`` is enabled
    (None: the scene has no map, every row empty).
    """
    pose = frame.ego_pose.world_from_ego
    x, y, yaw = float(pose.translation[0]), float(pose.translation[1]), pose.yaw_rad
    cam = frame.camera
    jpeg = camera_jpeg(frame, cfg.image_size, cfg.jpeg_quality)
    K_small = intrinsics_after_resize(cam.intrinsics, (cam.width_px, cam.height_px), cfg.image_size)
    K_depth = intrinsics_after_resize(
        cam.intrinsics, (cam.width_px, cam.height_px), (cfg.depth.width, cfg.depth.height)
    )
    dense, valid, points_ego = _depth(frame, cfg, K_depth)
    tokens, coverage = depth_tokens(dense, valid, cfg.depth.grid)
    n = cfg.map.size_px
    tile = (
        raster.tile(x, y, yaw)
        if raster is not None
        else np.zeros((len(cfg.map.layers), n, n), bool)
    )
    goal = _goal(frame, cfg, route, s_ego_m, ahead_m, (x, y, yaw))
    prompt = render_goal(cfg.goal.mode, goal)
    agents = agents_in_ego(frame.agents, pose)
    return {
        "camera_jpeg": jpeg,
        "camera_intrinsics": K_small.astype(np.float32).ravel(),
        "depth_m": dense,
        "depth_intrinsics": K_depth.astype(np.float32).ravel(),
        "depth_valid": valid,
        "depth_tokens": tokens,
        "depth_coverage": coverage,
        "map_bits": tile,
        **goal,
        "goal_prompt": prompt,
        "goal_token_ids": goal_tok.encode(prompt),
        "agents": agents,
        "occupancy_bits": occupancy(agents, points_ego, cfg.map),
        **_vector_columns(elements, (x, y, yaw), cfg.map_vectors),
    }


def _vector_columns(
    elements: MapElements | None, pose: tuple[float, float, float], cfg: MapVectorConfig
) -> dict[str, Any]:
    """The ``map_vec_*`` columns (none when the config writes no vectors)."""
    if not cfg.enabled:
        return {}
    return empty_vectors(cfg) if elements is None else map_vectors(elements, *pose, cfg)


def _depth(frame: Frame, cfg: RecordConfig, K_depth: np.ndarray) -> tuple:
    """The completed depth image (H, W) float32 m, its validity mask (H, W) bool and the
    LiDAR points in the ego frame (N, 3) float64 m; without LiDAR no measurement
    anywhere (the record's depth_available says so)."""
    if frame.lidar is not None:
        points = frame.lidar.load_points()  # deferred sweeps read here: bind once
        pts_cam = lidar_in_camera(
            points,
            frame.lidar.ego_from_lidar,
            frame.lidar.ego_pose.world_from_ego,
            frame.camera.ego_pose.world_from_ego,
            frame.camera.ego_from_camera,
        )
        sparse, _ = project_sparse(pts_cam, K_depth, cfg.depth.width, cfg.depth.height)
        points_ego = frame.lidar.ego_from_lidar.apply(points[:, :3].astype(np.float64))
    else:
        sparse = np.zeros((cfg.depth.height, cfg.depth.width), np.float32)
        points_ego = np.zeros((0, 3))
    dense, valid = complete_depth(sparse, cfg.depth)
    return dense, valid, points_ego


def _goal(
    frame: Frame,
    cfg: RecordConfig,
    route: RouteTurns,
    s_ego_m: float,
    ahead_m: float,
    ego_xy_yaw: tuple[float, float, float],
) -> dict[str, Any]:
    """The goal columns of a frame at world pose ``ego_xy_yaw`` (m, m, rad): the next
    waypoint, the driving command, the routing intent and the route's next turn."""
    x, y, yaw = ego_xy_yaw
    east, north, gyaw = next_goal(route.path_xy, s_ego_m, (x, y), yaw, cfg.goal)
    rg = route.at(
        s_ego_m,
        (x, y),
        yaw,
        ahead_m,
        intent_horizon_m=cfg.goal.intent_horizon_m,
        command_lateral_m=cfg.goal.command_lateral_m,
    )
    # A source that states the routing intent (WOD-E2E) is taken at its word: its intent
    # is given ahead of the turn by a rule the route geometry does not reproduce.
    intent = rg.intent if frame.intent is None else frame.intent
    return {
        "goal_east_m": east,
        "goal_north_m": north,
        "goal_yaw_deg": gyaw,
        "goal_command": np.int8(rg.command),
        "goal_intent": np.int8(intent),
        "goal_route_turn": np.int8(rg.turn),
        "goal_route_distance_m": np.float32(rg.distance_m),
    }


def scene_records(
    scene: Scene, cfg: RecordConfig, *, split: str, episode_id: str | None = None
) -> list[dict]:
    """Validated records, one per key frame of ``scene``; SourceError names the bad input."""
    return list(iter_scene_records(scene, cfg, split=split, episode_id=episode_id))


@dataclass
class _SceneSetup:
    """What every record of a scene shares: the expert's kinematics, the route the goal
    lies on (and its arc length ``s_path`` in m at times ``t_path`` in s on the
    kinematics' clock), the last pose (the episode goal: x, y in m, yaw in rad), the map
    tiles and vector elements (None without a map, or without vectors asked for), the
    tokenizers and the expert's acceleration (m/s^2)."""

    contract: Any
    kin: Any
    t_path: np.ndarray
    s_path: np.ndarray
    route: RouteTurns
    goal_pose: np.ndarray
    raster: SceneTiles | None
    elements: MapElements | None
    episode: str
    goal_tok: GoalTokenizer
    why_tok: RationaleTokenizer
    accel: np.ndarray


def _scene_setup(scene: Scene, cfg: RecordConfig, episode_id: str | None) -> _SceneSetup:
    kin = track_kinematics(scene.ego_track, scene.wheelbase_m, cfg.motion)
    t_first, t_last = scene.frames[0].timestamp_us, scene.frames[-1].timestamp_us
    t_rel = (scene.ego_track.timestamps_us - kin.t0_us) / 1e6
    inside = (scene.ego_track.timestamps_us >= t_first) & (scene.ego_track.timestamps_us <= t_last)
    path = kin.xy[inside] if inside.sum() >= 2 else kin.xy
    last_pose = scene.frames[-1].ego_pose.world_from_ego
    raster = None
    if scene.vector_map is not None:
        pad = cfg.map.radius_m * 1.5 + 2.0
        raster = SceneTiles(scene.vector_map, kin.xy, cfg.map, pad)
    elements = _scene_elements(scene) if cfg.map_vectors.enabled else None
    return _SceneSetup(
        contract=load_contract(cfg.contract_version),
        kin=kin,
        t_path=t_rel[inside] if inside.sum() >= 2 else t_rel,
        s_path=path_arclength(path),
        route=scene_goal_route(path, cfg.goal),
        goal_pose=np.array([*last_pose.translation[:2], last_pose.yaw_rad]),
        raster=raster,
        elements=elements,
        episode=episode_id or scene.scene_id,
        goal_tok=GoalTokenizer(cfg.goal_k, cfg.goal.mode),
        why_tok=RationaleTokenizer(cfg.rationale_k),
        accel=np.gradient(kin.speed, kin.t_s) if len(kin.t_s) > 2 else np.zeros(len(kin.t_s)),
    )


def _scene_elements(scene: Scene) -> MapElements | None:
    """The scene's map elements (None: no map); SourceError when its map has none."""
    if scene.vector_map is None:
        return None
    if scene.vector_map.elements is None:
        raise SourceError(
            f"scene {scene.scene_id}: its map {scene.vector_map.location!r} holds no vector "
            f"elements ({scene.dataset} gives none), so the map_vec_* columns cannot be made"
        )
    return scene.vector_map.elements


def iter_scene_records(
    scene: Scene, cfg: RecordConfig, *, split: str, episode_id: str | None = None
) -> Iterator[dict]:
    """:func:`scene_records` one at a time, in frame order: a frame's sensor data (read
    now when the source defers it) is only held while its record is built, so a consumer
    that writes records as they come holds one frame and one row group, not a scene."""
    setup = _scene_setup(scene, cfg, episode_id)
    prev_id, last = None, len(scene.frames) - 1
    for position, frame in enumerate(scene.frames):
        record = _frame_record(scene, cfg, setup, frame, split, position, last, prev_id)
        check_record(record, setup.contract, cfg.dims)
        yield record
        prev_id = record["record_id"]


def _frame_record(
    scene: Scene,
    cfg: RecordConfig,
    setup: _SceneSetup,
    frame: Frame,
    split: str,
    position: int,
    last: int,
    prev_id: str | None,
) -> dict[str, Any]:
    """The record of ``frame``, the ``position``-th of the scene's frames (0..``last``)."""
    kin, pose = setup.kin, frame.ego_pose.world_from_ego
    record_id = f"{scene.dataset}/{scene.log_id}/{setup.episode}/{frame.index:06d}"
    t_frame = (frame.timestamp_us - kin.t0_us) / 1e6  # s on the kinematics' clock
    s_ego = float(np.interp(t_frame, setup.t_path, setup.s_path))
    # The command's point: where the expert is command_horizon_s later (the route's end
    # past the log's).
    t_ahead = t_frame + cfg.goal.command_horizon_s
    ahead = float(np.interp(t_ahead, setup.t_path, setup.s_path)) - s_ego
    f = frame_features(
        frame, cfg, setup.raster, setup.route, s_ego, ahead, setup.goal_tok, elements=setup.elements
    )
    steer, speed = kin.at(frame.timestamp_us)
    accel = float(np.interp(t_frame, kin.t_s, setup.accel))
    future, future_ok = future_trajectory(kin, frame.timestamp_us, cfg.motion)
    why = rationale_text(f["agents"], speed, accel, steer)
    return {
        "record_id": record_id,
        "dataset": scene.dataset,
        "split": split,
        "log_id": scene.log_id,
        "scene_id": scene.scene_id,
        "episode_id": setup.episode,
        "frame_index": frame.index,
        "timestamp_us": frame.timestamp_us,
        "source_file": _relative(_source_path(frame), scene.source_root),
        "converter_version": __version__,
        "config_hash": cfg.config_hash,
        "ego_pose": _pose7(pose),
        "ego_dimensions_m": np.array(scene.ego_dimensions_m, np.float32),
        **_sensor_columns(frame, f, cfg, setup.raster is not None),
        **_goal_columns(f),
        "steer_rad": np.float32(steer),
        "steer_can_rad": None if frame.can is None else np.float32(frame.can.steering_wheel_rad),
        "speed_mps": np.float32(speed),
        "speed_norm": np.float32(np.clip(speed / cfg.motion.v_max_mps, 0, 1)),
        "past_speed_mps": past_speeds(kin.t_s, kin.speed, t_frame, cfg.motion),
        "future_xyyaw": future,
        "future_valid": future_ok,
        "agents": f["agents"],
        "agents_available": frame.agents_labelled,
        "light_ahead": frame.light_ahead,
        "occupancy_bits": f["occupancy_bits"],
        "episode_goal_pose": setup.goal_pose,
        "route_length_m": np.float32(setup.s_path[-1]),
        "is_first": position == 0,
        "is_last": position == last,
        "prev_record_id": prev_id,
        "rationale": why,
        "rationale_templated": True,
        "rationale_token_ids": setup.why_tok.encode(why),
        **plan_columns(frame.plan),
        "scenario_cluster": scene.scenario_cluster,
    }


def _sensor_columns(frame: Frame, f: dict, cfg: RecordConfig, has_map: bool) -> dict[str, Any]:
    """The camera, depth and map columns of a record from its frame features ``f``."""
    cam = frame.camera
    return {
        "camera_jpeg": f["camera_jpeg"],
        "camera_intrinsics": f["camera_intrinsics"],
        "camera_size_original": np.array([cam.width_px, cam.height_px], np.int32),
        "camera_timestamp_us": cam.timestamp_us,
        "camera_from_ego": _pose7(cam.ego_from_camera.inverse()),
        "depth_u16": depth_png16(f["depth_m"], cfg.depth.png_filter),
        "depth_intrinsics": f["depth_intrinsics"],
        "depth_valid": f["depth_valid"],
        "depth_tokens": f["depth_tokens"],
        "depth_coverage": f["depth_coverage"],
        "depth_available": frame.lidar is not None,
        "map_bits": f["map_bits"],
        "map_resolution_m": np.float32(cfg.map.resolution_m),
        "map_available": has_map,
        **{name: value for name, value in f.items() if name.startswith("map_vec_")},
    }


def _goal_columns(f: dict) -> dict[str, Any]:
    """The goal columns of a record from its frame features ``f``."""
    return {
        "goal_east_m": np.float32(f["goal_east_m"]),
        "goal_north_m": np.float32(f["goal_north_m"]),
        "goal_yaw_deg": np.float32(f["goal_yaw_deg"]),
        "goal_prompt": f["goal_prompt"],
        "goal_token_ids": f["goal_token_ids"],
        "goal_command": f["goal_command"],
        "goal_intent": f["goal_intent"],
        "goal_route_turn": f["goal_route_turn"],
        "goal_route_distance_m": f["goal_route_distance_m"],
    }


def plan_columns(plan: PlanLabels | None) -> dict[str, Any]:
    """The end-to-end planning columns of a frame (all null without :class:`PlanLabels`)."""
    if plan is None:
        return {name: None for name in _PLAN_COLUMNS}
    rated = plan.rated_xy is not None
    return {
        "source_frame_name": plan.name,
        "source_future_xy": None if plan.future_xy is None else plan.future_xy.astype(np.float32),
        "rated_xy": plan.rated_xy.astype(np.float32) if rated else None,
        "rated_scores": plan.rated_scores.astype(np.float32) if rated else None,
        "rated_points": plan.rated_points.astype(np.int32) if rated else None,
        "rated_entries": np.int8(min(plan.rated_entries, 127)),
        "source_speed_mps": None if plan.speed_mps is None else np.float32(plan.speed_mps),
    }


_PLAN_COLUMNS = (
    "source_frame_name",
    "source_future_xy",
    "rated_xy",
    "rated_scores",
    "rated_points",
    "rated_entries",
    "source_speed_mps",
)


def scene_goal_route(path_xy: np.ndarray, cfg: GoalConfig) -> RouteTurns:
    """The route the goals of an episode come from: (M, 2) world path, m, and its turns."""
    return route_turns(path_xy, cfg.turn_angle_deg, cfg.turn_window_m)


def _source_path(frame: Frame) -> Path | None:
    """The file a record names: its LiDAR sweep's; without LiDAR the frame's own (a
    shard), else its image's."""
    if frame.lidar is not None:
        return frame.lidar.source_path
    return frame.source_path or frame.camera.image_path


def _relative(path: Path | None, root: Path | None) -> str:
    if path is None:
        return ""
    try:
        return str(Path(path).relative_to(root)) if root is not None else str(path)
    except ValueError:
        return str(path)
