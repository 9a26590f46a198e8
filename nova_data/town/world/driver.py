"""The driver model shared by the expert ego and the traffic: pure pursuit + IDM + rules.

A :class:`Vehicle` follows its :class:`Route` with pure-pursuit steering and an Intelligent
Driver Model speed law, treating as leaders: obstacles in its corridor (vehicles, parked
cars, pedestrians), stop lines at red / yellow lights, stop signs until it has stopped and
holds the junction, and (for the ego) the end of its route. Dynamics: kinematic bicycle
about the rear axle. Units: metres, seconds, radians; world frame x east, y north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.town.world.route import ROUTE_STEP_M, Route

__all__ = ["DriverParams", "Vehicle", "VehicleState"]


@dataclass(frozen=True)
class DriverParams:
    wheelbase_m: float = 2.588  # Renault Zoe (nuScenes)
    length_m: float = 4.5
    width_m: float = 1.9
    rear_overhang_m: float = 0.9  # rear bumper to rear axle
    max_accel: float = 1.6
    comfort_decel: float = 2.5
    max_decel: float = 7.0
    lateral_accel: float = 2.0
    headway_s: float = 1.2
    min_gap_m: float = 2.0
    max_steer_rad: float = 0.6
    max_steer_rate: float = 0.8

    @property
    def front_m(self) -> float:
        """Rear axle to front bumper, m."""
        return self.length_m - self.rear_overhang_m

    @property
    def center_offset_m(self) -> float:
        """Rear axle to box centre along x, m."""
        return self.length_m / 2 - self.rear_overhang_m


@dataclass
class VehicleState:
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float = 0.0
    steer_rad: float = 0.0
    accel_mps2: float = 0.0
    yaw_rate_rps: float = 0.0


class Vehicle:
    """One driven vehicle. ``stop_at_end``: brake to a halt at the route's end (the ego)."""

    def __init__(
        self,
        vid: str,
        route: Route,
        state: VehicleState,
        speed_limit_mps: float,
        params: DriverParams = DriverParams(),
        stop_at_end: bool = False,
    ) -> None:
        self.vid = vid
        self.route = route
        self.state = state
        self.params = params
        self.speed_limit = speed_limit_mps
        self.stop_at_end = stop_at_end
        self.s_m = route.locate(np.array([state.x_m, state.y_m]), 0.0)
        self.cleared: set[str] = set()  # stop lines this vehicle may pass
        self.stopped_since: dict[str, float] = {}

    @property
    def box_center(self) -> NDArray[np.float64]:
        c = self.params.center_offset_m
        st = self.state
        return np.array([st.x_m + c * math.cos(st.yaw_rad), st.y_m + c * math.sin(st.yaw_rad)])

    def plan(self, t_s: float, obstacles: NDArray[np.float64], world) -> tuple[float, float]:
        """(steering rad, acceleration m/s^2) for this step.

        ``obstacles``: (M, 5, 3) for M obstacles: 5 footprint sample points (centre + 4
        corners) with columns x, y, speed (the speed repeated); this vehicle excluded.
        """
        p, st = self.params, self.state
        v = st.speed_mps
        leaders: list[tuple[float, float, float]] = []  # (gap m, leader speed, min gap)
        horizon = 8.0 + 3.0 * v + v * v / (2 * p.comfort_decel)
        i0, i1 = self.route.index_at(self.s_m), self.route.index_at(self.s_m + p.front_m + horizon)
        if len(obstacles) and i1 > i0:
            path = self.route.points[i0 : i1 + 1]
            d = np.linalg.norm(obstacles[:, :, None, :2] - path[None, None], axis=-1)
            hit = d < (p.width_m / 2 + 0.4)
            for m in np.flatnonzero(hit.any(axis=(1, 2))):
                k = int(np.argmax(hit[m].any(axis=0)))
                gap = k * ROUTE_STEP_M - p.front_m
                if gap > -p.length_m:
                    leaders.append((max(gap, 0.0), float(obstacles[m, 0, 2]), p.min_gap_m))
        for s_stop, line_id in self.route.stops:
            gap = s_stop - (self.s_m + p.front_m)
            if gap < -1.0 or gap > horizon or line_id in self.cleared:
                continue
            if not world.may_pass(self, line_id, gap, t_s):
                leaders.append((max(gap, 0.0), 0.0, 0.3))
        if self.stop_at_end:
            leaders.append((max(self.route.length_m - self.s_m, 0.0), 0.0, 0.0))
        k_ahead = np.abs(self.route.curvature[i0 : max(i1, i0 + 1)]).max()
        v_des = min(self.speed_limit, math.sqrt(p.lateral_accel / max(k_ahead, 1e-4)))
        accel = p.max_accel * (1.0 - (v / max(v_des, 0.1)) ** 4)
        sqrt_ab = 2.0 * math.sqrt(p.max_accel * p.comfort_decel)
        for gap, v_lead, s0 in leaders:
            s_star = s0 + max(0.0, v * p.headway_s + v * (v - v_lead) / sqrt_ab)
            accel = min(accel, p.max_accel - p.max_accel * (s_star / max(gap, 0.05)) ** 2)
        return self._pursuit(), float(np.clip(accel, -p.max_decel, p.max_accel))

    def _pursuit(self) -> float:
        p, st = self.params, self.state
        lookahead = float(np.clip(2.5 + 0.6 * st.speed_mps, 4.0, 12.0))
        target = self.route.points[self.route.index_at(self.s_m + lookahead)]
        dx, dy = target[0] - st.x_m, target[1] - st.y_m
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        dist = max(math.hypot(lx, ly), 1.0)
        return math.atan(2.0 * p.wheelbase_m * ly / (dist * dist))

    def advance(self, steer_cmd: float, accel: float, dt: float) -> None:
        """Integrate the bicycle model one step with rate-limited steering."""
        p, st = self.params, self.state
        max_delta = p.max_steer_rate * dt
        steer = st.steer_rad + float(np.clip(steer_cmd - st.steer_rad, -max_delta, max_delta))
        steer = float(np.clip(steer, -p.max_steer_rad, p.max_steer_rad))
        self.set_motion(steer, max(st.speed_mps + accel * dt, 0.0), dt)

    def set_motion(self, steer: float, speed: float, dt: float) -> None:
        """Drive one step at road-wheel angle ``steer`` (rad) ending at ``speed`` (m/s)."""
        st = self.state
        v_mean = 0.5 * (st.speed_mps + speed)
        yaw_rate = v_mean * math.tan(steer) / self.params.wheelbase_m
        heading = st.yaw_rad + 0.5 * yaw_rate * dt
        st.x_m += v_mean * math.cos(heading) * dt
        st.y_m += v_mean * math.sin(heading) * dt
        st.yaw_rad = math.atan2(
            math.sin(st.yaw_rad + yaw_rate * dt), math.cos(st.yaw_rad + yaw_rate * dt)
        )
        st.accel_mps2 = (speed - st.speed_mps) / dt
        st.speed_mps = speed
        st.steer_rad = steer
        st.yaw_rate_rps = yaw_rate
        self.s_m = self.route.locate(np.array([st.x_m, st.y_m]), self.s_m)
