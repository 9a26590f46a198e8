"""The town's reference controllers for closed-loop scoring: its expert, a car that drives
straight at a fixed speed, and the goal-ignoring lane follower. Each is a
:class:`nova_data.drive.env.protocols.Controller` of :class:`ClosedLoopTown` (they read the town's
own state: the expert's plan, the lane graph), so they live with the town.
"""

from __future__ import annotations

import numpy as np

from nova_data.drive.env.closed_loop import ClosedLoopTown, Observation
from nova_data.town.world.driver import Vehicle
from nova_data.town.world.polyline import project_to_polyline
from nova_data.town.world.route import Route

__all__ = ["ConstantVelocity", "Expert", "LaneFollower"]


class Expert:
    name = "expert"

    def reset(self, env: ClosedLoopTown) -> None:
        pass

    def act(self, env: ClosedLoopTown, obs: Observation) -> tuple[float, float]:
        return env.expert_action()


class ConstantVelocity:
    """Keeps the wheel straight at a fixed speed (a model that drives straight)."""

    name = "constant-velocity"

    def __init__(self, speed_mps: float = 8.0) -> None:
        self.speed = speed_mps

    def reset(self, env: ClosedLoopTown) -> None:
        pass

    def act(self, env, obs) -> tuple[float, float]:
        return 0.0, self.speed


class LaneFollower:
    """The expert's driving along its lanes, always taking the first successor: it obeys
    the rules and traffic but ignores the goal."""

    name = "lane-following (no goal)"

    def reset(self, env: ClosedLoopTown) -> None:
        ego = env.world.ego
        lanes, total = [ego.route.lane_ids[0]], 0.0
        while total < 600.0 and env.town.network.successors[lanes[-1]]:
            lanes.append(env.town.network.successors[lanes[-1]][0])
            total += env.town.network.lanes[lanes[-1]].length_m
        line = env.town.network.lanes[lanes[0]].centerline
        s0, _ = project_to_polyline(line, np.array([[ego.state.x_m, ego.state.y_m]]))
        route = Route(env.town.network, lanes, float(s0[0]))
        self.driver = Vehicle("ego", route, ego.state, ego.speed_limit, ego.params)

    def act(self, env, obs) -> tuple[float, float]:
        d = self.driver
        d.s_m = d.route.locate(np.array([d.state.x_m, d.state.y_m]), d.s_m)
        steer, accel = d.plan(env.world.t_s, env.world.obstacle_samples()[1:], env.world)
        return steer, max(d.state.speed_mps + accel * env.dt_s, 0.0)
