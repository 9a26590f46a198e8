"""The route's goal forms besides the waypoint: driving command, routing intent, next turn.

All three come from the episode route (an (M, 2) world path, m) and the ego pose:

* **Turns** (:func:`route_turns`, once per route): the route resampled every metre; a
  turn is a run of stations where the heading changes by at least ``turn_angle_deg`` over
  the next ``turn_window_m`` with one sign (counter-clockwise = left). Its station is the
  heading-change-weighted mean station of the run, the middle of the bend for a circular
  arc. A bend gentler than the threshold (radius above ~38 m with the defaults) is road,
  not a turn.
* **Next turn** (value of ``goal_route_turn``: 0 none, 1 left, 2 right) and its distance
  along the route (``goal_route_distance_m``): the first turn whose station lies ahead of
  the ego; with none, the distance left to the route's end.
* **Intent** (``goal_intent``, the values of Waymo's ``EgoIntent.Intent``: 0 UNKNOWN,
  1 GO_STRAIGHT, 2 GO_LEFT, 3 GO_RIGHT): the next turn's direction when it lies within
  ``intent_horizon_m``, else GO_STRAIGHT. UNKNOWN is never derived; it is for sources that
  state no intent.
* **Command** (``goal_command``: 0 turn right, 1 turn left, 2 go straight, the order of the
  nuScenes planning baselines' one-hot command): the lateral offset, in the ego frame, of
  the route point ``ahead_m`` further along the route; left at or above
  ``command_lateral_m``, right at or below its negative, straight between. Built from a
  log, ``ahead_m`` is what the expert drove in the next ``command_horizon_s``, so the
  point is the expert's own future position (the baselines' rule: 3 s, 2 m); in closed
  loop the future is unknown and ``ahead_m`` is the ego's speed times the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "COMMANDS",
    "INTENTS",
    "ROUTE_TURNS",
    "RouteGoal",
    "RouteTurns",
    "route_turns",
]

COMMANDS = ("right", "left", "straight")  # goal_command values
INTENTS = ("UNKNOWN", "GO_STRAIGHT", "GO_LEFT", "GO_RIGHT")  # goal_intent values
ROUTE_TURNS = ("none", "left", "right")  # goal_route_turn values
_STATION_STEP_M = 1.0


@dataclass(frozen=True)
class RouteGoal:
    """The route goal at one ego pose: ``command`` (index of COMMANDS), ``intent`` (of
    INTENTS), ``turn`` (of ROUTE_TURNS) and ``distance_m`` (to that turn, or to the
    route's end when ``turn`` is 0), along the route, m."""

    command: int
    intent: int
    turn: int
    distance_m: float


@dataclass(frozen=True)
class RouteTurns:
    """A route's turns: ``stations_m`` (N,) float64 arc length of each turn, increasing;
    ``directions`` (N,) int8 (1 left, 2 right); ``length_m`` the route's length."""

    path_xy: NDArray[np.float64]
    arclength_m: NDArray[np.float64]
    stations_m: NDArray[np.float64]
    directions: NDArray[np.int8]
    length_m: float

    def at(
        self,
        s_ego_m: float,
        ego_xy,
        ego_yaw_rad: float,
        ahead_m: float,
        *,
        intent_horizon_m: float,
        command_lateral_m: float,
    ) -> RouteGoal:
        """The route goal of an ego at arc length ``s_ego_m``, world position ``ego_xy``
        and heading ``ego_yaw_rad``; ``ahead_m``: how far along the route the command
        looks (see the module docstring)."""
        k = int(np.searchsorted(self.stations_m, s_ego_m, side="right"))
        if k < len(self.stations_m):
            turn, distance = int(self.directions[k]), float(self.stations_m[k] - s_ego_m)
        else:
            turn, distance = 0, max(self.length_m - s_ego_m, 0.0)
        intent = INTENTS.index("GO_STRAIGHT")
        if turn and distance <= intent_horizon_m:
            intent = INTENTS.index("GO_LEFT" if turn == 1 else "GO_RIGHT")
        target = min(max(s_ego_m + max(ahead_m, 0.0), 0.0), self.length_m)
        tx = np.interp(target, self.arclength_m, self.path_xy[:, 0]) - ego_xy[0]
        ty = np.interp(target, self.arclength_m, self.path_xy[:, 1]) - ego_xy[1]
        lateral = -math.sin(ego_yaw_rad) * tx + math.cos(ego_yaw_rad) * ty  # ego y, left +
        if lateral >= command_lateral_m:
            command = COMMANDS.index("left")
        elif lateral <= -command_lateral_m:
            command = COMMANDS.index("right")
        else:
            command = COMMANDS.index("straight")
        return RouteGoal(command, intent, turn, distance)


def route_turns(
    path_xy: NDArray[np.float64], turn_angle_deg: float, turn_window_m: float
) -> RouteTurns:
    """The turns of an (M, 2) world path (see the module docstring)."""
    path = np.asarray(path_xy, np.float64)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(s[-1])
    none = RouteTurns(path, s, np.zeros(0), np.zeros(0, np.int8), length)
    stations = np.arange(0.0, length + 1e-9, _STATION_STEP_M)
    w = max(round(turn_window_m / _STATION_STEP_M), 1)
    if len(stations) < w + 2:
        return none
    # np.interp needs increasing abscissae: a stop repeats a point (zero-length segments).
    keep = np.concatenate([[True], seg > 1e-9])
    x = np.interp(stations, s[keep], path[keep, 0])
    y = np.interp(stations, s[keep], path[keep, 1])
    heading = np.unwrap(np.arctan2(np.diff(y), np.diff(x)))  # segment j: stations j..j+1
    dh = np.diff(heading)  # at station j + 1
    change = heading[w:] - heading[:-w]  # over segments i..i+w: dh[i .. i+w-1]
    sign = np.where(np.abs(change) >= math.radians(turn_angle_deg), np.sign(change), 0.0)
    found_s, found_dir = [], []
    i = 0
    while i < len(sign):
        if sign[i] == 0:
            i += 1
            continue
        j = i
        while j + 1 < len(sign) and sign[j + 1] == sign[i]:
            j += 1
        part = dh[i : j + w]
        weight = np.where(np.sign(part) == sign[i], np.abs(part), 0.0)
        at = stations[i + 1 : j + w + 1]
        found_s.append(float((weight * at).sum() / weight.sum()))
        found_dir.append(1 if sign[i] > 0 else 2)
        i = j + 1
    return RouteTurns(path, s, np.array(found_s, np.float64), np.array(found_dir, np.int8), length)
