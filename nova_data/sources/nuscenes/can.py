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
    steer = read_json(steer_path)
    if not steer:
        raise SourceError(f"{steer_path}: no messages")
    if monitor_path.is_file():
        speed_msgs = read_json(monitor_path)
        speed = [(m["utime"], m["vehicle_speed"] / 3.6) for m in speed_msgs]
    elif pose_path.is_file():
        speed = [(m["utime"], math.hypot(*m["vel"][:2])) for m in read_json(pose_path)]
    else:
        raise SourceError(f"{can_dir}: {scene_name} has steering but no vehicle_monitor or pose")
    return CanBus(
        np.array([m["utime"] for m in steer], np.int64),
        np.array([m["value"] for m in steer], np.float64),
        np.array([u for u, _ in speed], np.int64),
        np.array([v for _, v in speed]),
    )
