"""What the map says around the ego, in words, from a record's vector-map columns
(``export --map-text``): for a model without a map encoder.

:func:`map_facts` reads, in the ego frame (x ahead, y left, m):

- ``lanes``: the lane centrelines that cross the ego's lateral line (x = 0) heading within
  45 degrees of the ego's heading, anywhere in the window: the lanes going the ego's way;
- ``junction_m``: along the ego's lane (the nearest of those within 2.5 m of the ego)
  and its single successors, where a lane ends in two or more successors or its
  successor has two or more predecessors (lanes split or merge there): that end's x;
- ``crossing_m`` / ``stop_line_m``: the nearest pedestrian crossing / stop line ahead
  that meets the ego's corridor (|y| <= 2 m): its nearest x.

None for "none within the window" (``reach_m`` ahead). The phrasing is the conversation
template's (``map_text``, ``map_phrases``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from nova_data.map_elements import MAP_VECTOR_CLASSES

__all__ = ["MAP_TEXT_COLUMNS", "MapFacts", "map_facts"]

MAP_TEXT_COLUMNS = (
    "map_vec_points",
    "map_vec_valid",
    "map_vec_class",
    "map_vec_successors",
    "map_vec_predecessors",
)
EGO_LANE_M = 2.5  # the ego's lane passes this close to it
CORRIDOR_M = 2.0  # half the width ahead a crossing or stop line must meet
MAX_HEADING_RAD = np.pi / 4
_LANE, _CROSSING, _STOP = (
    MAP_VECTOR_CLASSES.index(n) for n in ("lane_centerline", "ped_crossing", "stop_line")
)


@dataclass(frozen=True)
class MapFacts:
    lanes: int
    junction_m: float | None
    crossing_m: float | None
    stop_line_m: float | None


def _crossing_x0(points: np.ndarray) -> float | None:
    """y where the polyline crosses x = 0 going forward (within 45 degrees), else None."""
    d = np.diff(points, axis=0)
    a, b = points[:-1, 0], points[1:, 0]
    hit = np.flatnonzero(
        (a <= 0.0) & (b > 0.0) & (np.abs(np.arctan2(d[:, 1], d[:, 0])) < MAX_HEADING_RAD)
    )
    if not len(hit):
        return None
    i = hit[0]
    t = -a[i] / (b[i] - a[i])
    return float(points[i, 1] + t * d[i, 1])


def _junction(record: dict[str, Any], start: int) -> float | None:
    succ, pred = record["map_vec_successors"], record["map_vec_predecessors"]
    row, seen = start, set()
    while row not in seen:
        seen.add(row)
        nxt = succ[row][succ[row] >= 0]
        if len(nxt) >= 2 or any((pred[j] >= 0).sum() >= 2 for j in nxt):
            return max(float(record["map_vec_points"][row][-1, 0]), 0.0)
        if len(nxt) != 1:
            return None  # the lane leaves the window (or ends) before a junction
        row = int(nxt[0])
    return None


def _nearest_ahead(record: dict[str, Any], rows: np.ndarray, reach_m: float) -> float | None:
    corridor = shapely.box(0.0, -CORRIDOR_M, reach_m, CORRIDOR_M)
    best = None
    for k in rows:
        pts = record["map_vec_points"][k].astype(np.float64)
        part = shapely.intersection(shapely.Polygon(pts).buffer(0), corridor)
        if not part.is_empty:
            x = float(part.bounds[0])
            best = x if best is None else min(best, x)
    return best


def map_facts(record: dict[str, Any], reach_m: float) -> MapFacts:
    """The facts of one decoded record (its :data:`MAP_TEXT_COLUMNS`)."""
    valid = np.asarray(record["map_vec_valid"], bool)
    cls = np.asarray(record["map_vec_class"])
    lanes = np.flatnonzero(valid & (cls == _LANE))
    at_ego = {}
    for k in lanes:
        y = _crossing_x0(record["map_vec_points"][k].astype(np.float64))
        if y is not None:
            at_ego[int(k)] = y
    near = [k for k, y in at_ego.items() if abs(y) <= EGO_LANE_M]
    ego_lane = min(near, key=lambda k: abs(at_ego[k])) if near else None
    return MapFacts(
        lanes=len(at_ego),
        junction_m=None if ego_lane is None else _junction(record, ego_lane),
        crossing_m=_nearest_ahead(record, np.flatnonzero(valid & (cls == _CROSSING)), reach_m),
        stop_line_m=_nearest_ahead(record, np.flatnonzero(valid & (cls == _STOP)), reach_m),
    )
