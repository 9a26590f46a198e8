"""Open-loop planning metrics (scoring/planning.py) on hand-built episodes whose answers
are known from the definitions: ST-P3's mean over the steps up to t, UniAD's step at t."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nova_data.drive.scoring.planning import (
    boxes_overlap,
    held_action_plan,
    planning_records,
    reference_plans,
    score_plans,
)

STEP_S = 0.5
COUNT_ALL = {"exclude_logged_collisions": False}  # the plans below are the logged future
EGO = (4.0, 2.0, 1.0)  # length, width, rear overhang: the box centre is 1 m ahead


def _agent(track_id, x, y, length=0.5, width=0.5, yaw=0.0):
    return {
        "track_id": track_id,
        "category": "movable_object.barrier",
        "x_m": x,
        "y_m": y,
        "z_m": 0.5,
        "length_m": length,
        "width_m": width,
        "height_m": 1.0,
        "yaw_rad": yaw,
        "vx_mps": 0.0,
        "vy_mps": 0.0,
    }


def _drive(n=11, speed=10.0, agents_world=(), episode="ep", split="val", steps=8):
    """Records at 2 Hz of an ego driving east along y = 0 at ``speed``; ``agents_world``:
    (track id, world x, world y) of parked agents, in every record."""
    rows = []
    for i in range(n):
        t = i * STEP_S
        x = speed * t
        future_t = STEP_S * np.arange(1, steps + 1)
        valid = t + future_t <= (n - 1) * STEP_S + 1e-9
        future = np.stack([speed * future_t, 0 * future_t, 0 * future_t], 1) * valid[:, None]
        rows.append(
            {
                "record_id": f"{episode}/{i:06d}",
                "split": split,
                "episode_id": episode,
                "dataset": "synthetic",
                "timestamp_us": 1_000_000 + round(t * 1e6),
                "ego_pose": np.array([x, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
                "ego_dimensions_m": np.array(EGO, np.float32),
                "agents": [_agent(tid, ax - x, ay) for tid, ax, ay in agents_world],
                "future_xyyaw": future.astype(np.float32),
                "future_valid": valid,
                "speed_mps": speed,
                "steer_rad": 0.0,
            }
        )
    return planning_records(rows)


def test_a_straight_drive_at_constant_speed_scores_zero_for_constant_velocity():
    recs = _drive()
    plans = reference_plans(recs, STEP_S)
    for name in ("expert (logged future)", "constant velocity"):
        result = score_plans(recs, plans[name], STEP_S)["all"]
        for convention in ("stp3", "uniad"):
            m = result[convention]
            for h in ("1s", "2s", "3s"):
                assert m[f"l2_{h}_m"] == 0.0 and m[f"collision_{h}_pct"] == 0.0
    # The records from 3.5 s on lack a 3 s future: ST-P3 and UniAD both count 5 at 3 s.
    m = score_plans(recs, plans["constant velocity"], STEP_S)["all"]
    assert m["stp3"]["records_3s"] == 5 and m["uniad"]["records_3s"] == 5
    assert m["uniad"]["records_1s"] == 9


def test_the_two_conventions_differ_as_defined_on_a_growing_error():
    recs = _drive()
    first = recs[0]
    lateral = STEP_S * np.arange(1, 9)  # 0.5 m more at every step
    plan = first.future.copy()
    plan[:, 1] = lateral
    m = score_plans(recs, {first.record_id: plan}, STEP_S)["all"]
    assert m["records"] == 1
    assert m["uniad"]["l2_1s_m"] == pytest.approx(1.0)
    assert m["uniad"]["l2_2s_m"] == pytest.approx(2.0)
    assert m["uniad"]["l2_3s_m"] == pytest.approx(3.0)
    assert m["stp3"]["l2_1s_m"] == pytest.approx(0.75)  # (0.5 + 1.0) / 2
    assert m["stp3"]["l2_2s_m"] == pytest.approx(1.25)  # (0.5 + ... + 2.0) / 4
    assert m["stp3"]["l2_3s_m"] == pytest.approx(1.75)  # (0.5 + ... + 3.0) / 6
    assert m["uniad"]["l2_avg_m"] == pytest.approx(2.0)


def test_a_collision_at_exactly_2_s():
    # The ego box spans [x - 1, x + 3]; a 0.5 m barrier centred at x = 21 m is inside it
    # only when the rear axle is at x = 20 m, i.e. at t = 2 s (1.5 s: [14, 18]; 2.5 s:
    # [24, 28]).
    recs = _drive(agents_world=[("barrier", 21.0, 0.0)])
    first = recs[0]
    m = score_plans(recs, {first.record_id: first.future}, STEP_S, **COUNT_ALL)["all"]
    assert m["uniad"]["collision_1s_pct"] == 0.0
    assert m["uniad"]["collision_2s_pct"] == 100.0
    assert m["uniad"]["collision_3s_pct"] == 0.0
    assert m["stp3"]["collision_1s_pct"] == 0.0
    assert m["stp3"]["collision_2s_pct"] == pytest.approx(25.0)  # 1 of the 4 steps
    assert m["stp3"]["collision_3s_pct"] == pytest.approx(100 / 6)  # 1 of the 6 steps
    # Side by side 1.5 m off the path it is missed by 0.25 m (half widths 1 + 0.25).
    recs = _drive(agents_world=[("barrier", 21.0, 1.5)])
    m = score_plans(recs, {recs[0].record_id: recs[0].future}, STEP_S, **COUNT_ALL)["all"]
    assert m["uniad"]["collision_2s_pct"] == 0.0


def test_agents_come_from_the_later_records_in_the_current_ego_frame():
    # The barrier is only in the record at 2 s: the plan of record 0 meets it there.
    recs = _drive()
    rows = _drive(agents_world=[("barrier", 21.0, 0.0)])
    at_2s = rows[4]
    recs[4] = at_2s
    m = score_plans(recs, {recs[0].record_id: recs[0].future}, STEP_S, **COUNT_ALL)
    assert m["all"]["uniad"]["collision_2s_pct"] == 100.0
    # Record 4 holds an agent that record 0 does not: nothing gone; then records 5, 6, 7
    # ... do not hold it: 8 steps of record 4 (and earlier records' later steps) lose it.
    assert m["excluded"]["agents_gone_from_a_later_record"] > 0


def test_a_step_where_the_logged_future_collides_counts_as_none_for_every_plan():
    # The barrier meets the logged future at 2 s only; the plan also swerves into a
    # second barrier at 1 s (y = 2). ST-P3 / UniAD: the 2 s collision is not counted, the
    # 1 s one is, and the record still counts at every horizon.
    recs = _drive(agents_world=[("barrier", 21.0, 0.0), ("side", 11.0, 2.0)])
    first = recs[0]
    plan = first.future.copy()
    plan[1, 1] = 2.0  # 1 s: 2 m to the left, onto the side barrier
    excluded = score_plans(recs, {first.record_id: plan}, STEP_S)
    counted = score_plans(recs, {first.record_id: plan}, STEP_S, **COUNT_ALL)
    assert excluded["logged_collisions_excluded"] and not counted["logged_collisions_excluded"]
    e, c = excluded["all"]["uniad"], counted["all"]["uniad"]
    assert e["collision_1s_pct"] == c["collision_1s_pct"] == 100.0
    assert c["collision_2s_pct"] == 100.0 and e["collision_2s_pct"] == 0.0
    assert e["records_2s"] == c["records_2s"] == 1
    assert excluded["excluded"]["steps_where_the_logged_future_collides"] == 1
    expert = score_plans(recs, reference_plans(recs, STEP_S)["expert (logged future)"], STEP_S)
    assert expert["all"]["uniad"]["collision_2s_pct"] == 0.0  # zero by construction
    floor = score_plans(
        recs, reference_plans(recs, STEP_S)["expert (logged future)"], STEP_S, **COUNT_ALL
    )
    assert floor["all"]["uniad"]["collision_2s_pct"] > 0.0  # the floor, counted


def test_steps_past_the_episode_end_are_excluded_and_counted():
    recs = _drive(n=3)  # 0, 0.5, 1.0 s
    m = score_plans(recs, reference_plans(recs, STEP_S)["constant velocity"], STEP_S)
    # steps with a later record: record 0 has 2, record 1 has 1, record 2 none: 24 - 3.
    assert m["excluded"]["future_steps_without_a_record"] == 21
    assert m["all"]["uniad"]["records_1s"] == 1  # record 0 only: 1.5 s is past the end
    assert m["all"]["uniad"]["collision_2s_pct"] is None and m["all"]["uniad"]["records_2s"] == 0


def test_per_split_and_overall():
    recs = _drive(split="train", episode="a") + _drive(split="val", episode="b", speed=5.0)
    plans = reference_plans(recs, STEP_S)["constant velocity"]
    m = score_plans(recs, plans, STEP_S)
    assert set(m["by_split"]) == {"train", "val"}
    assert m["all"]["records"] == m["by_split"]["train"]["records"] + 11 == 22


def test_box_overlap_by_separating_axes():
    a = np.array([0.0, 0.0, 0.0, 4.0, 2.0])
    far = np.array([[3.0, 0.0, 0.0, 1.0, 1.0], [0.0, 1.6, 0.0, 1.0, 1.0]])
    near = np.array([[2.4, 0.0, 0.0, 1.0, 1.0], [0.0, 1.4, 0.0, 1.0, 1.0]])
    assert not boxes_overlap(a, far).any() and boxes_overlap(a, near).all()
    # A unit square turned 45 degrees reaches 0.707 m from its centre: at x = 2.6 it
    # touches the 4 m box (front edge x = 2) only when turned.
    turned = np.array([[2.6, 0.0, math.pi / 4, 1.0, 1.0], [2.6, 0.0, 0.0, 1.0, 1.0]])
    assert boxes_overlap(a, turned).tolist() == [True, False]
    # Turned 90 degrees, a 4 x 2 box is 2 x 4: corner cases on both axes.
    assert boxes_overlap(np.array([0, 0, math.pi / 2, 4.0, 2.0]), np.array([[0, 2.4, 0, 1, 1]]))[0]
    assert not boxes_overlap(
        np.array([0, 0, math.pi / 2, 4.0, 2.0]), np.array([[1.6, 0, 0, 1, 1]])
    )[0]


def test_held_action_plan_is_the_bicycle_model():
    straight = held_action_plan(0.0, 10.0, 2.6, STEP_S, 6)
    assert straight[:, 0] == pytest.approx(5.0 * np.arange(1, 7))
    assert np.abs(straight[:, 1:]).max() == 0.0
    left = held_action_plan(0.2, 5.0, 2.6, STEP_S, 6)
    assert (left[-1, 1] > 0) and left[-1, 2] == pytest.approx(5.0 * math.tan(0.2) / 2.6 * 3.0)


def test_score_data_prints_both_conventions_with_the_reference_rows(built_dataset, tmp_path):
    import json

    from click.testing import CliRunner
    from nova_data_cli.main import cli

    out = tmp_path / "score"
    result = CliRunner().invoke(cli, ["score", "--data", str(built_dataset), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "(stp3)" in result.output and "(uniad)" in result.output
    assert "collision 3s (%)" in result.output
    planning = json.loads((out / "open_loop_planning.json").read_text())
    assert set(planning) == {"expert (logged future)", "constant velocity"}
    expert = planning["expert (logged future)"]["all"]
    for convention in ("stp3", "uniad"):
        assert expert[convention]["l2_1s_m"] == 0.0  # the logged future against itself
        assert expert[convention]["records_1s"] > 0
    assert (out / "open_loop.md").read_text().count("| expert (logged future) |") == 2
    # Nothing to score is a usage error, not an empty table.
    bare = CliRunner().invoke(cli, ["score", "--data", str(built_dataset), "--no-baselines"])
    assert bare.exit_code == 2 and "--baselines" in bare.output


def test_a_waypoint_plan_heads_along_each_step_and_keeps_it_when_standing():
    from nova_data.drive.scoring.planning import waypoint_plan

    plan = waypoint_plan([(1.0, 0.0), (1.0, 1.0), (1.0, 1.0), (0.0, 1.0)])
    assert plan[:, :2].tolist() == [[1, 0], [1, 1], [1, 1], [0, 1]]
    assert plan[:, 2] == pytest.approx([0.0, math.pi / 2, math.pi / 2, math.pi])
    # Fewer waypoints than future steps: the steps after them are not scored.
    recs = _drive()
    m = score_plans(recs, {recs[0].record_id: waypoint_plan([(5.0, 0.0), (10.0, 0.0)])}, STEP_S)
    assert m["all"]["uniad"]["l2_1s_m"] == 0.0 and m["all"]["uniad"]["records_2s"] == 0


def test_the_logged_future_is_not_scored_past_its_last_valid_step():
    # Record 8 (t = 4 s, rear axle at x = 40 m) with a future valid for its first step
    # only, zeros after (as a log that ends between records pads it), while the record at
    # 5 s exists and holds a barrier where record 8's ego box stands (x = 41 m): the
    # padding would stand the expert there. The expert row's plan stops at the last valid
    # step, so the 1 s step is not scored rather than scored as a collision.
    from dataclasses import replace

    recs = _drive()
    recs[10] = _drive(agents_world=[("barrier", 41.0, 0.0)])[10]
    r8 = recs[8]
    valid = np.zeros_like(r8.valid)
    valid[0] = True
    recs[8] = r8 = replace(r8, valid=valid, future=r8.future * valid[:, None])
    plan = reference_plans(recs, STEP_S)["expert (logged future)"][r8.record_id]
    assert len(plan) == 1
    m = score_plans(recs, {r8.record_id: plan}, STEP_S, **COUNT_ALL)["all"]["uniad"]
    assert m["records_1s"] == 0 and m["collision_1s_pct"] is None
    padded = score_plans(recs, {r8.record_id: r8.future}, STEP_S, **COUNT_ALL)["all"]["uniad"]
    assert padded["collision_1s_pct"] == 100.0  # what the zeros did
