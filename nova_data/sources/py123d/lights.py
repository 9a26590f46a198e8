"""The record's ``light_ahead`` from a py123d log's ``traffic_light_detections`` (lane id
and status per light, one row per sync row: nuPlan, Waymo motion, CARLA).

py123d states a light by the lane it controls. The light ahead is the first lane with a
stated light along the ego's lane and its successors, within ``horizon_m`` of the ego
along them (45 m, as the town's ``LightsAhead``); the ego's lane is the nearest
centreline within 2 m that runs within 37 deg of its heading (the town's cos 0.8). GREEN,
YELLOW, RED give green, yellow, red; OFF, UNKNOWN and no stated light give none.
"""

from __future__ import annotations

import math

import numpy as np

from nova_data.map_elements import MAP_VECTOR_CLASSES, MapElements

__all__ = ["STATUS", "light_ahead"]

STATUS = {0: "green", 1: "yellow", 2: "red"}  # py123d TrafficLightStatus; OFF 3, UNKNOWN 4
HORIZON_M = 45.0
LANE_REACH_M = 2.0
FACING_COS = 0.8
_LANE = MAP_VECTOR_CLASSES.index("lane_centerline")


def _along(line: np.ndarray, xy: np.ndarray) -> tuple[float, float, float]:
    """(distance to the line, arc length of the nearest point, heading there) of ``xy``."""
    a, b = line[:-1], line[1:]
    d = b - a
    seg = np.maximum((d**2).sum(1), 1e-12)
    t = np.clip(((xy - a) * d).sum(1) / seg, 0.0, 1.0)
    near = a + t[:, None] * d
    dist = np.linalg.norm(near - xy, axis=1)
    k = int(np.argmin(dist))
    s = float(np.linalg.norm(d, axis=1)[:k].sum() + t[k] * math.sqrt(seg[k]))
    return float(dist[k]), s, math.atan2(d[k, 1], d[k, 0])


def light_ahead(
    elements: MapElements,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    lights: dict[str, int],
    horizon_m: float = HORIZON_M,
) -> str:
    """none / green / yellow / red for an ego at (``x_m``, ``y_m``) heading ``yaw_rad``
    (world frame), ``lights`` the lane id -> py123d status of one sync row."""
    xy = np.array([x_m, y_m])
    best = None
    for i in np.flatnonzero(elements.kinds == _LANE):
        line = elements.polyline(int(i))
        if len(line) < 2:
            continue
        dist, s, heading = _along(line, xy)
        ours = dist <= LANE_REACH_M and math.cos(heading - yaw_rad) >= FACING_COS
        if ours and (best is None or dist < best[0]):
            best = (dist, int(i), s)
    if best is None:
        return "none"
    _, start, s0 = best
    # Lanes in the order the ego reaches them (breadth first by distance to their start).
    frontier = [(-s0, start)]
    seen = {start}
    while frontier:
        frontier.sort()
        reach, i = frontier.pop(0)
        if reach > horizon_m:
            break
        status = lights.get(elements.ids[i])
        if status is not None:
            return STATUS.get(status, "none")
        length = float(np.linalg.norm(np.diff(elements.polyline(i), axis=0), axis=1).sum())
        for j in elements.successors(i).tolist():
            if j not in seen:
                seen.add(j)
                frontier.append((reach + length, j))
    return "none"
