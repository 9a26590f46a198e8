"""WOD-E2E source: a sequence's frames, gathered from every shard, as a :class:`Scene`.

Per frame (10 Hz; every frame is a key frame): one camera, FRONT unless asked, matched to
its calibration by camera name (the release stores calibrations in another order than
the images, and calibrations may change from frame to frame, so each frame's own is
used); its JPEG is read from the record when the record is built. No LiDAR, no map, no
labelled road users: records say so (``depth_available``, ``map_available`` and
``agents_available`` false). The routing intent is the frame's own. The ego's path comes
from the frames' past / future states, aligned into one frame (:mod:`.align`); steering
and speed are derived from it as for every source. The logged future, the rated
trajectories (placeholders dropped and counted) and the speed the frame states are the
frame's :class:`PlanLabels`.

Time: ``timestamp_micros`` reads 0 in the release, so records carry 100 ms per frame
index (frame index x 100,000 us): relative time, not Unix time.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from functools import partial
from pathlib import Path

import numpy as np

from nova_data.errors import ConfigError, SourceError
from nova_data.features.rater_feedback import RATED_STEPS, normalize_rated
from nova_data.formats.tfrecord import read_record_at
from nova_data.geometry import SE3
from nova_data.log_objects import (
    CameraFrame,
    Deferred,
    EgoPose,
    Frame,
    PlanLabels,
    PoseTrack,
    Scene,
)
from nova_data.plausibility import MAX_SPEED_MPS, check_ego_track
from nova_data.sources.protocol import folder_split, select_scenes
from nova_data.sources.waymo.source import (
    WAYMO_EGO_DIMENSIONS_M,
    WAYMO_FROM_OPENCV,
    WAYMO_WHEELBASE_M,
    opencv_intrinsics,
)
from nova_data.sources.waymo_e2e.align import (
    FRAME_DT_S,
    Samples,
    chain_poses,
    samples_of,
    to_world,
)
from nova_data.sources.waymo_e2e.index import FrameIndex, index_shards, split_folder
from nova_data.sources.waymo_e2e.protos import CAMERA_NAMES, E2EFrame, camera_jpeg, decode_frame

__all__ = ["CLUSTER_FILE", "WaymoE2ESource"]

CLUSTER_FILE = "val_sequence_name_to_scenario_cluster.json"


class WaymoE2ESource:
    """The sequences of the WOD-E2E shards under ``root`` (any folder layout)."""

    def __init__(
        self,
        root: Path,
        *,
        camera: str = "FRONT",
        index_cache: Path | None = None,
        max_speed_mps: float = MAX_SPEED_MPS,
        dataset: str = "waymo_e2e",
    ) -> None:
        """``camera``: the camera records use (one of the eight); ``index_cache``: the
        cache folder of the shard index (None: the user's cache)."""
        by_name = {v: k for k, v in CAMERA_NAMES.items()}
        if camera not in by_name:
            raise ConfigError(f"camera: {camera!r} is not a WOD-E2E camera ({sorted(by_name)})")
        self.camera, self.camera_name = camera, by_name[camera]
        self.root = Path(root)
        self.dataset = dataset
        self.max_speed_mps = max_speed_mps
        self.index: FrameIndex = index_shards(self.root, index_cache)
        self.clusters = _read_clusters(self.root)

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        return select_scenes(self.index.sequences(), select, self.root, "sequence")

    def log_of(self, name: str) -> dict:
        """``logfile`` (the sequence id) and ``split`` (training / validation / testing,
        from its shards' names or folders)."""
        rows = self.index.rows_of(name)
        if not len(rows):
            raise SourceError(f"{self.root}: unknown sequence {name}")
        folders = {split_folder(self.index.shards[s], self.root) for s in self.index.shard[rows]}
        if len(folders) > 1:
            raise SourceError(
                f"sequence {name}: frames in shards of several splits {sorted(folders)}"
            )
        return {"logfile": name, "split": folders.pop()}

    def source_files(self, name: str) -> list[Path]:
        """The shards that hold the sequence's frames."""
        rows = self.index.rows_of(name)
        return [self.index.shards[k] for k in sorted({int(s) for s in self.index.shard[rows]})]

    def official_split(self, name: str) -> tuple[str, str] | None:
        """The split folder of the sequence's shards (training, validation, testing)."""
        return folder_split(self.log_of(name)["split"])

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        if sweeps:
            raise SourceError("sweeps: WOD-E2E has no LiDAR to accumulate")
        rows = self.index.rows_of(name)
        if not len(rows):
            raise SourceError(f"{self.root}: unknown sequence {name}")
        indices = self.index.frame[rows]
        dup = np.flatnonzero(np.diff(indices) == 0)
        if len(dup):
            k = int(rows[dup[0]])
            where = [self._where(k), self._where(k + 1)]
            frame = int(indices[dup[0]])
            raise SourceError(
                f"sequence {name}: frame {frame} is stored twice ({'; '.join(where)})"
            )
        decoded = [self._decode(int(r)) for r in rows]
        samples = [
            samples_of(f.past.xy if f.past else None, f.future.xy if f.future else None)
            for f in decoded
        ]
        poses = chain_poses(samples, [f.index for f in decoded], name)
        frames = [
            self._frame(k, int(r), f, poses[k]) for k, (r, f) in enumerate(zip(rows, decoded))
        ]
        times, xy, yaw = _track(decoded, samples, poses)
        check_ego_track(
            times,
            np.column_stack([xy, np.zeros(len(xy))]),
            [f"t={t / 1e6:.2f} s" for t in times],
            f"sequence {name} (trajectories of its frames)",
            self.max_speed_mps,
        )
        return Scene(
            self.dataset,
            name,
            name,
            "waymo_e2e",
            tuple(frames),
            PoseTrack(times, np.column_stack([xy, np.zeros(len(xy))]), yaw),
            None,
            WAYMO_WHEELBASE_M,
            WAYMO_EGO_DIMENSIONS_M,
            self.root,
            scenario_cluster=self.clusters.get(name),
        )

    def _where(self, row: int) -> str:
        return f"{self.index.shards[self.index.shard[row]]} at byte {int(self.index.offset[row])}"

    def _record(self, row: int) -> bytes:
        return read_record_at(self.index.shards[self.index.shard[row]], int(self.index.offset[row]))

    def _decode(self, row: int) -> E2EFrame:
        frame = decode_frame(self._record(row), self._where(row))
        want = (self.index.sequence[row].decode(), int(self.index.frame[row]))
        if (frame.sequence, frame.index) != want:
            raise SourceError(f"{self._where(row)}: holds {frame.name}, indexed as {want}")
        return frame

    def _frame(self, k: int, row: int, f: E2EFrame, pose: np.ndarray) -> Frame:
        where = f"{self._where(row)} ({f.name})"
        if self.camera_name not in f.calibrations:
            raise SourceError(f"{where}: no {self.camera} calibration")
        if self.camera_name not in f.image_names:
            raise SourceError(f"{where}: no {self.camera} image")
        cal = f.calibrations[self.camera_name]
        g = (list(cal.intrinsic) + [0.0] * 9)[:9]
        K = opencv_intrinsics(g[0], g[1], g[2], g[3])
        t_us = f.index * round(FRAME_DT_S * 1e6)
        ego = EgoPose(t_us, SE3.from_xy_yaw(float(pose[0]), float(pose[1]), float(pose[2])))
        ego_from_cam = SE3.from_matrix(
            cal.extrinsic @ WAYMO_FROM_OPENCV, name=f"{where} {self.camera} extrinsic"
        )
        read = partial(
            _jpeg_at,
            self.index.shards[self.index.shard[row]],
            int(self.index.offset[row]),
            self.camera_name,
            where,
        )
        camera = CameraFrame(
            self.camera,
            t_us,
            K,
            cal.width,
            cal.height,
            ego_from_cam,
            ego,
            token=f.name,
            image_jpeg=Deferred(read, f"{where} {self.camera} image"),
            distortion=np.array([g[4], g[5], g[6], g[7], g[8]]),
        )
        return Frame(
            k,
            t_us,
            f.name,
            ego,
            camera,
            None,
            (),
            None,
            agents_labelled=False,
            intent=f.intent,
            plan=_plan_labels(f),
            source_path=self.index.shards[self.index.shard[row]],
        )


def _jpeg_at(path: Path, offset: int, camera: int, where: str) -> bytes:
    return camera_jpeg(read_record_at(path, offset), camera, where)


def _plan_labels(f: E2EFrame) -> PlanLabels:
    future = None
    if f.future is not None and len(f.future.x):
        xy = f.future.xy[:RATED_STEPS]
        future = np.concatenate([xy, np.repeat(xy[-1:], RATED_STEPS - len(xy), axis=0)])
    for k, p in enumerate(f.preferences):
        # -1 is the release's placeholder; any other score outside 0-10 is corrupt, and
        # dropping it would lose a rated trajectory (the expert's among them) unnoticed.
        if p.score is not None and p.score != -1 and not 0 <= p.score <= 10:
            raise SourceError(
                f"frame {f.name}: preference {k} has score {p.score:g}, neither a rating "
                "(0-10) nor the placeholder -1"
            )
    valid = [p for p in f.preferences if p.score is not None and 0 <= p.score <= 10 and len(p.x)]
    rated = {}
    if valid:
        xy, scores, points = normalize_rated([p.xy for p in valid], [p.score for p in valid])
        rated = {"rated_xy": xy, "rated_scores": scores, "rated_points": points}
    speed = None
    if f.past is not None and len(f.past.vx) and len(f.past.vy):
        speed = float(math.hypot(f.past.vx[-1], f.past.vy[-1]))
    return PlanLabels(f.name, future, rated_entries=len(f.preferences), speed_mps=speed, **rated)


def _track(
    frames: list[E2EFrame], samples: list[Samples], poses: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ego path in the sequence's frame: the first frame's past, every frame, the last
    frame's future; (T,) int64 us, (T, 2) m, (T,) rad."""
    first, last = samples[0], samples[-1]
    t0, t1 = frames[0].index * FRAME_DT_S, frames[-1].index * FRAME_DT_S
    before = first.t_s < -1e-9
    after = last.t_s > 1e-9
    t = np.concatenate(
        [t0 + first.t_s[before], [f.index * FRAME_DT_S for f in frames], t1 + last.t_s[after]]
    )
    xy = np.concatenate(
        [to_world(poses[0], first.xy[before]), poses[:, :2], to_world(poses[-1], last.xy[after])]
    )
    yaw_frames = poses[:, 2]
    yaw = np.concatenate(
        [
            _path_yaw(xy[: before.sum() + 1], yaw_frames[0], backwards=True)[:-1],
            yaw_frames,
            _path_yaw(xy[len(xy) - after.sum() - 1 :], yaw_frames[-1], backwards=False)[1:],
        ]
    )
    times = np.round(t * 1e6).astype(np.int64)
    return times, xy, yaw


def _path_yaw(xy: np.ndarray, anchor: float, *, backwards: bool) -> np.ndarray:
    """Headings along a path piece that ends (``backwards``) or starts at a frame whose
    heading is ``anchor``: the direction of motion, the anchor's while standing still."""
    n = len(xy)
    yaw = np.full(n, anchor, np.float64)
    order = range(n - 2, -1, -1) if backwards else range(1, n)
    for i in order:
        j = i + 1 if backwards else i - 1
        d = xy[j] - xy[i] if backwards else xy[i] - xy[j]
        if math.hypot(*d) > 0.05:
            a = math.atan2(d[1], d[0])
            yaw[i] = yaw[j] + math.remainder(a - yaw[j], 2 * math.pi)
        else:
            yaw[i] = yaw[j]
    return yaw


def _read_clusters(root: Path) -> dict[str, str]:
    """Sequence id -> scenario cluster from the release's side file, when it is there."""
    path = next(iter(sorted(root.rglob(CLUSTER_FILE))), None)
    if path is None:
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SourceError(f"{path}: not readable JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise SourceError(f"{path}: expected an object of sequence id -> cluster")
    out = {}
    for seq, value in data.items():
        name = value.get("scenario_cluster") if isinstance(value, dict) else value
        if not isinstance(name, str):
            raise SourceError(f"{path}: sequence {seq}: no scenario_cluster name")
        out[str(seq)] = name
    return out
