"""The trained model as a closed-loop controller, and its red-light hold.

A controller (nova_data.drive.env.protocols.Controller) is ``reset(env)`` then ``act(env, obs) ->
(steer_rad, speed_mps)``. The model controller turns each observation into record fields
with ``records.frame_features`` (the code build-shards uses) and then into tensors with
``dataset.to_tensors``. The reference controllers (expert, constant velocity, lane
follower) are the town's: nova_data.drive.env.baselines, re-exported here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nova_data.drive.env.baselines import ConstantVelocity, Expert, LaneFollower
from nova_data.drive.env.closed_loop import ClosedLoopTown, Observation
from nova_data.errors import ConfigError
from nova_data.features.goals import GoalTokenizer, path_arclength
from nova_data.features.map_raster import SceneRaster
from nova_data.features.motion import past_speeds
from nova_data.log_objects import AgentBox, CameraFrame, EgoPose, Frame, LidarSweep
from nova_data.records import RecordConfig, frame_features, scene_goal_route

__all__ = [
    "HOLD_BELOW_MPS",
    "ConstantVelocity",
    "Expert",
    "LaneFollower",
    "ModelDriver",
    "holds_at_light",
    "light_hold_speed",
]

# The red-light hold acts only on an ego slower than this (m/s): a car that has stopped, or
# all but stopped, at its line. Faster, the model's own braking is left alone: a hold at
# speed would be a hard stop wherever the head first names red, up to 45 m back.
HOLD_BELOW_MPS = 1.0


def holds_at_light(ego_speed_mps: float, light_probs: dict[str, float]) -> bool:
    """Whether the red-light hold is on: the ego drives below HOLD_BELOW_MPS and the
    model's light head (``train --light-loss``) gives the light ahead more than even odds
    of red or yellow. It reads only the model's own camera-learnt head, never the town's
    light state."""
    stop_odds = light_probs.get("red", 0.0) + light_probs.get("yellow", 0.0)
    return ego_speed_mps < HOLD_BELOW_MPS and stop_odds > 0.5


def light_hold_speed(
    speed_mps: float, ego_speed_mps: float, light_probs: dict[str, float]
) -> float:
    """The red-light hold: the commanded speed (m/s), or 0 while :func:`holds_at_light`.
    Why: a model that stops at a red line and then creeps (commands of 0.03-0.2 m/s)
    carries its bumper over the line at red (docs/experiments/scoring-studies.md); the hold makes
    its stop a stop until the head sees green."""
    return 0.0 if holds_at_light(ego_speed_mps, light_probs) else speed_mps


class ModelDriver:
    """A trained :class:`nova_data.drive.model.inference.Policy` driving from rendered sensors.
    ``light_hold``: its speed goes through :func:`light_hold_speed`; ``events`` says when
    in the current episode the hold came on and went off ("T s: ..." lines, as the
    town's), and ``hold_steps`` counts the control steps at which it changed the speed."""

    name = "NovaDrive (model)"

    def __init__(
        self,
        policy,
        record_cfg: RecordConfig,
        name: str | None = None,
        *,
        light_hold: bool = False,
    ) -> None:
        if light_hold and not policy.model.cfg.light_head:
            raise ConfigError(
                "the red-light hold reads the model's light head: score a run trained "
                "with --light-loss"
            )
        self.policy, self.cfg, self.light_hold = policy, record_cfg, light_hold
        self.hold_steps, self.holding, self.events = 0, False, []
        self.goal_tok = GoalTokenizer(record_cfg.goal_k, record_cfg.goal.mode)
        self.name = name or self.name
        # from_run's arguments, which a scoring worker process rebuilds it from.
        self._from_run: tuple | None = None

    @classmethod
    def from_run(
        cls,
        run: Path,
        name: str | None = None,
        *,
        brake_override: bool = False,
        light_hold: bool = False,
    ) -> ModelDriver:
        """The model of a ``nova-data train`` run folder, fed records built with the
        record config of the shards it was trained on (from their manifest).
        ``brake_override``: the safety monitor sets the speed to 0 when the 1 s rollout of
        the predicted action is flagged (the paper's safety override). ``light_hold``: the
        red-light hold (:func:`light_hold_speed`)."""
        from nova_data.drive.model.inference import Policy

        policy = Policy.load(run, brake_override=brake_override)
        from_run = (run, name, brake_override, light_hold)
        if name is None:
            name = cls.name + " + safety override" * brake_override
            name += " + red-light hold" * light_hold
        from nova_data.drive.model.run_files import run_record_config

        record_cfg = RecordConfig.from_dict(run_record_config(Path(run)))
        driver = cls(policy, record_cfg, name, light_hold=light_hold)
        driver._from_run = from_run
        return driver

    def __reduce__(self):
        """Pickled (for a scoring worker process) as the run folder it was loaded from:
        the worker loads the same weights instead of receiving a torch module."""
        if self._from_run is None:
            raise TypeError("only a ModelDriver made by from_run() can be sent to a worker")
        return (_driver_from_run, self._from_run)

    def reset(self, env: ClosedLoopTown) -> None:
        route = env.world.ego.route.points
        pad = self.cfg.map.radius_m * 1.5 + 2.0
        lo, hi = route.min(0) - pad - 60.0, route.max(0) + pad + 60.0
        self.raster = SceneRaster(env.vector_map, (lo[0], lo[1], hi[0], hi[1]), self.cfg.map)
        self.elements = env.vector_map.elements
        self.route, self.s_route = route, path_arclength(route)
        self.goal_route = scene_goal_route(route, self.cfg.goal)
        # The speeds driven so far, for the records' past_speed_mps (same definition).
        self.history_t: list[float] = []
        self.history_v: list[float] = []
        self.hold_steps, self.holding, self.events = 0, False, []

    def frame(self, env: ClosedLoopTown, obs: Observation) -> Frame:
        rig, t_us = env.rig, round(obs.t_s * 1e6)
        ego = EgoPose(t_us, obs.world_from_ego)
        h, w = obs.camera_rgb.shape[:2]
        cam = CameraFrame(
            "CAM_FRONT", t_us, rig.K, w, h, rig.ego_from_camera, ego, image_rgb=obs.camera_rgb
        )
        lidar = LidarSweep("LIDAR_TOP", t_us, obs.lidar_points, rig.ego_from_lidar, ego)
        agents = tuple(
            AgentBox(
                a.actor_id,
                "vehicle.car" if a.kind != "pedestrian" else "human.pedestrian.adult",
                np.array(a.center),
                np.array(a.size_lwh),
                a.yaw_rad,
                np.array(a.velocity),
            )
            for a in env.world.actor_boxes()
        )
        return Frame(0, t_us, "closed-loop", ego, cam, lidar, agents)

    def act(self, env: ClosedLoopTown, obs: Observation) -> tuple[float, float]:
        from nova_data.reading.dataset import to_tensors

        self.history_t.append(obs.t_s)
        self.history_v.append(obs.speed_mps)
        past = past_speeds(
            np.array(self.history_t), np.array(self.history_v), obs.t_s, self.cfg.motion
        )
        xy = obs.world_from_ego.translation[:2]
        s = float(self.s_route[int(np.argmin(np.linalg.norm(self.route - xy, axis=1)))])
        # The future is unknown here: the command looks as far ahead as the ego's speed
        # carries it in the command horizon (features.route_goal).
        ahead = obs.speed_mps * self.cfg.goal.command_horizon_s
        f = frame_features(
            self.frame(env, obs),
            self.cfg,
            self.raster,
            self.goal_route,
            s,
            ahead,
            self.goal_tok,
            elements=self.elements,
        )
        sample = to_tensors(
            {
                **f,
                "record_id": "closed-loop",
                "future_xyyaw": np.zeros((8, 3), np.float32),
                "future_valid": np.zeros(8, bool),
                "steer_rad": 0.0,
                "speed_norm": 0.0,
                "past_speed_mps": past,
                "rationale_token_ids": np.zeros(self.cfg.rationale_k, np.int32),
            }
        )
        pred = self.policy.predict(sample)[0]
        speed = pred["speed_mps"]
        if self.light_hold:
            probs = pred["light_probs"]
            holding = holds_at_light(obs.speed_mps, probs)
            speed = light_hold_speed(speed, obs.speed_mps, probs)
            self.hold_steps += speed != pred["speed_mps"]
            if holding != self.holding:
                seen = f"red {probs['red']:.2f}, yellow {probs['yellow']:.2f}"
                what = f"on (light head: {seen})" if holding else "off"
                self.events.append(f"{obs.t_s:.2f}s: red-light hold {what}")
            self.holding = holding
        return pred["steer_rad"], speed


def _driver_from_run(
    run: Path, name: str | None, brake_override: bool, light_hold: bool = False
) -> ModelDriver:
    return ModelDriver.from_run(run, name, brake_override=brake_override, light_hold=light_hold)
