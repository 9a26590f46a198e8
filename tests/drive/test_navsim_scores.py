"""NAVSIM's sub-scores on hand-built scenes (tests/drive/navsim_cases.py), each case's
value exact: drivable area, driving direction, traffic light, at-fault versus not-at-fault
collisions, progress, comfort (history and two-frame), the human filter, and the logged
expert scoring 1 where nothing charges it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from nova_data.drive.scoring.navsim.metrics import progress_m, score_states
from nova_data.drive.scoring.navsim.score import SUB_SCORES, score_scenes
from nova_data.drive.scoring.navsim.tracking import STEPS, TrackerParams, simulate
from tests.drive.navsim_cases import (
    STEP_S,
    WHEELBASE_M,
    following,
    later,
    parked,
    road_mask,
    scene,
    stopping,
    straight,
)


def _rows(scenes, plans: dict) -> dict[str, dict]:
    """record id -> the scored row of one method's plans."""
    rows = score_scenes(scenes, {"m": plans}, STEP_S)["m"]["rows"]
    return {r["record_id"]: r for r in rows}


def _states(sc, plan):
    return simulate(plan[None], STEP_S, sc.initial[None], TrackerParams(WHEELBASE_M))[0]


def _lateral(speed_mps: float, y_of_t) -> np.ndarray:
    """(8, 3) poses along x at ``speed_mps`` with y = y_of_t(t), heading along the path."""
    t = STEP_S * np.arange(0, 9)
    x, y = speed_mps * t, np.array([y_of_t(v) for v in t])
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    return np.column_stack([x, y, yaw])[1:]


def test_the_logged_expert_scores_one_where_nothing_charges_it():
    first = scene(10.0)
    second = later(first, "r1")
    rows = _rows([first, second], {"r0": first.human, "r1": second.human})
    for rid in ("r0", "r1"):
        for k in SUB_SCORES:
            if rid == "r0" and k == "two_frame_extended_comfort":
                assert rows[rid][k] is None  # no plan 0.5 s before the first
            else:
                assert rows[rid][k] == 1.0, (rid, k)
        assert rows[rid]["epdms"] == 1.0 and rows[rid]["pdms"] == 1.0


def test_leaving_the_drivable_area_scores_zero():
    sc = scene(10.0)
    plan = _lateral(10.0, lambda t: -2.0 * t)  # 8 m to the right after 4 s: off the road
    row = _rows([sc], {"r0": plan})["r0"]
    assert row["drivable_area_compliance"] == 0.0 and row["epdms"] == 0.0
    assert _rows([sc], {"r0": sc.human})["r0"]["drivable_area_compliance"] == 1.0


@pytest.mark.parametrize(("speed", "expected"), [(10.0, 0.0), (3.0, 0.5)])
def test_driving_in_the_oncoming_lane_is_charged_by_distance(speed, expected):
    sc = scene(speed, mask=road_mask(8.0))
    plan = _lateral(speed, lambda t: min(3.5, 3.5 * t / 0.5))  # in the oncoming lane by 0.5 s
    row = _rows([sc], {"r0": plan})["r0"]
    assert row["drivable_area_compliance"] == 1.0
    assert row["driving_direction_compliance"] == expected


def test_running_a_red_light_scores_zero_and_stopping_before_it_one():
    stop_line = shapely.box(20.0, -1.75, 20.5, 1.75)
    human = stopping(10.0, 11.0)  # tracked, the log stops with its front short of the line
    red = np.ones(STEPS + 1, bool)
    sc = scene(10.0, human, red=red, stop_line=stop_line)
    assert _rows([sc], {"r0": straight(10.0)})["r0"]["traffic_light_compliance"] == 0.0
    states = _states(sc, human)
    assert states[-1, 0] + 4.5 - 0.9 < 20.0
    assert _rows([sc], {"r0": human})["r0"]["traffic_light_compliance"] == 1.0
    # Where the source records no light, TLC is not available and leaves the product.
    unknown = scene(10.0, human, lights=False)
    row = _rows([unknown], {"r0": straight(10.0)})["r0"]
    assert row["traffic_light_compliance"] is None
    assert row["epdms"] > 0.0


def test_hitting_a_stopped_car_is_at_fault_and_an_object_half():
    human = stopping(10.0, 14.0)
    car = scene(10.0, human, agents=[parked(25.0)])
    assert _rows([car], {"r0": straight(10.0)})["r0"]["no_at_fault_collisions"] == 0.0
    cone = scene(10.0, human, agents=[parked(25.0, is_agent=False)])
    assert _rows([cone], {"r0": straight(10.0)})["r0"]["no_at_fault_collisions"] == 0.5
    # Stopping before it: no contact.
    assert _rows([car], {"r0": human})["r0"]["no_at_fault_collisions"] == 1.0


def test_being_rear_ended_while_stopped_is_not_at_fault():
    still = np.zeros((8, 3))
    sc = scene(0.0, still, agents=[following(-12.0, 8.0)])
    states = _states(sc, still)
    ego_rear = states[:, 0] - 0.9
    car_front = sc.agents[0, :, 0] + 4.5 / 2
    assert (car_front >= ego_rear).any()  # the car does run into the ego's back
    row = _rows([sc], {"r0": still})["r0"]
    assert row["no_at_fault_collisions"] == 1.0 and row["epdms"] == 1.0


def test_stopping_short_is_charged_progress_against_the_human():
    sc = scene(10.0)
    plan = stopping(10.0, 20.0)
    row = _rows([sc], {"r0": plan})["r0"]
    ours, human = progress_m(_states(sc, plan), sc), progress_m(_states(sc, sc.human), sc)
    assert 15.0 < ours < 25.0 and 35.0 < human < 45.0
    assert row["ego_progress"] == pytest.approx(ours / human, abs=1e-12)
    c = score_states(_states(sc, plan), sc)["comfort"]
    assert row["pdms"] == pytest.approx((5 + 5 * ours / human + 2 * c) / 12, abs=1e-12)
    # Below 5 m of progress for both, EP is 1.
    still = scene(0.0, np.zeros((8, 3)))
    assert _rows([still], {"r0": np.zeros((8, 3))})["r0"]["ego_progress"] == 1.0


def test_a_hard_stop_fails_history_comfort_and_a_changed_plan_two_frame_comfort():
    first = scene(10.0)
    second = later(first, "r1")
    harsh = stopping(10.0, 5.0)  # 10 m/s to rest in 1 s: -10 m/s^2
    rows = _rows([first, second], {"r0": first.human, "r1": harsh})
    assert rows["r1"]["history_comfort"] == 0.0
    assert rows["r1"]["two_frame_extended_comfort"] == 0.0
    assert rows["r1"]["epdms"] == pytest.approx(
        rows["r1"]["ego_progress"] * 5 / 16 + 5 / 16 + 2 / 16
    )
    # The same plan twice, 0.5 s apart, is consistent.
    rows = _rows([first, second], {"r0": first.human, "r1": second.human})
    assert rows["r1"]["two_frame_extended_comfort"] == 1.0


def test_a_sub_score_the_human_also_fails_does_not_count():
    # The map ends 20 m ahead: the logged future leaves the known drivable area too.
    sc = scene(10.0, mask=road_mask(x_max_m=20.0))
    plan = straight(10.0)
    assert score_states(_states(sc, plan), sc)["drivable_area_compliance"] == 0.0
    assert score_states(_states(sc, sc.human), sc)["drivable_area_compliance"] == 0.0
    assert _rows([sc], {"r0": plan})["r0"]["drivable_area_compliance"] == 1.0


def test_a_plan_short_of_four_seconds_or_not_finite_is_left_out():
    sc = scene(10.0)
    bad = straight(10.0)
    bad[3, 1] = math.nan
    out = score_scenes([sc], {"short": {"r0": straight(10.0, 3.0)}, "nan": {"r0": bad}}, STEP_S)
    assert out["short"] == {"rows": [], "unplanned": 1}
    assert out["nan"] == {"rows": [], "unplanned": 1}
