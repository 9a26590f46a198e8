"""Typed log objects: what every source yields and every feature stage consumes.

Frozen dataclasses holding numpy arrays. Shapes and dtypes are checked on construction
(a :class:`SourceError` names the object, the field and, where known, the token), and
arrays are made read-only so that no stage can change another's input.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from nova_data.contract import LIGHT_STATES
from nova_data.errors import NovaDataError, SourceError
from nova_data.geometry import SE3
from nova_data.map_elements import MapElements
from nova_data.plausibility import (
    MAX_PLAN_OFFSET_M,
    MAX_SPEED_MPS,
    check_focal,
    check_lidar_points,
    check_mount,
)

__all__ = [
    "AgentBox",
    "CameraFrame",
    "CanState",
    "Deferred",
    "EgoPose",
    "Frame",
    "LidarSweep",
    "PlanLabels",
    "PoseTrack",
    "Scene",
    "VectorMap",
]


def _frozen_array(
    owner: str,
    name: str,
    value: Any,
    dtype: Any,
    shape: tuple[int | None, ...],
    *,
    finite: bool = True,
) -> NDArray[Any]:
    """A read-only copy of ``value`` as ``dtype`` with ``shape`` (None = any size)."""
    try:
        array = np.array(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise SourceError(f"{owner}.{name}: cannot convert to {np.dtype(dtype)} ({exc})") from exc
    if array.ndim != len(shape) or any(
        w is not None and g != w for g, w in zip(array.shape, shape)
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise SourceError(f"{owner}.{name}: expected shape {want}, got {array.shape}")
    if finite and array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise SourceError(f"{owner}.{name}: contains NaN or infinite values")
    array.setflags(write=False)
    return array


T = TypeVar("T")


class Deferred(Generic[T]):
    """A sensor payload read when it is used, and read again each time (never cached).

    Sources whose logs hold large per-frame payloads (Waymo range images) defer them, so
    that a scene's frames can all exist while only the frame being converted has its
    points and image in memory. ``what`` names the payload (file, segment, frame) in errors.
    """

    __slots__ = ("_read", "what")

    def __init__(self, read: Callable[[], T], what: str) -> None:
        self._read = read
        self.what = what

    def get(self) -> T:
        try:
            return self._read()
        except NovaDataError:
            raise
        except Exception as exc:  # a damaged payload: named by what it is and where
            raise SourceError(f"{self.what}: unreadable ({type(exc).__name__}: {exc})") from exc

    def __repr__(self) -> str:
        return f"Deferred({self.what})"


def _check_offsets(owner: str, name: str, xy: NDArray[np.float64]) -> None:
    """Ego-frame offsets of a few seconds' path within MAX_PLAN_OFFSET_M (1e30 m is
    finite in float64 and inf in the float32 a record stores)."""
    if np.any(np.abs(xy) > MAX_PLAN_OFFSET_M):
        raise SourceError(
            f"{owner}.{name}: a point {float(np.abs(xy).max()):.3g} m from the ego, beyond "
            f"{MAX_PLAN_OFFSET_M:g} m (nova_data.plausibility.MAX_PLAN_OFFSET_M)"
        )


def _check_int(owner: str, name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise SourceError(f"{owner}.{name}: expected an integer, got {type(value).__name__}")
    return int(value)


@dataclass(frozen=True)
class EgoPose:
    """Pose of the ego vehicle at one time.

    Attributes:
        timestamp_us: Unix microseconds.
        world_from_ego: SE3 from the ego frame (x forward, y left, z up, rear axle) to world.
    """

    timestamp_us: int
    world_from_ego: SE3

    def __post_init__(self) -> None:
        _check_int("EgoPose", "timestamp_us", self.timestamp_us)
        if not isinstance(self.world_from_ego, SE3):
            raise SourceError(f"EgoPose.world_from_ego at {self.timestamp_us} us: expected SE3")


@dataclass(frozen=True)
class CameraFrame:
    """One camera image with its calibration.

    Exactly one of ``image_path`` (a JPEG/PNG file), ``image_jpeg`` (encoded bytes, as
    Waymo stores them) or ``image_rgb`` (pixels) is set.

    Attributes:
        channel: sensor name (CAM_FRONT, FRONT).
        timestamp_us: capture time, Unix microseconds.
        intrinsics: (3, 3) float64 pinhole K, px (undistorted image).
        width_px, height_px: image size.
        ego_from_camera: SE3 from the camera frame (OpenCV) to the ego frame.
        ego_pose: ego pose at ``timestamp_us``.
        image_path: file holding the image.
        image_rgb: (height, width, 3) uint8 RGB pixels.
        token: source token of the image (for error messages), if any.
        image_jpeg: encoded image bytes, or a :class:`Deferred` read of them
            (:meth:`load_jpeg`).
        distortion: (5,) OpenCV k1, k2, p1, p2, k3 of the image (zeros: already undistorted).
    """

    channel: str
    timestamp_us: int
    intrinsics: NDArray[np.float64]
    width_px: int
    height_px: int
    ego_from_camera: SE3
    ego_pose: EgoPose
    image_path: Path | None = None
    image_rgb: NDArray[np.uint8] | None = None
    token: str = ""
    image_jpeg: bytes | Deferred[bytes] | None = None
    distortion: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        owner = f"CameraFrame({self.channel} {self.token or self.timestamp_us})"
        object.__setattr__(
            self,
            "distortion",
            _frozen_array(owner, "distortion", self.distortion, np.float64, (5,)),
        )
        _check_int(owner, "timestamp_us", self.timestamp_us)
        object.__setattr__(
            self,
            "intrinsics",
            _frozen_array(owner, "intrinsics", self.intrinsics, np.float64, (3, 3)),
        )
        check_focal(self.intrinsics, owner, (self.width_px, self.height_px))
        if not isinstance(self.ego_from_camera, SE3):
            raise SourceError(f"{owner}.ego_from_camera: expected SE3")
        check_mount(self.ego_from_camera.translation, f"{owner} camera")
        given = [v is not None for v in (self.image_path, self.image_rgb, self.image_jpeg)]
        if sum(given) != 1:
            raise SourceError(
                f"{owner}: exactly one of image_path, image_rgb, image_jpeg must be set"
            )
        if self.image_rgb is not None:
            rgb = _frozen_array(
                owner, "image_rgb", self.image_rgb, np.uint8, (self.height_px, self.width_px, 3)
            )
            object.__setattr__(self, "image_rgb", rgb)
        if self.width_px <= 0 or self.height_px <= 0:
            raise SourceError(
                f"{owner}: image size must be positive, got {self.width_px}x{self.height_px}"
            )

    def load_jpeg(self) -> bytes | None:
        """The encoded image bytes (read now when deferred), or None without ``image_jpeg``."""
        if isinstance(self.image_jpeg, Deferred):
            return self.image_jpeg.get()
        return self.image_jpeg


@dataclass(frozen=True)
class LidarSweep:
    """One LiDAR sweep.

    Attributes:
        channel: sensor name (LIDAR_TOP, TOP).
        timestamp_us: sweep time, Unix microseconds.
        points: (N, C) float32, C >= 3: x, y, z in the LiDAR frame (m), then extra
            channels (nuScenes: intensity, ring index); or a :class:`Deferred` read of
            them. Use :meth:`load_points`, which works for both.
        ego_from_lidar: SE3 from the LiDAR frame to the ego frame.
        ego_pose: ego pose at ``timestamp_us``.
        source_path: file the points came from, if any.
    """

    channel: str
    timestamp_us: int
    points: NDArray[np.float32] | Deferred[NDArray[np.float32]]
    ego_from_lidar: SE3
    ego_pose: EgoPose
    source_path: Path | None = None

    def __post_init__(self) -> None:
        _check_int(self._owner(), "timestamp_us", self.timestamp_us)
        if not isinstance(self.ego_from_lidar, SE3):
            raise SourceError(f"{self._owner()}.ego_from_lidar: expected SE3")
        check_mount(self.ego_from_lidar.translation, f"{self._owner()} LiDAR")
        if not isinstance(self.points, Deferred):
            object.__setattr__(self, "points", self._checked(self.points))

    def _owner(self) -> str:
        return f"LidarSweep({self.channel} {self.source_path or self.timestamp_us})"

    def _checked(self, points: Any) -> NDArray[np.float32]:
        owner = self._owner()
        points = _frozen_array(owner, "points", points, np.float32, (None, None))
        if points.shape[1] < 3:
            raise SourceError(f"{owner}.points: expected at least 3 columns, got {points.shape[1]}")
        check_lidar_points(points, f"{owner}.points")
        return points

    def load_points(self) -> NDArray[np.float32]:
        """The (N, C) float32 points; a deferred sweep reads (and checks) them on each call,
        so bind the result once per use."""
        if isinstance(self.points, Deferred):
            return self._checked(self.points.get())
        return self.points


@dataclass(frozen=True)
class AgentBox:
    """Another road user at one time, world frame.

    Attributes:
        track_id: instance id, stable within a scene.
        category: class name (vehicle.car, human.pedestrian.adult, ...).
        center_world: (3,) float64 box centre, m.
        size_lwh: (3,) float64 length, width, height, m.
        yaw_rad: heading in the world frame, CCW from east.
        velocity_world: (2,) float64 vx, vy in m/s (zeros when unknown).
    """

    track_id: str
    category: str
    center_world: NDArray[np.float64]
    size_lwh: NDArray[np.float64]
    yaw_rad: float
    velocity_world: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        owner = f"AgentBox({self.track_id})"
        object.__setattr__(
            self,
            "center_world",
            _frozen_array(owner, "center_world", self.center_world, np.float64, (3,)),
        )
        size = _frozen_array(owner, "size_lwh", self.size_lwh, np.float64, (3,))
        if np.any(size <= 0):
            raise SourceError(f"{owner}.size_lwh: sizes must be positive, got {size.tolist()}")
        object.__setattr__(self, "size_lwh", size)
        object.__setattr__(
            self,
            "velocity_world",
            _frozen_array(owner, "velocity_world", self.velocity_world, np.float64, (2,)),
        )
        if not np.isfinite(self.yaw_rad):
            raise SourceError(f"{owner}.yaw_rad: not finite")


@dataclass(frozen=True)
class CanState:
    """Vehicle bus signals aligned to one key frame.

    Attributes:
        steering_wheel_rad: steering-wheel angle, rad, positive left (not road-wheel).
        speed_mps: vehicle speed, m/s.
        utime_us: time of the CAN message used.
    """

    steering_wheel_rad: float
    speed_mps: float
    utime_us: int

    def __post_init__(self) -> None:
        if not (np.isfinite(self.steering_wheel_rad) and np.isfinite(self.speed_mps)):
            raise SourceError(f"CanState at {self.utime_us} us: non-finite steering or speed")


@dataclass(frozen=True)
class PoseTrack:
    """The ego path at the source's full pose rate (used for steering and the future).

    Attributes:
        timestamps_us: (T,) int64, strictly increasing.
        xyz_m: (T, 3) float64 positions, world frame.
        yaw_rad: (T,) float64 headings, world frame (unwrapped or wrapped).
    """

    timestamps_us: NDArray[np.int64]
    xyz_m: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = _frozen_array("PoseTrack", "timestamps_us", self.timestamps_us, np.int64, (None,))
        if t.size and np.any(np.diff(t) <= 0):
            raise SourceError("PoseTrack.timestamps_us: not strictly increasing")
        object.__setattr__(self, "timestamps_us", t)
        object.__setattr__(
            self, "xyz_m", _frozen_array("PoseTrack", "xyz_m", self.xyz_m, np.float64, (t.size, 3))
        )
        object.__setattr__(
            self,
            "yaw_rad",
            _frozen_array("PoseTrack", "yaw_rad", self.yaw_rad, np.float64, (t.size,)),
        )


class _Layer:
    """One layer's geometries and their bounding boxes (n, 4) float64 (minx, miny, maxx,
    maxy, m). Geometries are held decoded, or as WKB decoded on first use (a cached map:
    a scene's region needs a few hundred of a city's thousands)."""

    def __init__(
        self,
        bounds: NDArray[np.float64],
        geoms: tuple[BaseGeometry, ...] | None = None,
        wkb: tuple[NDArray[np.int64], bytes] | None = None,
    ) -> None:
        self.bounds = bounds
        self._geoms = geoms
        self._wkb = wkb  # (offsets (n + 1,), concatenated WKB)
        self._decoded: dict[int, BaseGeometry] = {}

    def __len__(self) -> int:
        return len(self.bounds)

    def get(self, rows: NDArray[np.intp]) -> tuple[BaseGeometry, ...]:
        if self._geoms is not None:
            return tuple(self._geoms[i] for i in rows)
        offsets, blob = self._wkb
        todo = [int(i) for i in rows if int(i) not in self._decoded]
        if todo:
            parts = [blob[offsets[i] : offsets[i + 1]] for i in todo]
            self._decoded.update(zip(todo, shapely.from_wkb(parts)))
        return tuple(self._decoded[int(i)] for i in rows)

    def all(self) -> tuple[BaseGeometry, ...]:
        if self._geoms is None:
            self._geoms = self.get(np.arange(len(self)))
            self._decoded.clear()
        return self._geoms


class _Layers(Mapping):
    """layer name -> tuple of geometries; a cached map's layer is decoded when read."""

    def __init__(self, store: dict[str, _Layer]) -> None:
        self._store = store

    def __getitem__(self, name: str) -> tuple[BaseGeometry, ...]:
        return self._store[name].all()

    def __contains__(self, name: object) -> bool:
        return name in self._store

    def __iter__(self):
        return iter(self._store)

    def __len__(self) -> int:
        return len(self._store)


class VectorMap:
    """Per-layer shapely geometries of one map location, world frame, with their bounding
    boxes for region queries.

    Attributes:
        location: map name (boston-seaport, singapore-onenorth, ...).
        layers: layer name -> tuple of shapely geometries (polygons or lines), a read-only
            mapping.
        repairs: what the source repaired (invalid polygons), one message each.
        elements: the map's elements as polylines with ids and a lane graph (the
            vector-map columns are cut from them), or None when the source gives none.
    """

    def __init__(
        self,
        location: str,
        layers: Mapping[str, tuple[BaseGeometry, ...]],
        elements: MapElements | None = None,
    ) -> None:
        self.location = location
        self.repairs: tuple[str, ...] = ()
        self.elements = elements
        store = {}
        for name, geometries in layers.items():
            geoms = tuple(geometries)
            for index, geom in enumerate(geoms):
                if not isinstance(geom, BaseGeometry):
                    raise SourceError(
                        f"VectorMap({location}).{name}[{index}]: not a shapely geometry"
                    )
            bounds = shapely.bounds(np.array(geoms, dtype=object)).reshape(-1, 4)
            store[name] = _Layer(bounds, geoms=geoms)
        self._store = store
        self.layers = _Layers(store)

    @classmethod
    def from_wkb(
        cls,
        location: str,
        layers: Mapping[str, tuple[NDArray[np.float64], NDArray[np.int64], bytes]],
        repairs: tuple[str, ...] = (),
    ) -> VectorMap:
        """A map whose geometries stay WKB until a query needs them: per layer the (n, 4)
        bounds, the (n + 1,) offsets of each geometry's WKB in ``blob``, and ``blob``."""
        vmap = cls.__new__(cls)
        vmap.location, vmap.repairs = location, tuple(repairs)
        vmap.elements = None
        for name, (bounds, offsets, blob) in layers.items():
            if len(offsets) != len(bounds) + 1 or (len(offsets) and offsets[-1] != len(blob)):
                raise SourceError(f"VectorMap({location}).{name}: WKB offsets do not fit")
        vmap._store = {
            name: _Layer(np.asarray(bounds, np.float64).reshape(-1, 4), wkb=(offsets, blob))
            for name, (bounds, offsets, blob) in layers.items()
        }
        vmap.layers = _Layers(vmap._store)
        return vmap

    def to_wkb(self, layer: str) -> tuple[NDArray[np.float64], NDArray[np.int64], bytes]:
        """``layer`` as :meth:`from_wkb` takes it: (n, 4) bounds, (n + 1,) offsets, WKB."""
        parts = shapely.to_wkb(np.array(self.layers[layer], dtype=object))
        offsets = np.zeros(len(parts) + 1, np.int64)
        offsets[1:] = np.cumsum([len(p) for p in parts])
        return self._store[layer].bounds, offsets, b"".join(parts)

    def query(
        self, layer: str, bounds: tuple[float, float, float, float]
    ) -> tuple[BaseGeometry, ...]:
        """Geometries of ``layer`` whose bounding boxes meet ``bounds`` (minx, miny, maxx,
        maxy), m, touching included, in the layer's order.

        Raises:
            SourceError: the map has no such layer.
        """
        if layer not in self._store:
            raise SourceError(
                f"VectorMap({self.location}): no layer {layer!r}; has {sorted(self._store)}"
            )
        entry = self._store[layer]
        minx, miny, maxx, maxy = bounds
        b = entry.bounds
        # NaN bounds (empty geometries) compare false: never returned.
        hits = (b[:, 0] <= maxx) & (b[:, 2] >= minx) & (b[:, 1] <= maxy) & (b[:, 3] >= miny)
        return entry.get(np.flatnonzero(hits))

    def __repr__(self) -> str:
        counts = ", ".join(f"{k}={len(v)}" for k, v in self._store.items())
        return f"VectorMap({self.location}: {counts})"


@dataclass(frozen=True)
class PlanLabels:
    """What an end-to-end planning dataset states about a frame besides its sensors
    (WOD-E2E), ego frame at the frame's time (x forward, y left, rear axle, m).

    Attributes:
        name: the frame's name in the source (WOD-E2E ``<sequence id>-<frame index>``).
        future_xy: (20, 2) float64 the logged future at 4 Hz from 0.25 s, or None (test).
        rated_xy: (3, 20, 2) float64 rated candidate futures, made exactly 3 and 20 points
            by the published rule (:mod:`nova_data.features.rater_feedback`), or None when
            the frame has no valid rating.
        rated_scores: (3,) float64 their scores (0-10), or None.
        rated_points: (3,) int64 points each candidate had in the source (0: a copy of the
            last candidate, made to reach 3), or None.
        rated_entries: preference entries in the source, placeholders (score -1) included.
        speed_mps: the speed at the frame as the source states it (norm of the last past
            velocity), or None.
    """

    name: str
    future_xy: NDArray[np.float64] | None = None
    rated_xy: NDArray[np.float64] | None = None
    rated_scores: NDArray[np.float64] | None = None
    rated_points: NDArray[np.int64] | None = None
    rated_entries: int = 0
    speed_mps: float | None = None

    def __post_init__(self) -> None:
        owner = f"PlanLabels({self.name})"
        if self.future_xy is not None:
            fut = _frozen_array(owner, "future_xy", self.future_xy, np.float64, (20, 2))
            _check_offsets(owner, "future_xy", fut)
            object.__setattr__(self, "future_xy", fut)
        rated = (self.rated_xy, self.rated_scores, self.rated_points)
        if any(v is not None for v in rated) and any(v is None for v in rated):
            raise SourceError(f"{owner}: rated_xy, rated_scores and rated_points go together")
        if self.rated_xy is not None:
            xy = _frozen_array(owner, "rated_xy", self.rated_xy, np.float64, (3, 20, 2))
            sc = _frozen_array(owner, "rated_scores", self.rated_scores, np.float64, (3,))
            pts = _frozen_array(owner, "rated_points", self.rated_points, np.int64, (3,))
            if np.any(sc < 0) or np.any(sc > 10):
                raise SourceError(f"{owner}.rated_scores: outside 0-10: {sc.tolist()}")
            _check_offsets(owner, "rated_xy", xy)
            for name, value in (("rated_xy", xy), ("rated_scores", sc), ("rated_points", pts)):
                object.__setattr__(self, name, value)
        _check_int(owner, "rated_entries", self.rated_entries)
        speed = self.speed_mps
        if speed is not None and not (np.isfinite(speed) and 0 <= speed <= MAX_SPEED_MPS):
            raise SourceError(
                f"{owner}.speed_mps: {speed:g} is not a speed (0 to {MAX_SPEED_MPS:g} m/s, "
                "nova_data.plausibility.MAX_SPEED_MPS)"
            )


@dataclass(frozen=True)
class Frame:
    """One key frame: the sensors and context a record is built from.

    Attributes:
        index: position of the key frame within its scene, from 0.
        timestamp_us: key-frame time (Unix microseconds).
        token: source token (nuScenes sample token, Waymo frame id).
        ego_pose: ego pose at ``timestamp_us``.
        camera: the front camera.
        lidar: the top LiDAR sweep (optionally accumulated), or None when the source has
            no LiDAR (records then say ``depth_available = false``).
        agents: other road users at ``timestamp_us``.
        can: CAN signals, or None when the source has none.
        agents_labelled: whether the source labels other road users (False: ``agents``
            is empty because nothing was labelled, not because the road is).
        intent: the routing intent the source states (EgoIntent value), or None to
            derive it from the route.
        plan: end-to-end planning labels (WOD-E2E), or None.
        source_path: the file the frame was read from when no sensor names one (WOD-E2E:
            its shard), else None.
        light_ahead: the state of the traffic light the ego drives towards (none, green,
            yellow, red), for a source that knows it (the synthetic town), else None.
    """

    index: int
    timestamp_us: int
    token: str
    ego_pose: EgoPose
    camera: CameraFrame
    lidar: LidarSweep | None
    agents: tuple[AgentBox, ...] = ()
    can: CanState | None = None
    agents_labelled: bool = True
    intent: int | None = None
    plan: PlanLabels | None = None
    source_path: Path | None = None
    light_ahead: str | None = None

    def __post_init__(self) -> None:
        _check_int(f"Frame({self.token})", "index", self.index)
        _check_int(f"Frame({self.token})", "timestamp_us", self.timestamp_us)
        if self.intent is not None and self.intent not in (0, 1, 2, 3):
            raise SourceError(f"Frame({self.token}).intent: {self.intent} is not 0-3")
        if self.light_ahead is not None and self.light_ahead not in LIGHT_STATES:
            raise SourceError(f"Frame({self.token}).light_ahead: {self.light_ahead!r}")


@dataclass(frozen=True)
class Scene:
    """A contiguous drive: its key frames, the full-rate ego path and the map.

    Attributes:
        dataset: nuscenes, waymo or synthetic.
        log_id: source log.
        scene_id: scene name / segment context name.
        location: map location.
        frames: key frames in time order.
        ego_track: ego poses at the source's full rate.
        vector_map: the location's vector map, or None when the source has none.
        wheelbase_m: the vehicle's wheelbase (Renault Zoe, Jaguar I-PACE), m.
        ego_dimensions_m: the vehicle's box: length, width and rear overhang (rear
            bumper to rear axle, the ego origin), m.
        source_root: dataset root the paths are relative to.
        scenario_cluster: the scenario class the source files the scene under (WOD-E2E
            validation: Construction, Cyclist, ...), or None.
    """

    dataset: str
    log_id: str
    scene_id: str
    location: str
    frames: tuple[Frame, ...]
    ego_track: PoseTrack
    vector_map: VectorMap | None
    wheelbase_m: float
    ego_dimensions_m: tuple[float, float, float]
    source_root: Path | None = None
    scenario_cluster: str | None = None

    def __post_init__(self) -> None:
        times = [f.timestamp_us for f in self.frames]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise SourceError(
                f"Scene({self.scene_id}): key frames not in strictly increasing time order"
            )
        if not (np.isfinite(self.wheelbase_m) and self.wheelbase_m > 0):
            raise SourceError(
                f"Scene({self.scene_id}): wheelbase_m must be positive, got {self.wheelbase_m}"
            )
        dims = self.ego_dimensions_m
        if len(dims) != 3 or not all(np.isfinite(d) and d >= 0 for d in dims) or dims[0] <= 0:
            raise SourceError(
                f"Scene({self.scene_id}): ego_dimensions_m must be (length > 0, width, "
                f"rear overhang) in m, got {dims}"
            )
