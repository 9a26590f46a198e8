"""Closed-loop driving in the town: the world ``nova-data score`` drives a policy in.

``reset(episode)`` places the ego at the start of a planned route (its length is L_opt)
and returns an :class:`Observation`; ``step(steer_rad, speed_mps)`` drives the ego one
control period with that road-wheel angle and speed (kinematic bicycle), advances the
traffic, and updates the :class:`EpisodeStatus`: collisions (ego footprint against any
vehicle, pedestrian, parked car or building), leaving the drivable area, running a red
light or a stop sign, reaching the goal, and the path length driven.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray

from nova_data.geometry import SE3
from nova_data.log_objects import VectorMap
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_map import town_vector_map
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.world.boxes import footprint, footprints_overlap
from nova_data.town.world.drive import SIM_DT_S
from nova_data.town.world.layout import CAR_SIZE_LWH
from nova_data.town.world.polyline import heading_at, point_at
from nova_data.town.world.town import Town, World

__all__ = ["ClosedLoopTown", "EpisodeStatus", "Observation"]

STOP_SPEED_MPS = 0.3
STOP_ZONE_M = 5.0
# Slack (m) on the distance cull before the exact overlap test, far above rounding.
_MARGIN_M = 1e-3


@dataclass(frozen=True)
class Observation:
    """What the policy sees. Images are None when rendering is off.

    camera_rgb (H, W, 3) uint8 and camera_depth_m (H, W) float32 (exact; 0 = sky);
    lidar_points (N, 5) float32 in the LiDAR frame; world_from_ego SE3; goal_world (2,)
    and goal_ego (2,) metres; route_world (M, 2) the planned route.
    """

    t_s: float
    world_from_ego: SE3
    speed_mps: float
    goal_world: NDArray[np.float64]
    goal_ego: NDArray[np.float64]
    route_world: NDArray[np.float64]
    vector_map: VectorMap
    camera_rgb: NDArray[np.uint8] | None = None
    camera_depth_m: NDArray[np.float32] | None = None
    lidar_points: NDArray[np.float32] | None = None


@dataclass
class EpisodeStatus:
    optimal_length_m: float
    time_limit_s: float
    t_s: float = 0.0
    path_length_m: float = 0.0
    reached_goal: bool = False
    collided_with: str = ""
    off_road: bool = False
    ran_red_light: bool = False
    ran_stop_sign: bool = False
    events: list[str] = field(default_factory=list)

    @property
    def collided(self) -> bool:
        return bool(self.collided_with)

    @property
    def violation(self) -> bool:
        return self.off_road or self.ran_red_light or self.ran_stop_sign

    @property
    def success(self) -> bool:
        return (
            self.reached_goal
            and not self.collided
            and not self.violation
            and self.t_s <= self.time_limit_s
        )

    @property
    def spl(self) -> float:
        """Success weighted by path length: S * L_opt / max(L_agent, L_opt)."""
        if not self.success:
            return 0.0
        return self.optimal_length_m / max(self.path_length_m, self.optimal_length_m)

    @property
    def done(self) -> bool:
        return self.reached_goal or self.collided or self.off_road or self.t_s >= self.time_limit_s


class ClosedLoopTown:
    """Episodes in the town of ``seed``; ``render`` turns camera and LiDAR on."""

    def __init__(
        self,
        config: TownConfig,
        seed: int,
        *,
        render: bool = True,
        dt_s: float = 0.1,
        goal_radius_m: float = 2.5,
        max_episode_s: float | None = None,
    ) -> None:
        """``max_episode_s`` caps every episode's time limit (quick smoke runs)."""
        self.config = config
        self.max_episode_s = max_episode_s
        self.town = Town.generate(config, seed)
        self.dt_s = dt_s
        self.goal_radius_m = goal_radius_m
        self.vector_map = town_vector_map(self.town)
        self.rig = (
            SensorRig(self.town, paint_ground(self.town.layout, self.town.network), config)
            if render
            else None
        )
        self._drivable = self.town.layout.drivable_area.buffer(0.05)
        shapely.prepare(self._drivable)
        self._buildings = [
            footprint(b.center, b.yaw_rad, *b.size_lwh[:2]) for b in self.town.layout.buildings
        ]
        # Centres and circumradii (m) of the building footprints: a building farther from
        # the ego than the two radii cannot overlap it, so most skip the exact test.
        self._building_xy = np.array([fp.mean(0) for fp in self._buildings]).reshape(-1, 2)
        self._building_r = np.array(
            [np.hypot(*b.size_lwh[:2]) / 2 for b in self.town.layout.buildings]
        )
        self.world: World | None = None

    def reset(self, episode: int) -> Observation:
        self.world = World(self.town, scene_seed=episode)
        route = self.world.ego.route
        limit = route.length_m / 3.0 + 60.0
        if self.max_episode_s is not None:
            limit = min(limit, self.max_episode_s)
        self.status = EpisodeStatus(route.length_m, limit)
        self._goal = route.points[-1].copy()
        self._near_stop: dict[str, float] = {}
        self._last_along: dict[str, float] = {}
        self._standing_since_s: float | None = None
        return self.observe()

    def expert_action(self) -> tuple[float, float]:
        """(steer rad, speed m/s) the expert driver would command now."""
        ego = self.world.ego
        samples = self.world.obstacle_samples()[1:]
        steer, accel = ego.plan(self.world.t_s, samples, self.world)
        max_delta = ego.params.max_steer_rate * self.dt_s
        steer = ego.state.steer_rad + float(
            np.clip(steer - ego.state.steer_rad, -max_delta, max_delta)
        )
        return steer, max(ego.state.speed_mps + accel * self.dt_s, 0.0)

    def step(self, steer_rad: float, speed_mps: float) -> tuple[Observation, EpisodeStatus]:
        """Drive one control period (``dt_s``) at this road-wheel angle and speed."""
        if self.world is None:
            raise RuntimeError("call reset(episode) before step()")
        ego = self.world.ego
        steer = float(np.clip(steer_rad, -ego.params.max_steer_rad, ego.params.max_steer_rad))
        speed = max(float(speed_mps), 0.0)
        for _ in range(max(1, round(self.dt_s / SIM_DT_S))):
            if self.status.done:
                break
            before = np.array([ego.state.x_m, ego.state.y_m])
            self.world.step(SIM_DT_S, ego_command=(steer, speed))
            after = np.array([ego.state.x_m, ego.state.y_m])
            self.status.path_length_m += float(np.linalg.norm(after - before))
            self.status.t_s = self.world.t_s
            self._check()
        return self.observe(), self.status

    def _check(self) -> None:
        ego, st = self.world.ego, self.status
        fp = footprint(ego.box_center, ego.state.yaw_rad, CAR_SIZE_LWH[0], CAR_SIZE_LWH[1])
        centre, reach = fp.mean(0), math.hypot(*CAR_SIZE_LWH[:2]) / 2 + _MARGIN_M
        for box in self.world.actor_boxes():
            if math.dist(centre, box.center[:2]) > reach + math.hypot(*box.size_lwh[:2]) / 2:
                continue  # too far apart to touch
            if footprints_overlap(fp, footprint(box.center, box.yaw_rad, *box.size_lwh[:2])):
                st.collided_with = st.collided_with or box.actor_id
        near = np.hypot(*(self._building_xy - centre).T) <= reach + self._building_r
        for k in np.flatnonzero(near):
            if footprints_overlap(fp, self._buildings[k]):
                st.collided_with = st.collided_with or f"building-{k}"
        if not self._drivable.contains(shapely.Polygon(fp)):
            st.off_road = True
        if st.collided or st.off_road:
            what = f"collision with {st.collided_with}" if st.collided else "off the drivable area"
            st.events.append(f"{st.t_s:.2f}s: {what}")
        self._check_stop_lines(ego)
        if ego.state.speed_mps >= STOP_SPEED_MPS:
            self._standing_since_s = None
        elif self._standing_since_s is None:
            self._standing_since_s = st.t_s
        if (
            np.linalg.norm(np.array([ego.state.x_m, ego.state.y_m]) - self._goal)
            < self.goal_radius_m
            and not st.reached_goal
        ):
            st.reached_goal = True
            st.events.append(f"{st.t_s:.2f}s: reached the goal")
        if st.t_s >= st.time_limit_s and not st.reached_goal:
            st.events.append(f"{st.t_s:.2f}s: time limit, {self._where_the_time_ran_out(ego)}")

    def _check_stop_lines(self, ego) -> None:
        """A violation is the front bumper crossing a stop line (its downstream edge, in the
        approach's direction) on red, or at a stop sign without having slowed below
        ``STOP_SPEED_MPS`` within ``STOP_ZONE_M`` before it."""
        heading = np.array([math.cos(ego.state.yaw_rad), math.sin(ego.state.yaw_rad)])
        front = np.array([ego.state.x_m, ego.state.y_m]) + ego.params.front_m * heading
        for sid, stop in self.town.network.stop_lines.items():
            lane_id = next(iter(stop.stop_s_m))
            lane = self.town.network.lanes[lane_id]
            s = stop.stop_s_m[lane_id]
            h = float(heading_at(lane.centerline, s))
            direction = np.array([math.cos(h), math.sin(h)])
            rel = front - point_at(lane.centerline, s)
            along = float(rel @ direction)
            across = abs(float(rel[0] * direction[1] - rel[1] * direction[0]))
            half_width = lane.width_m * len(stop.stop_s_m)
            if (
                across > half_width + lane.width_m
                or heading @ direction < 0.5
                or along < -STOP_ZONE_M
                or along > 3.0
            ):
                self._near_stop.pop(sid, None)
                self._last_along.pop(sid, None)
                continue
            self._near_stop[sid] = min(self._near_stop.get(sid, math.inf), ego.state.speed_mps)
            before = self._last_along.get(sid)
            self._last_along[sid] = along
            if before is None or not (before < 0.0 <= along):
                continue
            if (
                stop.kind == "TRAFFIC_LIGHT"
                and self.world.light_state(sid, self.world.t_s) == "RED"
            ):
                self.status.ran_red_light = True
                self.status.events.append(f"{self.world.t_s:.2f}s: ran the red light at {sid}")
            if stop.kind == "STOP_SIGN" and self._near_stop[sid] > STOP_SPEED_MPS:
                self.status.ran_stop_sign = True
                self.status.events.append(f"{self.world.t_s:.2f}s: ran the stop sign at {sid}")

    def _where_the_time_ran_out(self, ego) -> str:
        """Whether the ego stood or drove, at which stop line (the nearest one whose zone
        its front bumper is in, with the light's colour now) and how far along the route:
        a time limit alone does not say whether the policy waited at a line or got lost."""
        st = self.status
        if self._standing_since_s is None:
            what = f"moving at {ego.state.speed_mps:.1f} m/s"
        else:
            what = f"standing since {self._standing_since_s:.2f}s"
        if self._last_along:
            sid, along = min(self._last_along.items(), key=lambda kv: abs(kv[1]))
            stop = self.town.network.stop_lines[sid]
            if stop.kind == "TRAFFIC_LIGHT":
                line = f"the light at {sid} ({self.world.light_state(sid, st.t_s)} now)"
            else:
                line = f"the stop sign at {sid}"
            side = "before" if along < 0.0 else "past"
            what += f" {abs(along):.1f} m {side} {line}"
        return f"{what}; {st.path_length_m:.0f} of {st.optimal_length_m:.0f} m driven"

    def ego_pose(self) -> tuple[float, float, float]:
        """The ego's x, y (m, world) and yaw (rad) now (protocols.ClosedLoopEnv)."""
        st = self.world.ego.state
        return float(st.x_m), float(st.y_m), float(st.yaw_rad)

    def observe(self) -> Observation:
        ego = self.world.ego
        pose = SE3.from_xy_yaw(ego.state.x_m, ego.state.y_m, ego.state.yaw_rad)
        goal_ego = pose.inverse().apply(np.array([[*self._goal, 0.0]]))[0, :2]
        kwargs = {}
        if self.rig is not None:
            actors = self.world.actor_boxes()
            img = self.rig.camera(pose, actors, self.world.t_s)
            kwargs = {
                "camera_rgb": img.rgb,
                "camera_depth_m": img.depth_m,
                "lidar_points": self.rig.lidar(pose, actors).points_lidar,
            }
        return Observation(
            self.world.t_s,
            pose,
            ego.state.speed_mps,
            self._goal.copy(),
            goal_ego,
            ego.route.points,
            self.vector_map,
            **kwargs,
        )
