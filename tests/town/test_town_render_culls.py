"""The renderers' and the collision check's culls skip work, never a pixel, ray or contact.

Each cull is compared against the exhaustive path it replaces, on generated scenes: the
outputs must be equal element for element, not merely close, so closed-loop episodes (and
the scores recorded in docs/) replay exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import nova_data.drive.env.closed_loop as closed_loop
import nova_data.town.render.camera_render as camera_render
import nova_data.town.render.lidar_render as lidar_render
from nova_data.drive.env.closed_loop import ClosedLoopTown
from nova_data.geometry import SE3
from nova_data.town.config import TownConfig
from nova_data.town.render.camera_render import RenderBox, render_camera
from nova_data.town.render.lidar_render import BoxSet, cast_rays, nuscenes_beam_directions
from nova_data.town.render.texture import paint_ground
from nova_data.town.world.boxes import footprints_overlap
from nova_data.town.world.town import Town

CONFIG = TownConfig(image_size=(320, 180))


@pytest.fixture(scope="module")
def town_and_texture():
    town = Town.generate(CONFIG, seed=2)
    return town, paint_ground(town.layout, town.network)


def _random_boxes(rng: np.random.Generator, n: int, around_xy) -> list[RenderBox]:
    """Boxes all round a point: ahead, behind, beside, straddling the camera, tall, flat."""
    boxes = []
    for i in range(n):
        r, a = rng.uniform(0.0, 60.0), rng.uniform(-math.pi, math.pi)
        size = tuple(rng.uniform([0.5, 0.5, 0.3], [12.0, 6.0, 15.0]))
        centre = (around_xy[0] + r * math.cos(a), around_xy[1] + r * math.sin(a), size[2] / 2)
        rgb = tuple(int(c) for c in rng.integers(0, 256, 3))
        boxes.append(RenderBox(centre, size, float(rng.uniform(-math.pi, math.pi)), rgb, i))
    return boxes


def test_view_cull_changes_no_pixel_and_skips_most_boxes(town_and_texture, monkeypatch):
    _, texture = town_and_texture
    rng = np.random.default_rng(0)
    K = np.array([[250.0, 0.0, 160.0], [0.0, 250.0, 90.0], [0.0, 0.0, 1.0]])
    culled = total = 0
    for _ in range(6):
        x, y = rng.uniform(-40.0, 40.0, 2)
        # Camera looking along a random heading, 1.5 m up (OpenCV axes from a yaw).
        world_from_ego = SE3.from_xy_yaw(float(x), float(y), float(rng.uniform(-3.1, 3.1)))
        ego_from_camera = SE3(
            np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
            np.array([1.0, 0.0, 1.5]),
        )
        pose = world_from_ego @ ego_from_camera
        boxes = _random_boxes(rng, 60, (x, y))
        fast = render_camera(K, (320, 180), pose, texture, boxes)
        keep = camera_render._may_be_in_view(boxes, pose.inverse(), K, 320, 180)
        culled, total = culled + int((~keep).sum()), total + len(boxes)
        with monkeypatch.context() as m:
            m.setattr(camera_render, "_may_be_in_view", lambda b, *_: np.ones(len(b), bool))
            every = render_camera(K, (320, 180), pose, texture, boxes)
        np.testing.assert_array_equal(fast.rgb, every.rgb)
        np.testing.assert_array_equal(fast.depth_m, every.depth_m)
        np.testing.assert_array_equal(fast.instance, every.instance)
        assert (every.instance >= 0).any(), "some box must be in view for the test to mean much"
    assert culled > total / 3, (culled, total)


def test_view_cull_keeps_a_box_that_straddles_the_camera_or_an_edge():
    K = np.array([[200.0, 0.0, 100.0], [0.0, 200.0, 50.0], [0.0, 0.0, 1.0]])
    camera_from_world = SE3.identity()  # camera axes = world axes: z forward
    boxes = [
        RenderBox((0.0, 0.0, 0.1), (2.0, 2.0, 2.0), 0.0, (0, 0, 0), 0),  # round the camera
        RenderBox((6.0, 0.0, 10.0), (2.0, 2.0, 2.0), 0.0, (0, 0, 0), 1),  # u ~ 220 > W: partly in
        RenderBox((40.0, 0.0, 10.0), (2.0, 2.0, 2.0), 0.0, (0, 0, 0), 2),  # far right: out
        RenderBox((0.0, -30.0, 10.0), (2.0, 2.0, 2.0), 0.0, (0, 0, 0), 3),  # far above: out
        RenderBox((0.0, 0.0, -10.0), (2.0, 2.0, 2.0), 0.0, (0, 0, 0), 4),  # behind: out
        RenderBox((0.0, 0.0, 30.0), (2.0, 2.0, 2.0), 0.0, (0, 0, 0), 5),  # ahead: in
    ]
    keep = camera_render._may_be_in_view(boxes, camera_from_world, K, 200, 100)
    assert keep.tolist() == [True, True, False, False, False, True]


@pytest.mark.parametrize("centre", [0.0, 3.1, -3.1, math.pi, -math.pi, 1.0])
def test_azimuth_index_returns_exactly_the_rays_of_a_wrapped_sector(centre):
    rng = np.random.default_rng(1)
    az = rng.uniform(-math.pi, math.pi, 5000)
    index = lidar_render._AzimuthIndex(az)
    for half in (1e-3, 0.2, 1.5, 3.0):
        got = index.within(centre, half)
        assert len(np.unique(got)) == len(got)
        off = np.abs(np.angle(np.exp(1j * (az - centre))))
        assert set(np.flatnonzero(off <= half - 1e-12)) <= set(got.tolist())
        assert set(got.tolist()) <= set(np.flatnonzero(off <= half + 1e-12))


def test_lidar_hits_equal_an_exhaustive_cast(town_and_texture, monkeypatch):
    """The sector cull against every ray tested against every box."""
    _, texture = town_and_texture
    rng = np.random.default_rng(3)
    n = 40
    boxes = BoxSet(
        np.column_stack([rng.uniform(-40, 40, (n, 2)), rng.uniform(0.5, 4.0, n)]),
        rng.uniform([0.3, 0.3, 0.5], [6.0, 3.0, 4.0], (n, 3)),
        rng.uniform(-math.pi, math.pi, n),
        rng.uniform(0, 255, n),
        np.arange(n),
    )
    dirs, _ = nuscenes_beam_directions(400)
    origin = np.array([0.5, -0.3, 1.8])
    fast = cast_rays(origin, dirs, boxes, texture, 70.0)

    class EveryRay:
        def __init__(self, azimuth):
            self.n = len(azimuth)

        def within(self, centre, half):
            return np.arange(self.n)

    monkeypatch.setattr(lidar_render, "_AzimuthIndex", EveryRay)
    every = cast_rays(origin, dirs, boxes, texture, 70.0)
    assert (fast.box >= 0).sum() > 1000
    np.testing.assert_array_equal(fast.range_m, every.range_m)
    np.testing.assert_array_equal(fast.box, every.box)
    np.testing.assert_array_equal(fast.points_world, every.points_world)
    np.testing.assert_array_equal(fast.intensity, every.intensity)


@pytest.mark.slow
def test_collision_cull_finds_every_contact_the_exhaustive_check_finds(monkeypatch):
    """The ego put down at poses on and round buildings, cars and parked cars: the
    distance cull reports the same contact as testing every pair, with fewer tests."""
    env = ClosedLoopTown(TownConfig(), seed=0, render=False)
    env.reset(0)
    rng = np.random.default_rng(4)
    targets = [b.center[:2] for b in env.town.layout.buildings[:12]]
    targets += [a.center[:2] for a in env.world.actor_boxes()[:12]]
    poses = [
        (t[0] + rng.normal(0.0, 4.0), t[1] + rng.normal(0.0, 4.0), rng.uniform(-3.2, 3.2))
        for t in targets
        for _ in range(12)
    ]
    calls = []

    def counting_overlap(a, b):
        calls.append(1)
        return footprints_overlap(a, b)

    def contacts() -> list[str | None]:
        found = []
        for x, y, yaw in poses:
            env.reset(0)
            env.world.ego.state.x_m, env.world.ego.state.y_m, env.world.ego.state.yaw_rad = (
                x,
                y,
                yaw,
            )
            env._check()
            found.append(env.status.collided_with)
        return found

    monkeypatch.setattr(closed_loop, "footprints_overlap", counting_overlap)
    fast = contacts()
    fast_calls = len(calls)
    monkeypatch.setattr(closed_loop, "_MARGIN_M", 1e9)  # the cull lets every pair through
    calls.clear()
    every = contacts()
    assert fast == every
    assert sum(c is not None for c in fast) > len(poses) / 4, fast
    assert {c.split("-")[0] for c in fast if c} >= {"building", "parked"}, set(fast)
    assert fast_calls < len(calls) / 5, (fast_calls, len(calls))
