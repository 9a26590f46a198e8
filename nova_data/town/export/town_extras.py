"""``town.json``: what the town's nuScenes export knows that no nuScenes table holds.

The town writes it beside its tables, and the town source (:mod:`nova_data.town.source`)
reads it, so that reading the export needs no simulator::

    {"format": 1,
     "ego_dimensions_m": [length, width, rear overhang],     (the town's ego car, m)
     "light_ahead": {"<sample token>": "none" | "green" | "yellow" | "red", ...}}

``light_ahead`` is the state of the light each key frame drives towards
(:class:`nova_data.town.world.signals.LightsAhead`), evaluated at the key frame's ego pose as
the export writes it (its LIDAR_TOP sample_data's ego_pose row) and at the sample's scene
time: the pose and time a reader of the tables gets.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nova_data.contract import LIGHT_STATES
from nova_data.errors import SourceError
from nova_data.geometry import SE3

__all__ = ["EXTRAS_FILE", "TownExtras", "read_town_extras", "town_extras"]

EXTRAS_FILE = "town.json"
FORMAT = 1


@dataclass(frozen=True)
class TownExtras:
    """``town.json`` read: the ego box (length, width, rear overhang, m) and the light
    ahead of each key frame by sample token."""

    ego_dimensions_m: tuple[float, float, float]
    light_ahead: dict[str, str]
    where: str = EXTRAS_FILE

    def light_ahead_of(self, sample_token: str) -> str:
        if sample_token not in self.light_ahead:
            raise SourceError(f"{self.where}: no light state for sample {sample_token}")
        return self.light_ahead[sample_token]


def town_extras(
    tables: dict[str, list[dict[str, Any]]],
    lights: Callable[[float, float, float, float], tuple[str, float] | None],
    car: Any,
    scene_time_s: Callable[[int], float],
) -> dict[str, Any]:
    """``town.json``'s content for an export's ``tables`` (name -> rows), the town's
    ``lights`` (a LightsAhead: x, y in m, yaw in rad, scene time in s), ``car`` (its
    DriverParams) and the export's clock (``scene_time_s``: timestamp in us -> s)."""
    lidar_calib = {
        r["token"] for r in tables["calibrated_sensor"] if _channel(tables, r) == "LIDAR_TOP"
    }
    key_lidar = {
        r["sample_token"]: r
        for r in tables["sample_data"]
        if r["is_key_frame"] and r["calibrated_sensor_token"] in lidar_calib
    }
    poses = {r["token"]: r for r in tables["ego_pose"]}
    states = {}
    for sample in tables["sample"]:
        pose = poses[key_lidar[sample["token"]]["ego_pose_token"]]
        world_from_ego = SE3.from_quaternion(
            np.asarray(pose["rotation"], np.float64), np.asarray(pose["translation"], np.float64)
        )
        x, y = (float(v) for v in world_from_ego.translation[:2])
        ahead = lights(x, y, world_from_ego.yaw_rad, scene_time_s(sample["timestamp"]))
        states[sample["token"]] = "none" if ahead is None else ahead[0].lower()
    return {
        "format": FORMAT,
        "ego_dimensions_m": [car.length_m, car.width_m, car.rear_overhang_m],
        "light_ahead": states,
    }


def _channel(tables: dict[str, list[dict[str, Any]]], calib: dict[str, Any]) -> str:
    sensors = {r["token"]: r["channel"] for r in tables["sensor"]}
    return sensors[calib["sensor_token"]]


def read_town_extras(root: Path) -> TownExtras:
    """``<root>/town.json``, checked; SourceError names the file and what is wrong."""
    path = Path(root) / EXTRAS_FILE
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise SourceError(
            f"{path}: missing: not a town export of this version (synthesise it again)"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SourceError(f"{path}: unreadable ({exc})") from None
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise SourceError(f"{path}: not a format-{FORMAT} town.json")
    dims = raw.get("ego_dimensions_m")
    lights = raw.get("light_ahead")
    if not (
        isinstance(dims, list)
        and len(dims) == 3
        and all(isinstance(d, (int, float)) and np.isfinite(d) and d >= 0 for d in dims)
    ):
        raise SourceError(f"{path}: ego_dimensions_m is not 3 sizes in m")
    if not isinstance(lights, dict) or not all(v in LIGHT_STATES for v in lights.values()):
        raise SourceError(f"{path}: light_ahead is not sample token -> one of {LIGHT_STATES}")
    return TownExtras(tuple(float(d) for d in dims), dict(lights), str(path))
