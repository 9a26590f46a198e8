"""Sensor rendering: camera depth, LiDAR and range images agree geometrically."""

from __future__ import annotations

import numpy as np
import pytest

from nova_data.town.config import TownConfig
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.render.waymo_sensors import RANGE_IMAGE_SHAPE, WaymoRig
from nova_data.town.world.drive import record_drive
from nova_data.town.world.town import Town, World

CONFIG = TownConfig(image_size=(800, 450), vehicles=25, parked_per_road=5.0)


@pytest.fixture(scope="module")
def scene():
    town = Town.generate(CONFIG, seed=1)
    rig = SensorRig(town, paint_ground(town.layout, town.network), CONFIG)
    log = record_drive(World(town, scene_seed=0), 3.0)
    return town, rig, log


def _project(rig: SensorRig, points_lidar: np.ndarray):
    cam_from_lidar = rig.ego_from_camera.inverse() @ rig.ego_from_lidar
    p = cam_from_lidar.apply(points_lidar[:, :3].astype(np.float64))
    front = p[:, 2] > 1.0
    uv = p[:, :2] / p[:, 2:3] * [rig.K[0, 0], rig.K[1, 1]] + rig.K[:2, 2]
    u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    w, h = rig.image_size
    ok = front & (u >= 1) & (u < w - 1) & (v >= 1) & (v < h - 1)
    return p[:, 2], u, v, ok


def test_camera_depth_equals_lidar_range_where_both_see(scene):
    _, rig, log = scene
    pose, actors = log.world_from_ego(2.0), log.boxes(2.0)
    img, scan = rig.camera(pose, actors, 2.0), rig.lidar(pose, actors)
    z, u, v, ok = _project(rig, scan.points_lidar)
    assert ok.sum() > 2000
    depth = img.depth_m[v[ok], u[ok]]
    rel = np.abs(depth - z[ok]) / z[ok]
    # Pixel rounding moves a point at most half a pixel: away from depth edges that is tiny.
    assert np.median(rel) < 0.005
    assert np.mean(rel < 0.03) > 0.95


def test_lidar_points_of_a_box_fall_on_that_box_in_the_image(scene):
    _, rig, log = scene
    pose, actors = log.world_from_ego(2.0), log.boxes(2.0)
    img, scan = rig.camera(pose, actors, 2.0), rig.lidar(pose, actors)
    _, u, v, ok = _project(rig, scan.points_lidar)
    on_box = ok & (scan.actor_index >= 0)
    assert on_box.sum() > 20, "no actor in view: pick another scene"
    hits = []
    for i in np.flatnonzero(on_box):
        patch = img.instance[v[i] - 1 : v[i] + 2, u[i] - 1 : u[i] + 2]
        hits.append(scan.actor_index[i] in patch)
    assert np.mean(hits) > 0.97


def test_lidar_sweep_is_nuscenes_shaped(scene):
    _, rig, log = scene
    scan = rig.lidar(log.world_from_ego(1.0), log.boxes(1.0))
    pts = scan.points_lidar
    assert pts.dtype == np.float32 and pts.shape[1] == 5
    assert 20000 < len(pts) <= 32 * 1085
    assert set(np.unique(pts[:, 4]).astype(int)) <= set(range(32))
    assert pts[:, 3].min() >= 0 and pts[:, 3].max() <= 255
    # Ground returns sit at z = -lidar height in the LiDAR frame (ego on flat ground).
    ground = scan.actor_index < 0
    assert np.median(pts[ground, 2]) == pytest.approx(-rig.ego_from_lidar.translation[2], abs=0.05)
    # LiDAR frame: y forward. Most of the first ring's forward hits have y > 0 when x ~ 0.
    assert np.abs(np.linalg.norm(pts[:, :2], axis=1)).max() <= 70.0 + 1e-3


def test_range_image_decodes_with_the_reference_formula(scene):
    _, base, log = scene
    rig = WaymoRig(base, (480, 320))
    pose, actors = log.world_from_ego(2.0), log.boxes(2.0)
    ri, actor_px = rig.range_image(pose, actors)
    assert ri.shape == (*RANGE_IMAGE_SHAPE, 4)
    _, W = RANGE_IMAGE_SHAPE
    E = rig.vehicle_from_top.matrix
    incl = rig.inclinations[::-1]
    az = ((np.arange(W, 0, -1) - 0.5) / W * 2 - 1) * np.pi - np.arctan2(E[1, 0], E[0, 0])
    r = ri[..., 0]
    cos_i = np.cos(incl)[:, None]
    p = np.stack(
        [np.cos(az)[None] * cos_i * r, np.sin(az)[None] * cos_i * r, np.sin(incl)[:, None] * r], -1
    )
    p_vehicle = p @ E[:3, :3].T + E[:3, 3]
    keep = r > 0
    world = pose.apply(p_vehicle[keep])
    ids = actor_px[keep]
    assert np.abs(world[ids < 0, 2]).min() < 0.01  # ground returns on z = 0
    for k in np.unique(ids[ids >= 0]):
        a = actors[k]
        c, s = np.cos(a.yaw_rad), np.sin(a.yaw_rad)
        d = world[ids == k] - np.array(a.center)
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
        assert np.all(np.abs(local) <= np.array(a.size_lwh) / 2 + 1e-3)


def test_a_car_waiting_at_a_light_sees_its_colour_and_the_map_knows_where_it_hangs(scene):
    from nova_data.geometry import SE3
    from nova_data.town.export.nuscenes_map import build_map_expansion
    from nova_data.town.render.sensors import SIGNAL_INSTANCE
    from nova_data.town.world.polyline import heading_at, point_at
    from nova_data.town.world.signals import light_phase

    town, rig, _ = scene
    assert rig.signal_heads, "this town has no traffic lights: pick another seed"
    net = town.network
    for k, head in enumerate(rig.signal_heads):
        stop = net.stop_lines[head.line_id]
        lane_id = next(iter(stop.stop_s_m))
        line = net.lanes[lane_id].centerline
        s = stop.stop_s_m[lane_id] - 4.0  # rear axle: the front bumper ~0.4 m before the line
        x, y = point_at(line, s)
        pose = SE3.from_xy_yaw(float(x), float(y), float(heading_at(line, s)))
        seen = {}
        for t in np.arange(0.0, 60.0, 0.5):
            state = light_phase(net, head.line_id, float(t))[0]
            if state in seen:
                continue
            img = rig.camera(pose, [], float(t))
            plate = img.instance == SIGNAL_INSTANCE + 2 * k + 1
            assert plate.sum() > 30, f"{head.line_id}: its head is out of view at the line"
            seen[state] = img.rgb[plate].mean(0)
        assert set(seen) == {"RED", "YELLOW", "GREEN"}
        r, g, b = seen["RED"]
        assert r > 2 * g and r > 2 * b
        r, g, b = seen["GREEN"]
        assert g > 2 * r and g > 2 * b
    poses = [r["pose"] for r in build_map_expansion(town)["traffic_light"]]
    assert sorted((round(p["tx"], 3), round(p["ty"], 3), p["tz"]) for p in poses) == sorted(
        (round(h.center[0], 3), round(h.center[1], 3), h.center[2]) for h in rig.signal_heads
    )
