"""The town (static, one per seed and location) and a world (its traffic for one scene).

A :class:`Town` holds the road network and map layout; a :class:`World` adds the ego (an
expert :class:`Vehicle` with a planned route to a goal), traffic, pedestrians and traffic
lights, and advances them together with :meth:`World.step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig
from nova_data.town.world.drift import EgoDrift
from nova_data.town.world.driver import Vehicle, VehicleState
from nova_data.town.world.layout import CAR_SIZE_LWH, PED_SIZE_LWH, TownLayout, build_layout
from nova_data.town.world.network import JUNCTION_RADIUS_M, RoadNetwork, generate_network
from nova_data.town.world.pedestrians import Pedestrian, crossing_line
from nova_data.town.world.polyline import heading_at, point_at
from nova_data.town.world.route import Route
from nova_data.town.world.signals import light_phase

__all__ = ["TOWN_ORIGIN_M", "ActorBox", "Town", "World"]

TOWN_ORIGIN_M = (320.0, 310.0)  # where the south-west junction sits in the map canvas


@dataclass(frozen=True)
class Town:
    config: TownConfig
    seed: int
    network: RoadNetwork
    layout: TownLayout

    @classmethod
    def generate(cls, config: TownConfig, seed: int) -> Town:
        rng = np.random.default_rng([seed, 0x70E1])
        net = generate_network(rng, config, np.array(TOWN_ORIGIN_M))
        return cls(config, seed, net, build_layout(rng, net, config.parked_per_road))


@dataclass(frozen=True)
class ActorBox:
    """A box at one time: centre (x, y, z) m world, size (l, w, h) m, yaw rad, velocity m/s."""

    actor_id: str
    kind: str  # car | parked_car | pedestrian
    center: tuple[float, float, float]
    size_lwh: tuple[float, float, float]
    yaw_rad: float
    velocity: tuple[float, float]


class World:
    """Traffic of one scene. ``scene_seed`` draws the ego's start and goal and the traffic."""

    def __init__(self, town: Town, scene_seed: int, *, ego_route: Route | None = None) -> None:
        self.town = town
        self.cfg = town.config
        self.net = town.network
        self.rng = np.random.default_rng([town.seed, scene_seed, 0x5CE])
        self.t_s = 0.0
        self.holder: dict[int, tuple[str, float]] = {}
        self.arrivals: dict[int, dict[str, float]] = {}
        self.vehicles: list[Vehicle] = []
        self._parked_samples: np.ndarray | None = None
        self.ego = self._spawn_ego(ego_route)
        self.vehicles.append(self.ego)
        for k in range(self.cfg.vehicles):
            npc = self._spawn_npc(f"car-{k}")
            if npc is not None:
                self.vehicles.append(npc)
        self.pedestrians = self._spawn_pedestrians()
        self.drift = (
            EgoDrift(np.random.default_rng([town.seed, scene_seed, 0xD21F]), self.cfg.ego_drift_m)
            if self.cfg.ego_drift_m > 0
            else None
        )

    # ---- spawning -------------------------------------------------------------------------
    def _road_lanes(self) -> list[str]:
        return sorted(k for k, lane in self.net.lanes.items() if not lane.is_connector)

    def _free_spot(self, lane_id: str, clearance_m: float) -> float | None:
        lane = self.net.lanes[lane_id]
        if lane.length_m < 30.0:
            return None
        s = float(self.rng.uniform(5.0, lane.length_m - 14.0))
        xy = point_at(lane.centerline, s)
        if any(np.linalg.norm(v.box_center - xy) < clearance_m for v in self.vehicles):
            return None
        return s

    def _state_at(self, lane_id: str, s: float) -> VehicleState:
        line = self.net.lanes[lane_id].centerline
        xy = point_at(line, s)
        return VehicleState(float(xy[0]), float(xy[1]), float(heading_at(line, s)))

    def _random_walk(self, lane_id: str, length_m: float) -> list[str]:
        lanes, total = [lane_id], 0.0
        while total < length_m:
            nxt = self.net.successors[lanes[-1]]
            if not nxt:
                break
            lanes.append(nxt[int(self.rng.integers(len(nxt)))])
            total += self.net.lanes[lanes[-1]].length_m
        return lanes

    def _spawn_ego(self, ego_route: Route | None) -> Vehicle:
        if ego_route is not None:
            state = self._state_at(ego_route.lane_ids[0], 0.0)
            xy = ego_route.points[0]
            state.x_m, state.y_m = float(xy[0]), float(xy[1])
            state.yaw_rad = float(heading_at(ego_route.points, 0.0))
            return Vehicle("ego", ego_route, state, self.cfg.speed_limit_mps, stop_at_end=True)
        lanes = self._road_lanes()
        for _ in range(200):
            start = lanes[int(self.rng.integers(len(lanes)))]
            s0 = self._free_spot(start, 0.0)
            if s0 is None:
                continue
            walk = self._random_walk(start, float(self.rng.uniform(*self.cfg.route_length_m)))
            goal = walk[-1]
            if self.net.lanes[goal].is_connector or goal == start:
                continue
            route_ids = self.net.shortest_route(start, goal)
            goal_s = float(self.rng.uniform(5.0, self.net.lanes[goal].length_m - 14.0))
            route = Route(self.net, route_ids, s0, goal_s)
            lo, hi = self.cfg.route_length_m
            if lo * 0.6 <= route.length_m <= hi * 1.2:
                state = self._state_at(start, s0)
                return Vehicle("ego", route, state, self.cfg.speed_limit_mps, stop_at_end=True)
        raise ConfigError("could not place the ego: the town is too small for route_length_m")

    def _spawn_npc(self, vid: str) -> Vehicle | None:
        lanes = self._road_lanes()
        for _ in range(30):
            lane = lanes[int(self.rng.integers(len(lanes)))]
            s0 = self._free_spot(lane, 14.0)
            if s0 is None:
                continue
            need = self.cfg.speed_limit_mps * self.cfg.scene_duration_s + 80.0
            route = Route(self.net, self._random_walk(lane, need), s0)
            state = self._state_at(lane, s0)
            state.speed_mps = float(self.rng.uniform(0.0, 6.0))
            limit = self.cfg.speed_limit_mps * float(self.rng.uniform(0.75, 1.0))
            return Vehicle(vid, route, state, limit)
        return None

    def _spawn_pedestrians(self) -> list[Pedestrian]:
        crossings = self.town.layout.ped_crossings
        peds = []
        if not crossings:
            return peds
        order = self.rng.permutation(len(crossings))
        for k in range(min(self.cfg.pedestrians, len(crossings))):
            cid, poly, rid = crossings[order[k]]
            road = self.net.roads[rid].centerline
            s, _ = _road_s(road, np.array(poly.centroid.coords[0]))
            line = crossing_line(poly, float(heading_at(road, s)))
            ped = Pedestrian(
                f"ped-{k}",
                cid,
                line,
                float(self.rng.uniform(1.1, 1.5)),
                float(self.rng.uniform(1.0, 6.0)),
            )
            ped.waiting_s = float(self.rng.uniform(0.0, ped.wait_s))
            peds.append(ped)
        return peds

    # ---- rules ----------------------------------------------------------------------------
    def light_state(self, line_id: str, t_s: float) -> str:
        """GREEN / YELLOW / RED of the light at ``line_id`` at scene time ``t_s``."""
        return self.light_phase(line_id, t_s)[0]

    def light_phase(self, line_id: str, t_s: float) -> tuple[str, float]:
        """(state, seconds until it changes) of the light at ``line_id`` at ``t_s``."""
        return light_phase(self.net, line_id, t_s)

    def may_pass(self, vehicle: Vehicle, line_id: str, gap_m: float, t_s: float) -> bool:
        line = self.net.stop_lines[line_id]
        if line.kind == "TRAFFIC_LIGHT":
            state, left_s = self.light_phase(line_id, t_s)
            v = vehicle.state.speed_mps
            # Yellow: go only if the front crosses the line before red, or if even hard
            # braking (6 m/s^2) could not stop in time.
            return state == "GREEN" or (
                state == "YELLOW" and (gap_m + 0.5 < v * left_s or gap_m < v * v / 12.0)
            )
        jid = line.junction_id
        waiting = self.arrivals.setdefault(jid, {})
        if vehicle.state.speed_mps < 0.2 and gap_m < 2.5:
            waiting.setdefault(vehicle.vid, t_s)
        arrived = waiting.get(vehicle.vid)
        if (
            arrived is None
            or t_s - arrived < self.town.config.stop_sign_wait_s
            or jid in self.holder
        ):
            return False
        if min(waiting, key=lambda k: (waiting[k], k)) != vehicle.vid:
            return False
        self.holder[jid] = (vehicle.vid, vehicle.s_m)
        del waiting[vehicle.vid]
        vehicle.cleared.add(line_id)
        return True

    def _release_junctions(self) -> None:
        by_id = {v.vid: v for v in self.vehicles}
        for jid, (vid, s_at) in list(self.holder.items()):
            v = by_id[vid]
            centre = self.net.junctions[jid].center
            if v.s_m > s_at + 8.0 and np.linalg.norm(v.box_center - centre) > JUNCTION_RADIUS_M + 4:
                del self.holder[jid]

    # ---- stepping -------------------------------------------------------------------------
    def _static_samples(self) -> np.ndarray:
        if self._parked_samples is None:
            parked = self.town.layout.parked_cars
            self._parked_samples = _samples_many(
                np.array([p.center[:2] for p in parked]).reshape(-1, 2),
                np.array([p.yaw_rad for p in parked]),
                CAR_SIZE_LWH,
                np.zeros(len(parked)),
            )
        return self._parked_samples

    def obstacle_samples(self) -> np.ndarray:
        """(M, 5, 3) footprint samples (centre + corners; x, y, speed) of every obstacle.

        Rows 0 .. len(vehicles) - 1 are the vehicles in order (the ego first).
        """
        cars = _samples_many(
            np.array([v.box_center for v in self.vehicles]),
            np.array([v.state.yaw_rad for v in self.vehicles]),
            CAR_SIZE_LWH,
            np.array([v.state.speed_mps for v in self.vehicles]),
        )
        return np.concatenate([cars, self._static_samples(), self._pedestrian_samples()])

    def _pedestrian_samples(self) -> np.ndarray:
        """(K, 5, 3) footprints drivers keep clear of: each pedestrian where it is and, while
        it walks, where it will be every PED_LOOKAHEAD_STEP_S up to PED_LOOKAHEAD_S ahead
        (a driver yields to someone walking into its path before they reach it), inflated
        to PED_CLEARANCE_M square."""
        centres, yaws = [], []
        for p in self.pedestrians:
            heading = np.array([math.cos(p.yaw_rad), math.sin(p.yaw_rad)])
            ahead = PED_LOOKAHEAD_TIMES_S if p.walking else (0.0,)
            for tau in ahead:
                centres.append(p.xy + heading * p.speed_mps * tau)
                yaws.append(p.yaw_rad)
        return _samples_many(
            np.array(centres).reshape(-1, 2),
            np.array(yaws),
            (PED_CLEARANCE_M, PED_CLEARANCE_M, 0.0),
            np.zeros(len(yaws)),
        )

    def step(self, dt: float, ego_command: tuple[float, float] | None = None) -> None:
        """Advance ``dt`` s. ``ego_command`` (steer rad, speed m/s) overrides the expert."""
        plans = []
        samples = self.obstacle_samples()
        centres = samples[:, 0, :2]
        for k, v in enumerate(self.vehicles):
            if v is self.ego and ego_command is not None:
                plans.append(None)
                continue
            near = (
                np.sum((centres - centres[k]) ** 2, axis=1) < (30.0 + 4.0 * v.state.speed_mps) ** 2
            )
            near[k] = False
            plans.append(v.plan(self.t_s, samples[near], self))
        for v, plan in zip(self.vehicles, plans):
            if plan is None:
                v.set_motion(float(ego_command[0]), max(float(ego_command[1]), 0.0), dt)
            else:
                v.advance(plan[0], plan[1], dt)
        if self.drift is not None and ego_command is None:
            st = self.ego.state
            lateral = self.drift.lateral_speed(self.t_s, st.speed_mps) * dt
            st.x_m -= lateral * math.sin(st.yaw_rad)
            st.y_m += lateral * math.cos(st.yaw_rad)
        for ped in self.pedestrians:
            ped.step(dt, self._road_busy(ped))
        self._release_junctions()
        self.t_s += dt

    def _road_busy(self, ped: Pedestrian) -> bool:
        centre = ped.line.mean(axis=0)
        for v in self.vehicles:
            rel = centre - v.box_center
            dist = float(np.linalg.norm(rel))
            heading = np.array([math.cos(v.state.yaw_rad), math.sin(v.state.yaw_rad)])
            if dist < 7.0 or (dist < 35.0 and v.state.speed_mps > 0.5 and rel @ heading > 0):
                return True
        return False

    def actor_boxes(self, include_ego: bool = False) -> list[ActorBox]:
        """Every dynamic or parked actor now, as world-frame boxes."""
        out = []
        h = CAR_SIZE_LWH[2] / 2
        for v in self.vehicles:
            if v is self.ego and not include_ego:
                continue
            c, st = v.box_center, v.state
            vel = (st.speed_mps * math.cos(st.yaw_rad), st.speed_mps * math.sin(st.yaw_rad))
            out.append(
                ActorBox(v.vid, "car", (float(c[0]), float(c[1]), h), CAR_SIZE_LWH, st.yaw_rad, vel)
            )
        for p in self.town.layout.parked_cars:
            out.append(
                ActorBox(p.box_id, "parked_car", p.center, p.size_lwh, p.yaw_rad, (0.0, 0.0))
            )
        for ped in self.pedestrians:
            xy, yaw = ped.xy, ped.yaw_rad
            vel = (ped.velocity * math.cos(yaw), ped.velocity * math.sin(yaw))
            out.append(
                ActorBox(
                    ped.pid,
                    "pedestrian",
                    (float(xy[0]), float(xy[1]), PED_SIZE_LWH[2] / 2),
                    PED_SIZE_LWH,
                    yaw,
                    vel,
                )
            )
        return out


PED_CLEARANCE_M = 2.6  # side of the square a driver keeps clear around a pedestrian
PED_LOOKAHEAD_TIMES_S = (0.0, 0.5, 1.0, 1.5, 2.0)  # where a walking pedestrian will be


def _samples_many(
    centers: np.ndarray, yaws: np.ndarray, size_lwh, speeds: np.ndarray
) -> np.ndarray:
    """(K, 5, 3): centre and 4 corners of K footprints, with the speed as third column."""
    half = np.array([[0, 0], [1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
    half = half * [size_lwh[0] / 2, size_lwh[1] / 2]
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    x = centers[:, None, 0] + c * half[None, :, 0] - s * half[None, :, 1]
    y = centers[:, None, 1] + s * half[None, :, 0] + c * half[None, :, 1]
    return np.stack([x, y, np.repeat(speeds[:, None], 5, axis=1)], axis=-1)


def _road_s(line: np.ndarray, xy: np.ndarray) -> tuple[float, float]:
    from nova_data.town.world.polyline import project_to_polyline

    s, lat = project_to_polyline(line, xy[None])
    return float(s[0]), float(lat[0])
