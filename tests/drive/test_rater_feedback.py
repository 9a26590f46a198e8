"""The Rater Feedback Score and ADE on hand-built cases whose values follow from the
published definition (shared/reference/wod-e2e-format.md section 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nova_data.drive.scoring.rater_feedback import cluster_key, plan_waypoints, score_rfs
from nova_data.features.rater_feedback import frame_rfs, normalize_rated, trust_scale

T = 0.25 * np.arange(1, 21)


def straight(speed_mps: float) -> np.ndarray:
    return np.stack([speed_mps * T, 0 * T], axis=1)


def rated_set(*trajectories, scores):
    return normalize_rated(list(trajectories), list(scores))


def test_a_prediction_on_the_best_trajectory_scores_its_rating():
    xy, scores, _ = rated_set(straight(11.0), straight(5.0), scores=[9.0, 3.0])
    score, inside = frame_rfs(straight(11.0), xy, scores, speed_mps=11.0)
    assert inside and score == pytest.approx(9.0, abs=1e-12)


def test_just_outside_the_trust_region_decays_by_a_tenth_per_region_size():
    # v0 = 11 m/s: full-size regions (lateral 1.0 m at 3 s, 1.8 m at 5 s). 10 % outside
    # laterally at both checkpoints: 10 * 0.1 ** 0.1, above the 4.0 floor.
    xy, scores, _ = rated_set(straight(11.0), scores=[10.0])
    pred = straight(11.0).copy()
    pred[11, 1], pred[19, 1] = 1.1, 1.98
    score, inside = frame_rfs(pred, xy, scores, speed_mps=11.0)
    assert not inside
    assert score == pytest.approx(10 * 0.1**0.1, abs=1e-9)


def test_standing_still_against_a_moving_rating_gets_the_floor():
    xy, scores, _ = rated_set(straight(10.0), scores=[10.0])
    score, inside = frame_rfs(np.zeros((20, 2)), xy, scores, speed_mps=10.0)
    assert not inside and score == 4.0


def test_the_trust_region_shrinks_at_low_speed_and_is_longer_along_the_path():
    assert trust_scale(0.0) == 0.5 and trust_scale(11.0) == 1.0
    assert trust_scale(6.2) == pytest.approx(0.75)
    xy, scores, _ = rated_set(straight(1.0), scores=[8.0])
    pred = straight(1.0).copy()
    pred[11, 1], pred[19, 1] = 0.49, 0.89  # inside the half-size lateral region (0.5, 0.9)
    assert frame_rfs(pred, xy, scores, speed_mps=1.0) == (pytest.approx(8.0), True)
    pred = straight(1.0).copy()
    pred[11, 0] += 1.9  # 1.9 m ahead: inside 4 x 0.5 longitudinally
    pred[19, 0] += 3.5
    assert frame_rfs(pred, xy, scores, speed_mps=1.0)[1]


def test_a_stopped_rating_keeps_its_last_direction():
    stop = straight(4.0)
    stop[10:] = stop[9]  # stands still from 2.5 s: its +x direction carries on
    xy, scores, _ = rated_set(stop, scores=[7.0])
    half_lat = 1.0 * trust_scale(4.0)  # 0.635 m at 3 s; longitudinal 4x that
    ahead, aside = stop.copy(), stop.copy()
    ahead[11, 0] += 1.9  # longitudinal for the carried direction: inside
    aside[11, 1] += 1.9  # lateral: three region sizes out
    assert frame_rfs(ahead, xy, scores, speed_mps=4.0) == (pytest.approx(7.0), True)
    score, inside = frame_rfs(aside, xy, scores, speed_mps=4.0)
    expected = (7.0 * 0.1 ** (1.9 / half_lat - 1) + 7.0) / 2  # 5 s on the rating
    assert not inside and score == pytest.approx(max(expected, 4.0))


def test_rated_trajectories_are_made_three_of_twenty_points():
    long = np.stack([np.arange(1, 26) * 1.0, np.zeros(25)], axis=1)
    short = straight(2.0)[:11]
    xy, scores, points = normalize_rated([long, short], [6.0, 2.0])
    assert xy.shape == (3, 20, 2) and points.tolist() == [25, 11, 0]
    assert scores.tolist() == [6.0, 2.0, 2.0]
    assert np.array_equal(xy[0, :, 0], np.arange(1, 21))
    assert np.all(xy[1, 11:] == short[-1]) and np.array_equal(xy[2], xy[1])


def test_plans_become_twenty_waypoints_at_4hz():
    plan = np.stack([2.0 * 0.5 * np.arange(1, 9), np.zeros(8), np.zeros(8)], axis=1)  # 4 s
    wp = plan_waypoints(plan, 0.5)
    assert np.allclose(wp[:, 0], 2.0 * T) and np.allclose(wp[:, 1], 0)
    assert plan_waypoints(plan[:5], 0.5) is None  # 2.5 s: does not reach 3 s


def test_cluster_names_are_matched_case_and_typo_tolerantly():
    assert cluster_key("Interections") == "intersection"
    assert cluster_key("Cut_ins") == "cut_in"
    assert cluster_key("Foreign Object Debris") == "foreign_object_debris"
    assert cluster_key("Others") == "others" and cluster_key("Spotlight") == "spotlight"
    assert cluster_key("nonsense") is None and cluster_key(None) is None


def _row(rid, rated, scores, cluster, entries=3, speed=11.0):
    xy, sc, pts = (None, None, None) if rated is None else rated_set(*rated, scores=scores)
    return {
        "record_id": rid,
        "split": "val",
        "speed_mps": speed,
        "future_xyyaw": np.zeros((8, 3)),
        "rated_xy": xy,
        "rated_scores": sc,
        "rated_points": pts,
        "rated_entries": entries,
        "source_speed_mps": speed,
        "source_future_xy": straight(speed),
        "scenario_cluster": cluster,
    }


def test_score_rfs_means_over_frames_and_clusters_and_counts_exclusions():
    rows = [
        _row("a", [straight(11.0)], [10.0], "Construction"),
        _row("b", [straight(11.0)], [6.0], "Construction"),
        _row("c", [straight(11.0)], [8.0], "Interections"),
        _row("d", None, None, "Others"),  # placeholders only
    ]
    still = {r["record_id"]: np.zeros((20, 2)) for r in rows}
    out = score_rfs(rows, {"still": still}, 0.5)
    expert = out["expert (logged future)"]
    assert expert["frames"] == 3 and expert["rfs"] == pytest.approx(8.0)
    assert expert["rfs_by_cluster"] == {"construction": 8.0, "intersection": 8.0}
    assert expert["rfs_cluster_mean"] == pytest.approx(8.0)
    assert expert["ade_3s_m"] == 0.0 and expert["ade_5s_m"] == 0.0
    s = out["still"]
    assert s["rfs"] == 4.0 and s["inside_trust_region_share"] == 0.0
    # ADE against the top-rated trajectory: mean distance of 11 m/s * t over the steps
    assert s["ade_3s_m"] == pytest.approx(11.0 * T[:12].mean())
    assert s["ade_5s_m"] == pytest.approx(11.0 * T.mean())
    assert s["excluded"]["placeholder_only_frames"] == 1
    partial = score_rfs(rows, {"one": {"a": np.zeros((20, 2))}}, 0.5, references=False)
    assert partial["one"]["frames"] == 1
    assert partial["one"]["excluded"]["rated_frames_without_a_plan"] == 2
    assert math.isclose(partial["one"]["rfs"], 4.0)


def test_the_tutorial_ade_is_against_the_logged_future_not_the_top_rated():
    # The top-rated trajectory turns away from the logged future (straight at 11 m/s);
    # a plan on the logged future has tutorial ADE 0 and a leaderboard ADE that is not.
    turning = straight(11.0).copy()
    turning[:, 1] = 0.1 * T**2
    rows = [_row("a", [turning, straight(11.0)], [10.0, 5.0], "Construction")]
    out = score_rfs(rows, {"logged": {"a": straight(11.0)}}, 0.5, references=False)["logged"]
    assert out["tutorial_ade_m"] == 0.0
    assert out["ade_5s_m"] == pytest.approx(float((0.1 * T**2).mean()))
    no_log = [{**rows[0], "source_future_xy": None}]
    out = score_rfs(no_log, {"logged": {"a": straight(11.0)}}, 0.5, references=False)["logged"]
    assert out["tutorial_ade_m"] is None and out["ade_5s_m"] > 0
