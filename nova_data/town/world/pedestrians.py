"""Pedestrians that cross the road at crosswalks, back and forth, yielding to close cars."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

__all__ = ["Pedestrian", "crossing_line"]


def crossing_line(crosswalk: shapely.Polygon, road_heading_rad: float) -> NDArray[np.float64]:
    """(2, 2) walk line across ``crosswalk`` (perpendicular to the road), 1 m onto each kerb."""
    c = np.array(crosswalk.centroid.coords[0])
    n = np.array([-math.sin(road_heading_rad), math.cos(road_heading_rad)])
    coords = np.array(crosswalk.exterior.coords)
    half = np.abs((coords - c) @ n).max() + 1.0
    return np.stack([c - half * n, c + half * n])


@dataclass
class Pedestrian:
    """Walks ``line`` (2, 2) from end to end at ``speed_mps``, waiting ``wait_s`` at each kerb.

    ``u_m`` is the distance walked from ``line[0]``; ``direction`` +1 / -1.
    """

    pid: str
    crosswalk_id: str
    line: NDArray[np.float64]
    speed_mps: float
    wait_s: float
    u_m: float = 0.0
    direction: int = 1
    waiting_s: float = 0.0
    walking: bool = False

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.line[1] - self.line[0]))

    @property
    def xy(self) -> NDArray[np.float64]:
        unit = (self.line[1] - self.line[0]) / self.length_m
        return self.line[0] + self.u_m * unit

    @property
    def yaw_rad(self) -> float:
        d = (self.line[1] - self.line[0]) * self.direction
        return math.atan2(d[1], d[0])

    @property
    def velocity(self) -> float:
        return self.speed_mps if self.walking else 0.0

    def step(self, dt: float, road_busy: bool) -> None:
        """Advance ``dt`` s; ``road_busy``: a moving vehicle is close, so do not step out."""
        if not self.walking:
            self.waiting_s += dt
            if self.waiting_s >= self.wait_s and not road_busy:
                self.walking, self.waiting_s = True, 0.0
            return
        self.u_m += self.direction * self.speed_mps * dt
        if self.u_m >= self.length_m or self.u_m <= 0.0:
            self.u_m = float(np.clip(self.u_m, 0.0, self.length_m))
            self.direction = -self.direction
            self.walking = False
