"""nuScenes CAN bus expansion: steering and speed aligned to key frames by nearest utime."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nova_data.errors import SourceError
from nova_data.log_objects import CanState
from nova_data.sources.nuscenes.tables import read_json

__all__ = ["CanBus", "load_can"]


@dataclass(frozen=True)
class CanBus:
    """steeranglefeedback (rad, positive left) and vehicle speed (m/s) time series."""

    steer_utime: np.ndarray
    steer_rad: np.ndarray
    speed_utime: np.ndarray
    speed_mps: np.ndarray

    def at(self, utime: int) -> CanState:
        i = int(np.argmin(np.abs(self.steer_utime - utime)))
        j = int(np.argmin(np.abs(self.speed_utime - utime)))
        return CanState(
            float(self.steer_rad[i]), float(self.speed_mps[j]), int(self.steer_utime[i])
        )


def load_can(can_dir: Path, scene_name: str) -> CanBus | None:
    """The scene's CAN signals, or None when the expansion has no files for it."""
    steer_path = Path(can_dir) / f"{scene_name}_steeranglefeedback.json"
    monitor_path = Path(can_dir) / f"{scene_name}_vehicle_monitor.json"
    pose_path = Path(can_dir) / f"{scene_name}_pose.json"
    if not steer_path.is_file():
        return None
    steer = _messages(steer_path, ("utime", "value"))
    if monitor_path.is_file():
        speed_msgs = _messages(monitor_path, ("utime", "vehicle_speed"))
        speed = [(m["utime"], m["vehicle_speed"] / 3.6) for m in speed_msgs]
    elif pose_path.is_file():
        pose_msgs = _messages(pose_path, ("utime", "vel"))
        try:
            speed = [(m["utime"], math.hypot(*m["vel"][:2])) for m in pose_msgs]
        except (TypeError, ValueError):
            raise SourceError(f"{pose_path}: 'vel' is not a list of numbers") from None
    else:
        raise SourceError(f"{can_dir}: {scene_name} has steering but no vehicle_monitor or pose")
    utime = np.array([u for u, _ in speed], np.int64)
    if np.any(np.diff(np.array([m["utime"] for m in steer], np.int64)) < 0):
        raise SourceError(f"{steer_path}: utime goes backwards")
    return CanBus(
        np.array([m["utime"] for m in steer], np.int64),
        np.array([m["value"] for m in steer], np.float64),
        utime,
        np.array([v for _, v in speed], np.float64),
    )


def _messages(path: Path, keys: tuple[str, ...]) -> list[dict]:
    """A CAN file's messages: a non-empty list of objects holding ``keys``; the first key
    an integer time, the others numbers (or, for 'vel', a list). SourceError otherwise."""
    messages = read_json(path)
    if not isinstance(messages, list) or not messages:
        raise SourceError(f"{path}: expected a non-empty list of CAN messages")
    for i, m in enumerate(messages):
        if not isinstance(m, dict) or any(k not in m for k in keys):
            raise SourceError(f"{path}: message {i} lacks {[k for k in keys if k not in m]}")
        utime, *rest = (m[k] for k in keys)
        numbers = all(
            isinstance(v, (int, float)) and not isinstance(v, bool)
            for v in rest
            if not isinstance(v, list)
        )
        if isinstance(utime, bool) or not isinstance(utime, int) or not numbers:
            raise SourceError(f"{path}: message {i} has a non-numeric {keys}")
    return messages
