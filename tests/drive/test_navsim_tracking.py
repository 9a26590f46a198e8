"""The plan tracker NAVSIM scores with (LQR and kinematic bicycle): it follows a straight
plan, a stop and a constant-curvature arc closely, rows of a batch are independent, and a
plan short of 4 s is refused."""

from __future__ import annotations

import numpy as np
import pytest

from nova_data.drive.scoring.navsim.tracking import (
    SPEED,
    STATE_SIZE,
    STEPS,
    YAW,
    TrackerParams,
    reference,
    simulate,
)

PARAMS = TrackerParams(wheelbase_m=2.588)
STEP_S = 0.5


def _initial(speed_mps: float) -> np.ndarray:
    s = np.zeros(STATE_SIZE)
    s[SPEED] = speed_mps
    return s


def _arc(speed_mps: float, radius_m: float) -> np.ndarray:
    t = STEP_S * np.arange(1, 9)
    yaw = speed_mps * t / radius_m
    return np.column_stack([radius_m * np.sin(yaw), radius_m * (1 - np.cos(yaw)), yaw])


def test_a_straight_plan_at_the_current_speed_is_followed_exactly():
    t = STEP_S * np.arange(1, 9)
    plan = np.column_stack([8.0 * t, 0 * t, 0 * t])
    states = simulate(plan[None], STEP_S, _initial(8.0)[None], PARAMS)[0]
    assert states.shape == (STEPS + 1, STATE_SIZE)
    np.testing.assert_allclose(states[:, 0], 8.0 * 0.1 * np.arange(STEPS + 1), atol=1e-6)
    np.testing.assert_allclose(states[:, [1, YAW]], 0.0, atol=1e-9)
    np.testing.assert_allclose(states[:, SPEED], 8.0, atol=1e-6)


def test_a_stop_is_tracked_to_rest_a_little_past_its_end():
    t = STEP_S * np.arange(1, 9)
    brake = np.minimum(t, 2.0)
    plan = np.column_stack([10 * brake - 2.5 * brake**2, 0 * t, 0 * t])  # 5 m/s^2 to 10 m
    states = simulate(plan[None], STEP_S, _initial(10.0)[None], PARAMS)[0]
    assert states[-1, SPEED] < 0.5
    # nuPlan's longitudinal LQR aims at the speed 1 s ahead through a 0.2 s lag: a hard
    # stop ends some metres late (3.5 m here), as NAVSIM's simulation of it does.
    assert 10.0 < states[-1, 0] < 14.0
    assert np.all(np.diff(states[:, 0]) >= -1e-9)  # never backwards


def test_an_arc_is_followed_within_half_a_metre():
    plan = _arc(8.0, 30.0)
    initial = _initial(8.0)
    initial[5] = np.arctan(PARAMS.wheelbase_m / 30.0)  # already steering into the arc
    states = simulate(plan[None], STEP_S, initial[None], PARAMS)[0]
    ref = reference(plan[None], STEP_S)[0]
    err = np.linalg.norm(states[:, :2] - ref[:, :2], axis=1)
    assert err.max() < 0.5
    assert abs(states[-1, YAW] - plan[-1, 2]) < 0.05


def test_rows_of_a_batch_are_independent():
    straight = np.column_stack([6.0 * STEP_S * np.arange(1, 9), np.zeros(8), np.zeros(8)])
    plans = np.stack([straight, _arc(8.0, 30.0)])
    initial = np.stack([_initial(6.0), _initial(8.0)])
    both = simulate(plans, STEP_S, initial, PARAMS)
    for k in range(2):
        alone = simulate(plans[k : k + 1], STEP_S, initial[k : k + 1], PARAMS)[0]
        np.testing.assert_allclose(both[k], alone, atol=1e-9)


def test_a_plan_short_of_four_seconds_is_refused():
    with pytest.raises(ValueError, match=r"does not reach 4\.0 s"):
        reference(np.zeros((1, 6, 3)), STEP_S)
