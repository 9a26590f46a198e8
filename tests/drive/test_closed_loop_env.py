"""Closed-loop API: the expert succeeds with SPL ~ 1; scripted crashes are flagged."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from nova_data.drive.env.closed_loop import STOP_SPEED_MPS, ClosedLoopTown
from nova_data.town.config import TownConfig


@pytest.fixture(scope="module")
def env() -> ClosedLoopTown:
    return ClosedLoopTown(TownConfig(), seed=0, render=False)


@pytest.mark.parametrize("episode", [0, 1])
def test_expert_reaches_the_goal_with_spl_close_to_one(env, episode):
    env.reset(episode)
    while not env.status.done:
        env.step(*env.expert_action())
    st = env.status
    assert st.reached_goal and st.success, st.events
    assert not st.collided and not st.violation
    assert st.spl > 0.98
    assert abs(st.path_length_m - st.optimal_length_m) < 5.0
    assert st.events == [f"{st.t_s:.2f}s: reached the goal"]


def test_scripted_ego_driven_into_a_parked_car_is_flagged(env):
    obs = env.reset(0)
    target = min(
        env.town.layout.parked_cars,
        key=lambda p: np.linalg.norm(np.array(p.center[:2]) - obs.world_from_ego.translation[:2]),
    )
    for _ in range(600):
        pose = env.world.ego.state
        dx, dy = target.center[0] - pose.x_m, target.center[1] - pose.y_m
        bearing = math.atan2(dy, dx) - pose.yaw_rad
        bearing = math.atan2(math.sin(bearing), math.cos(bearing))
        _, st = env.step(float(np.clip(2.0 * bearing, -0.6, 0.6)), 4.0)
        if st.done:
            break
    assert st.collided or st.off_road
    if st.collided:
        assert st.collided_with.startswith(("parked", "building", "car", "ped"))
    assert not st.success and st.spl == 0.0


def test_running_a_red_light_is_flagged(env):
    """Follow the expert's steering but never slow down: lights and stop signs get run."""
    flagged = False
    for episode in range(6):
        env.reset(episode)
        while not env.status.done:
            steer, _ = env.expert_action()
            env.step(steer, 10.0)
        st = env.status
        if st.ran_red_light or st.ran_stop_sign:
            flagged = True
            assert not st.success
            assert any("ran the" in e for e in st.events)
            break
    assert flagged


def test_time_limit_says_where_the_ego_stood():
    """Follow the expert to its first stop-sign stop (episode 1, at ~8 s), then stay there:
    the time-limit event names that line, when the standing began and the route driven."""
    env = ClosedLoopTown(TownConfig(), seed=0, render=False, max_episode_s=15.0)
    env.reset(1)
    standing_since = None
    while not env.status.done:
        speed = env.world.ego.state.speed_mps
        if speed >= STOP_SPEED_MPS:
            standing_since = None
        elif standing_since is None and env.status.t_s > 1.0:
            standing_since = env.status.t_s
        waiting = standing_since is not None and speed < 0.05
        steer, expert_speed = env.expert_action()
        env.step(steer, 0.0 if waiting else expert_speed)
    st = env.status
    assert not st.reached_goal and st.t_s >= 15.0
    found = re.fullmatch(
        r"(\S+)s: time limit, standing since (\S+)s (\S+) m before the stop sign at (\S+); "
        r"(\d+) of (\d+) m driven",
        st.events[-1],
    )
    assert found, st.events
    t_end, since, gap_m, line_id, driven, planned = found.groups()
    assert float(t_end) == pytest.approx(st.t_s, abs=0.01)
    # The env's standing clock starts at the sim step the speed fell below the threshold,
    # this loop's at the control step after it.
    assert float(since) == pytest.approx(standing_since, abs=env.dt_s + 1e-6)
    assert 0.0 < float(gap_m) < 1.5
    assert env.town.network.stop_lines[line_id].kind == "STOP_SIGN"
    assert int(driven) == round(st.path_length_m) and int(planned) == round(st.optimal_length_m)


def test_observation_has_camera_lidar_map_and_goal():
    env = ClosedLoopTown(TownConfig(image_size=(320, 180)), seed=1)
    obs = env.reset(0)
    assert obs.camera_rgb.shape == (180, 320, 3) and obs.camera_rgb.dtype == np.uint8
    assert obs.camera_depth_m.shape == (180, 320)
    assert obs.lidar_points.shape[1] == 5 and len(obs.lidar_points) > 10000
    x, y = obs.world_from_ego.translation[:2]
    assert obs.vector_map.query("drivable_area", (x - 1, y - 1, x + 1, y + 1))
    assert obs.vector_map.query("lane", (x - 1, y - 1, x + 1, y + 1))
    dist = np.linalg.norm(obs.goal_world - obs.world_from_ego.translation[:2])
    assert math.isclose(float(np.linalg.norm(obs.goal_ego)), dist, rel_tol=1e-9)
    obs2, st = env.step(0.0, 5.0)
    assert obs2.t_s > obs.t_s and st.path_length_m > 0.3


def test_the_town_and_its_controllers_have_the_shapes_scoring_drives(env):
    """Scoring drives a ClosedLoopEnv with Controllers (nova_data/drive/env/protocols.py)
    and nothing else of the town: an episode driven through those methods alone reaches
    the goal."""
    from nova_data.drive.env.baselines import ConstantVelocity, Expert, LaneFollower
    from nova_data.drive.env.protocols import ClosedLoopEnv, Controller

    assert isinstance(env, ClosedLoopEnv)
    for controller in (Expert(), ConstantVelocity(), LaneFollower()):
        assert isinstance(controller, Controller), controller
    expert = Expert()
    obs = env.reset(3)
    expert.reset(env)
    poses = [env.ego_pose()]
    while not env.status.done:
        obs, status = env.step(*expert.act(env, obs))
        poses.append(env.ego_pose())
    assert status.success and len(poses) > 10
    x, y, _ = poses[-1]
    assert math.hypot(x - obs.goal_world[0], y - obs.goal_world[1]) < 10.0
