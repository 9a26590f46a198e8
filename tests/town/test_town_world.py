"""Synthetic town world: network, expert driver, rules (no rendering)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig
from nova_data.town.world.boxes import footprint, footprints_overlap
from nova_data.town.world.drive import record_drive
from nova_data.town.world.layout import CAR_SIZE_LWH
from nova_data.town.world.town import Town, World

CONFIG = TownConfig()


@pytest.fixture(scope="module")
def town() -> Town:
    return Town.generate(CONFIG, seed=3)


def test_network_has_every_junction_kind_and_a_connected_lane_graph(town):
    net = town.network
    controls = {j.control for j in net.junctions.values()}
    assert {"traffic_light", "stop_sign"} <= controls
    assert all(net.successors[k] for k in net.lanes), "dead-end lane"
    assert {len(r.lanes_ab) for r in net.roads.values()} <= {1, 2}
    # Every lane and connector lies on the drivable area.
    drivable = town.layout.drivable_area.buffer(0.05)
    for lane_id, poly in town.layout.lane_polygons.items():
        assert poly.difference(drivable).area < 0.5, lane_id
    kinds = {s.kind for s in net.stop_lines.values()}
    assert kinds == {"TRAFFIC_LIGHT", "STOP_SIGN"}


def test_world_frame_is_east_north_and_layers_exist(town):
    lay = town.layout
    assert lay.ped_crossings and lay.walkways and lay.buildings and lay.parked_cars
    assert lay.road_dividers and lay.carparks
    for box in lay.parked_cars:  # parked cars stand on the road, clear of the lanes
        fp = shapely.Polygon(footprint(box.center, box.yaw_rad, *box.size_lwh[:2]))
        assert lay.drivable_area.buffer(0.05).contains(fp)


def test_same_seed_same_town_and_different_seed_different_town():
    a, b = Town.generate(CONFIG, 5), Town.generate(CONFIG, 5)
    c = Town.generate(CONFIG, 6)
    assert a.layout.drivable_area.equals(b.layout.drivable_area)
    assert not a.layout.drivable_area.equals(c.layout.drivable_area)


def test_a_bigger_grid_has_more_signalled_junctions_and_as_busy_roads():
    """``town_with_grid`` (build-shards --town-grid): 4-way junctions get lights, 3-way
    ones stop signs, and the moving traffic grows with the road count."""
    from nova_data.town.config import town_with_grid

    base = TownConfig()
    big = town_with_grid(base, (4, 4))
    net = Town.generate(big, 4).network  # seed 4 keeps every road of its 4 x 4 grid
    controls = [j.control for j in net.junctions.values()]
    assert (len(net.roads), controls.count("traffic_light"), controls.count("stop_sign")) == (
        24,
        4,
        8,
    )
    assert (big.vehicles, big.pedestrians) == (2 * base.vehicles, 2 * base.pedestrians)
    assert town_with_grid(base, (3, 3)) == base


def test_lights_at_three_way_junctions_change_only_the_control():
    """``three_way_control`` (build-shards --town-three-way): every 3-way stop sign becomes
    a light, cycling through its three approaches; the town is otherwise the same."""
    from dataclasses import replace

    plain = Town.generate(CONFIG, 0)
    lit = Town.generate(replace(CONFIG, three_way_control="traffic_light"), 0)
    plain_kinds = [j.control for j in plain.network.junctions.values()]
    lit_kinds = [j.control for j in lit.network.junctions.values()]
    assert (plain_kinds.count("traffic_light"), plain_kinds.count("stop_sign")) == (1, 4)
    assert (lit_kinds.count("traffic_light"), lit_kinds.count("stop_sign")) == (5, 0)
    assert lit.layout.drivable_area.equals(plain.layout.drivable_area)
    assert {k: s.kind for k, s in lit.network.stop_lines.items()} == {
        k: "TRAFFIC_LIGHT" for k in plain.network.stop_lines
    }
    world = World(lit, scene_seed=0)
    three_way = next(j for j in lit.network.junctions.values() if j.degree == 3)
    lines = [k for k, s in lit.network.stop_lines.items() if s.junction_id == three_way.node_id]
    assert len(lines) == 3
    greens = [[world.light_state(k, t) == "GREEN" for k in lines] for t in np.arange(0, 60, 0.5)]
    assert max(map(sum, greens)) == 1  # one approach at a time
    assert all(any(g[i] for g in greens) for i in range(3))  # each gets its turn
    car = world.ego
    car.state.speed_mps = 0.0
    red_t = next(t for t in np.arange(0, 60, 0.5) if world.light_state(lines[0], t) == "RED")
    assert not world.may_pass(car, lines[0], 1.0, float(red_t))
    with pytest.raises(ConfigError, match="three_way_control"):
        TownConfig(three_way_control="roundabout")


def test_bad_config_is_refused():
    with pytest.raises(ConfigError, match="location"):
        TownConfig(location="paris")
    with pytest.raises(ConfigError, match="grid"):
        TownConfig(grid=(1, 4))


@pytest.mark.parametrize("scene", [0, 1, 2])
def test_expert_stays_in_its_lanes_and_never_collides(town, scene):
    world = World(town, scene_seed=scene)
    route = world.ego.route
    lanes = shapely.union_all([town.layout.lane_polygons[k] for k in route.lane_ids]).buffer(0.3)
    drivable = town.layout.drivable_area.buffer(0.05)
    for _ in range(400):  # 20 s
        world.step(0.05)
        ego = world.ego
        assert lanes.contains(shapely.Point(ego.state.x_m, ego.state.y_m))
        fp = footprint(ego.box_center, ego.state.yaw_rad, *CAR_SIZE_LWH[:2])
        assert drivable.contains(shapely.Polygon(fp))
        for box in world.actor_boxes():
            assert not footprints_overlap(
                fp, footprint(box.center, box.yaw_rad, *box.size_lwh[:2])
            ), f"t={world.t_s:.2f}: ego hits {box.actor_id}"


def test_drive_log_steering_matches_yaw_rate_through_the_bicycle_model(town):
    log = record_drive(World(town, scene_seed=1), 20.0)
    speed, steer, yaw_rate = log.ego[:, 3], log.ego[:, 4], log.ego[:, 6]
    moving = speed > 2.0
    predicted = speed * np.tan(steer) / log.wheelbase_m
    assert np.allclose(predicted[moving], yaw_rate[moving], atol=0.02)
    turning = moving & (np.abs(yaw_rate) > 0.05)
    if turning.any():
        assert np.all(np.sign(steer[turning]) == np.sign(yaw_rate[turning]))
    # Headings integrate the yaw rate (unwrapped log).
    dyaw = np.diff(log.ego[:, 2]) / np.diff(log.t_s)
    assert np.allclose(dyaw, yaw_rate[1:], atol=0.05)


def test_traffic_light_cycles_through_phases(town):
    world = World(town, scene_seed=0)
    sid = next(k for k, s in town.network.stop_lines.items() if s.kind == "TRAFFIC_LIGHT")
    states = {world.light_state(sid, t) for t in np.arange(0.0, 60.0, 0.5)}
    assert states == {"GREEN", "YELLOW", "RED"}
    junction = town.network.stop_lines[sid].junction_id
    same = [k for k, s in town.network.stop_lines.items() if s.junction_id == junction]
    for t in np.arange(0.0, 60.0, 0.5):  # never two approaches green at once
        assert sum(world.light_state(k, t) != "RED" for k in same) <= 1


@pytest.mark.parametrize("wait_s", [3.0, 1.0])
def test_a_stop_sign_is_held_for_the_configured_wait(wait_s):
    from dataclasses import replace

    town = Town.generate(replace(CONFIG, stop_sign_wait_s=wait_s), seed=0)
    world = World(town, scene_seed=0)
    sid = next(k for k, s in town.network.stop_lines.items() if s.kind == "STOP_SIGN")
    car = world.ego
    car.state.speed_mps = 0.0  # stopped 1 m before the line
    assert not world.may_pass(car, sid, 1.0, 10.0)  # arrives
    assert not world.may_pass(car, sid, 1.0, 10.0 + wait_s - 0.05)
    assert world.may_pass(car, sid, 1.0, 10.0 + wait_s)
    assert sid in car.cleared
    with pytest.raises(ConfigError, match="stop_sign_wait_s"):
        TownConfig(stop_sign_wait_s=-1.0)


def test_heading_of_route_points_east_north(town):
    world = World(town, scene_seed=0)
    pts = world.ego.route.points
    d = pts[1] - pts[0]
    assert math.isclose(math.atan2(d[1], d[0]), world.ego.state.yaw_rad, abs_tol=0.05)


def test_recovery_drift_pushes_the_ego_off_centre_and_the_expert_steers_back(town):
    from dataclasses import replace

    drifting = Town.generate(replace(CONFIG, ego_drift_m=1.5), seed=3)
    still, pushed = (record_drive(World(t, scene_seed=1), 20.0) for t in (town, drifting))

    def offsets(log):
        """Signed distance of the rear axle from the route, m (left of it positive)."""
        out = []
        for p in log.ego[:, :2]:
            i = min(int(np.argmin(np.linalg.norm(log.route_xy - p, axis=1))), len(log.route_xy) - 2)
            t, r = log.route_xy[i + 1] - log.route_xy[i], p - log.route_xy[i]
            out.append((t[0] * r[1] - t[1] * r[0]) / np.linalg.norm(t))
        return np.array(out)

    assert np.array_equal(still.route_xy, pushed.route_xy)  # same start, goal, traffic draws
    assert np.abs(offsets(still)).max() < 0.4 and np.abs(offsets(pushed)).max() > 0.6
    # A push slides the car without turning it: the bicycle relation between steering and
    # yaw rate (what the records' steering labels come from) still holds throughout.
    speed, steer, yaw_rate = pushed.ego[:, 3], pushed.ego[:, 4], pushed.ego[:, 6]
    moving = speed > 2.0
    assert np.allclose(speed * np.tan(steer) / pushed.wheelbase_m, yaw_rate, atol=0.02)
    assert np.allclose(np.diff(pushed.ego[:, 2]) / np.diff(pushed.t_s), yaw_rate[1:], atol=0.05)
    # The expert steers against the push: more right (negative) the further left it is.
    off = offsets(pushed)
    assert np.corrcoef(off[moving], steer[moving] - steer[moving].mean())[0, 1] < -0.3
    with pytest.raises(ConfigError, match="ego_drift_m"):
        TownConfig(ego_drift_m=3.0)


def test_the_expert_keeps_clear_of_a_pedestrian_walking_into_its_path():
    # The default town's scene 1: a pedestrian steps onto the crossing just ahead of the
    # ego. Drivers look where a walking pedestrian will be (town.PED_LOOKAHEAD_TIMES_S);
    # before they did, the expert stopped with its bumper touching the pedestrian's box
    # (clearance 0.0 m), and the exported logs showed a collision.
    world = World(Town.generate(CONFIG, seed=0), scene_seed=1)
    clearance = math.inf
    for _ in range(400):  # 20 s
        world.step(0.05)
        ego = world.ego
        fp = shapely.Polygon(footprint(ego.box_center, ego.state.yaw_rad, *CAR_SIZE_LWH[:2]))
        for box in world.actor_boxes():
            if box.kind == "pedestrian":
                ped = shapely.Polygon(footprint(box.center, box.yaw_rad, *box.size_lwh[:2]))
                clearance = min(clearance, fp.distance(ped))
    assert 1.0 < clearance < 5.0, clearance  # it did meet one, and stopped well short
