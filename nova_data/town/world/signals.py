"""Traffic-signal heads the sensors see: where each light hangs and the colour it shows.

Every TRAFFIC_LIGHT stop line has one head hung over the middle of its junction (as on
a span wire), above the approach's lanes and facing the approaching traffic: a driver
waiting at the line still has it in view ~22 m ahead, 9 deg above the horizon (a
kerb-side light beside the line leaves the front camera's field of view in the last
metres, a far-side one across the town's 32 m junctions is twice as far). The head is a
dark housing with a lamp plate on its front face painted in the state's colour; from
behind or from the side the housing hides the plate. Heads are drawn larger than real
ones (a 0.9 x 2.0 m plate, about a backplate and a half) so that the reference model's
64 px camera still resolves the colour at braking distance (1.5 x 6 px at 30 m). The
light's state comes from :func:`light_phase`, the same clock the town's drivers and the
closed-loop rule check obey.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nova_data.town.world.network import RoadNetwork
from nova_data.town.world.polyline import heading_at, point_at

__all__ = [
    "ALL_RED_S",
    "GREEN_S",
    "HEAD_HEIGHT_M",
    "HOUSING_LWH",
    "HOUSING_RGB",
    "LAMP_RGB",
    "PLATE_LWH",
    "YELLOW_S",
    "LightsAhead",
    "SignalHead",
    "light_phase",
    "signal_heads",
]

GREEN_S, YELLOW_S, ALL_RED_S = 7.0, 2.0, 1.0
HEAD_HEIGHT_M = 5.0  # centre of the head above the road
HOUSING_LWH = (0.5, 1.0, 2.1)  # depth along the facing direction, width, height (m)
PLATE_LWH = (0.06, 0.9, 2.0)
HOUSING_RGB = (35, 35, 38)
LAMP_RGB = {"RED": (235, 30, 25), "YELLOW": (245, 190, 20), "GREEN": (30, 215, 70)}


@dataclass(frozen=True)
class SignalHead:
    """The head of the light at ``line_id``: centre (x, y, z) m in the world, ``yaw_rad``
    the direction its lamps face (towards the approaching traffic)."""

    line_id: str
    center: tuple[float, float, float]
    yaw_rad: float

    def plate_center(self) -> tuple[float, float, float]:
        """Centre of the lamp plate, on the housing's face towards the traffic."""
        ahead = (HOUSING_LWH[0] + PLATE_LWH[0]) / 2
        x, y, z = self.center
        return (x + ahead * math.cos(self.yaw_rad), y + ahead * math.sin(self.yaw_rad), z)


def light_phase(net: RoadNetwork, line_id: str, t_s: float) -> tuple[str, float]:
    """(GREEN | YELLOW | RED, seconds until it changes) of the light at ``line_id`` at
    scene time ``t_s``: the junction's approaches get green in turn, each for GREEN_S, then
    YELLOW_S and ALL_RED_S, shifted by the junction's phase offset."""
    line = net.stop_lines[line_id]
    junction = net.junctions[line.junction_id]
    period = GREEN_S + YELLOW_S + ALL_RED_S
    cycle = period * junction.degree
    within = ((t_s + junction.phase_offset_s) % cycle - line.approach * period) % cycle
    if within < GREEN_S:
        return "GREEN", GREEN_S - within
    if within < GREEN_S + YELLOW_S:
        return "YELLOW", GREEN_S + YELLOW_S - within
    return "RED", cycle - within


def signal_heads(net: RoadNetwork) -> list[SignalHead]:
    """One head per TRAFFIC_LIGHT stop line, in ``net.stop_lines`` order: above the
    middle of the approach's lanes where they would pass the junction centre (the
    approach's line carried straight on to the centre's projection onto it)."""
    heads = []
    for sid, stop in net.stop_lines.items():
        if stop.kind != "TRAFFIC_LIGHT":
            continue
        points = [point_at(net.lanes[k].centerline, s) for k, s in stop.stop_s_m.items()]
        lane_id = next(iter(stop.stop_s_m))
        h = float(heading_at(net.lanes[lane_id].centerline, stop.stop_s_m[lane_id]))
        direction = np.array([math.cos(h), math.sin(h)])
        at_line = np.mean(points, axis=0)
        to_center = float((net.junctions[stop.junction_id].center[:2] - at_line) @ direction)
        xy = at_line + max(to_center, 0.0) * direction
        heads.append(SignalHead(sid, (float(xy[0]), float(xy[1]), HEAD_HEIGHT_M), h + math.pi))
    return heads


class LightsAhead:
    """Which light a car drives towards: ``LightsAhead(net)(x_m, y_m, yaw_rad, t_s)`` for a
    car at (``x_m``, ``y_m``) world, heading ``yaw_rad``, at scene time ``t_s`` is
    (GREEN | YELLOW | RED, metres before its stop line), or None when no signalled stop line
    lies within ``horizon_m`` ahead. A line counts when the car faces its approach (within
    ~37 deg), is no further than the approach's width plus a lane to its side, and has not
    yet passed it. The side limit is the closed loop's rule check's
    (town/closed_loop._check_stop_lines); the heading limit is tighter (cos 0.8, not 0.5)
    and the distance is from the car's centre, not its front bumper. The nearest such line
    wins. The lines' geometry is computed once, at construction."""

    def __init__(self, net: RoadNetwork, horizon_m: float = 45.0) -> None:
        self.net, self.horizon_m = net, horizon_m
        self.ids: list[str] = []
        points, directions, reach = [], [], []
        for sid, stop in net.stop_lines.items():
            if stop.kind != "TRAFFIC_LIGHT":
                continue
            lane_id = next(iter(stop.stop_s_m))
            lane = net.lanes[lane_id]
            h = float(heading_at(lane.centerline, stop.stop_s_m[lane_id]))
            self.ids.append(sid)
            points.append(point_at(lane.centerline, stop.stop_s_m[lane_id]))
            directions.append((math.cos(h), math.sin(h)))
            reach.append(lane.width_m * (len(stop.stop_s_m) + 1))
        self.points = np.array(points, dtype=np.float64).reshape(-1, 2)
        self.directions = np.array(directions, dtype=np.float64).reshape(-1, 2)
        self.reach = np.array(reach, dtype=np.float64)

    def __call__(
        self, x_m: float, y_m: float, yaw_rad: float, t_s: float
    ) -> tuple[str, float] | None:
        rel = np.array([x_m, y_m]) - self.points
        before = -(rel * self.directions).sum(1)
        across = np.abs(rel[:, 0] * self.directions[:, 1] - rel[:, 1] * self.directions[:, 0])
        facing = self.directions @ np.array([math.cos(yaw_rad), math.sin(yaw_rad)])
        ok = (facing >= 0.8) & (before >= 0.0) & (before <= self.horizon_m) & (across <= self.reach)
        if not ok.any():
            return None
        k = int(np.flatnonzero(ok)[np.argmin(before[ok])])
        return light_phase(self.net, self.ids[k], t_s)[0], float(before[k])
