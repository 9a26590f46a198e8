"""Geometry core: property-based round trips, known values and rejected inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nova_data.errors import GeometryError
from nova_data.geometry import (
    SE3,
    bicycle_rollout,
    intrinsics_after_crop,
    intrinsics_after_resize,
    normalize_quaternion,
    project_points,
    quaternion_from_rotation,
    quaternion_from_yaw,
    rotation_from_quaternion,
    steering_from_curvature,
    steering_from_yaw_rate,
    wrap_angle,
    xy_from_frame,
    xy_to_frame,
    yaw_from_rotation,
)

finite = st.floats(-1.0, 1.0, allow_nan=False)
quaternions = st.tuples(finite, finite, finite, finite).filter(lambda q: np.linalg.norm(q) > 0.1)
translations = st.tuples(*[st.floats(-1e3, 1e3, allow_nan=False)] * 3)
K = np.array([[1252.8, 0.0, 826.6], [0.0, 1252.8, 470.0], [0.0, 0.0, 1.0]])


@given(quaternions)
def test_quaternion_matrix_round_trip(q):
    unit = normalize_quaternion(q)
    back = quaternion_from_rotation(rotation_from_quaternion(q))
    # q and -q are the same rotation; the canonical form has w >= 0.
    assert np.allclose(back, unit if unit[0] >= 0 else -unit, atol=1e-9) or (
        abs(unit[0]) < 1e-9 and np.allclose(np.abs(back), np.abs(unit), atol=1e-9)
    )
    r = rotation_from_quaternion(q)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


@given(quaternions, translations, quaternions, translations)
@settings(max_examples=50)
def test_transform_compose_and_inverse(q1, t1, q2, t2):
    a = SE3.from_quaternion(q1, t1)
    b = SE3.from_quaternion(q2, t2)
    points = np.random.default_rng(0).normal(size=(5, 3)) * 10
    assert np.allclose((a @ b).apply(points), a.apply(b.apply(points)), atol=1e-8)
    assert np.allclose(a.inverse().apply(a.apply(points)), points, atol=1e-8)
    assert np.allclose((a @ a.inverse()).matrix, np.eye(4), atol=1e-9)
    assert np.allclose(SE3.from_matrix(a.matrix).matrix, a.matrix)


def test_ninety_degree_yaw_quaternion():
    q = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    r = rotation_from_quaternion(q)
    assert np.allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    assert yaw_from_rotation(r) == pytest.approx(math.pi / 2)
    assert np.allclose(quaternion_from_yaw(math.pi / 2), q)
    assert SE3.from_xy_yaw(0, 0, math.pi / 2).yaw_rad == pytest.approx(math.pi / 2)


def test_quaternion_is_normalised():
    assert np.allclose(rotation_from_quaternion([2.0, 0, 0, 0]), np.eye(3))


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ([0.0, 0.0, 0.0, 0.0], "zero-norm quaternion"),
        ([np.nan, 0.0, 0.0, 1.0], "contains NaN"),
        ([1.0, 0.0, 0.0], r"expected shape \(4\), got \(3,\)"),
    ],
)
def test_bad_quaternions_are_rejected(bad, message):
    with pytest.raises(GeometryError, match=message):
        rotation_from_quaternion(bad, name="ego_pose abc123")
    with pytest.raises(GeometryError, match="ego_pose abc123"):
        rotation_from_quaternion(bad, name="ego_pose abc123")


def test_bad_transform_inputs_are_rejected():
    with pytest.raises(GeometryError, match=r"pose tok1\.translation: contains NaN"):
        SE3.from_quaternion([1, 0, 0, 0], [0.0, np.inf, 0.0], name="pose tok1")
    with pytest.raises(GeometryError, match=r"points: expected shape \(N, 3\), got \(4, 2\)"):
        SE3.identity().apply(np.zeros((4, 2)))
    with pytest.raises(GeometryError, match="not a rotation matrix"):
        quaternion_from_rotation(np.diag([1.0, 1.0, -1.0]))


def test_transform_does_not_change_its_input():
    points = np.ones((3, 3))
    SE3.from_xy_yaw(1.0, 2.0, 0.3).apply(points)
    assert np.all(points == 1.0)
    pose = SE3.identity()
    with pytest.raises(ValueError):
        pose.rotation[0, 0] = 5.0


def test_optical_axis_projects_to_principal_point():
    proj = project_points([[0.0, 0.0, 10.0]], K, 1600, 900)
    assert np.allclose(proj.uv[0], [826.6, 470.0])
    assert proj.valid[0]
    assert proj.depth_m[0] == 10.0


def test_projection_validity_mask():
    points = np.array(
        [
            [0.0, 0.0, -5.0],  # behind
            [0.0, 0.0, 0.5],  # in front but closer than the min depth
            [100.0, 0.0, 10.0],  # far right, outside
            [0.0, -100.0, 10.0],  # far above, outside
            [1.0, 1.0, 20.0],  # inside
        ]
    )
    proj = project_points(points, K, 1600, 900)
    assert proj.valid.tolist() == [False, False, False, False, True]


def test_intrinsics_after_resize_matches_a_resized_pixel():
    # A point at pixel centre u in the source lands at (u + 0.5) * s - 0.5 after cv2.resize.
    k2 = intrinsics_after_resize(K, (1600, 900), (1280, 720))
    point = np.array([[2.0, -1.0, 15.0]])
    uv_src = project_points(point, K, 1600, 900).uv[0]
    uv_dst = project_points(point, k2, 1280, 720).uv[0]
    assert np.allclose(uv_dst, (uv_src + 0.5) * 0.8 - 0.5)
    square = intrinsics_after_resize(K, (1600, 900), (224, 224))
    assert square[0, 0] == pytest.approx(1252.8 * 224 / 1600)
    assert square[1, 1] == pytest.approx(1252.8 * 224 / 900)


def test_intrinsics_after_crop():
    k2 = intrinsics_after_crop(K, 100, 50)
    assert k2[0, 2] == pytest.approx(726.6)
    assert k2[1, 2] == pytest.approx(420.0)


def test_se2_round_trip():
    pts = np.array([[10.0, 5.0], [-3.0, 2.0]])
    local = xy_to_frame(pts, [1.0, 1.0], math.pi / 2)
    # A point due north of an ego facing north is straight ahead.
    assert np.allclose(xy_to_frame([[1.0, 11.0]], [1.0, 1.0], math.pi / 2), [[10.0, 0.0]])
    assert np.allclose(xy_from_frame(local, [1.0, 1.0], math.pi / 2), pts)
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)


def test_constant_steering_traces_a_circle():
    wheelbase, steer = 2.588, 0.2
    radius = wheelbase / math.tan(steer)
    states = bicycle_rollout(
        [0.0, 0.0, 0.0], steer, 5.0, wheelbase_m=wheelbase, dt_s=0.1, steps=200
    )
    centre = np.array([0.0, radius])  # turning left: centre on the left
    distances = np.linalg.norm(states[:, :2] - centre, axis=1)
    assert np.allclose(distances, radius, atol=1e-9)
    # Yaw advances by distance / radius.
    assert states[-1, 2] == pytest.approx(200 * 0.5 / radius)


def test_straight_rollout_and_inverse_steering():
    states = bicycle_rollout([1.0, 2.0, math.pi / 2], 0.0, 2.0, wheelbase_m=2.9, dt_s=0.5, steps=4)
    assert np.allclose(states[-1], [1.0, 6.0, math.pi / 2])
    steer = 0.15
    kappa = math.tan(steer) / 2.9
    assert steering_from_curvature(kappa, 2.9) == pytest.approx(steer)
    assert steering_from_yaw_rate(kappa * 10.0, 10.0, 2.9) == pytest.approx(steer)
    # Nearly stopped: the speed floor keeps the angle bounded.
    assert steering_from_yaw_rate(0.5, 0.01, 2.9) == pytest.approx(math.atan(2.9 * 0.5 / 1.0))


def test_bicycle_rejects_bad_input():
    with pytest.raises(GeometryError, match="wheelbase_m"):
        bicycle_rollout([0, 0, 0], 0.1, 1.0, wheelbase_m=0.0, dt_s=0.1, steps=2)
    with pytest.raises(GeometryError, match="start_xy_yaw: contains NaN"):
        bicycle_rollout([np.nan, 0, 0], 0.1, 1.0, wheelbase_m=2.0, dt_s=0.1, steps=2)
