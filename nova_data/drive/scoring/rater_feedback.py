"""WOD-E2E's open-loop metrics on shards: Rater Feedback Score and ADE, as the challenge
reports them (shared/reference/wod-e2e-format.md section 8).

* RFS per rated frame: :func:`nova_data.features.rater_feedback.frame_rfs` (the
  published definition); a method's RFS is the mean over its rated frames, per scenario
  cluster, and the mean over the clusters present (the leaderboard's ``average_score``).
* ADE at 3 s and 5 s (``ade_3s_m``, ``ade_5s_m``): mean L2 (m) over the first 12 / 20
  waypoints against the highest-scored rated trajectory (made 20 points as RFS makes
  it): the leaderboard's ``ade_at_three_sec`` / ``ade_at_five_sec``, as
  end_to_end_driving_metrics.proto defines them.
* ``tutorial_ade_m``: mean L2 over the 20 waypoints against the logged future (the
  record's ``source_future_xy``): the self-check ADE of Waymo's end-to-end tutorial
  (``average_distance_per_step`` against ``future_states``), not the leaderboard's.
* A plan (record id -> (T, 3) x, y, yaw at the record's future steps) becomes 20
  waypoints at 4 Hz by linear interpolation from the origin; steps past its last point
  continue at its last step's velocity (the reference model plans 4 s). A plan shorter
  than 3 s is not scored (counted).
* Frames whose preference entries are all placeholders (score -1), and rated frames
  without a plan, are excluded and counted.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.features.rater_feedback import CHECKPOINT_STEPS, RATED_STEPS, frame_rfs

__all__ = [
    "METRIC_CLUSTERS",
    "RFS_COLUMNS",
    "cluster_key",
    "plan_waypoints",
    "rfs_reference_plans",
    "score_rfs",
]

RFS_COLUMNS = (
    "record_id",
    "split",
    "speed_mps",
    "future_xyyaw",
    "rated_xy",
    "rated_scores",
    "rated_points",
    "rated_entries",
    "source_speed_mps",
    "source_future_xy",
    "scenario_cluster",
)
# The 11 clusters of E2EDMetrics (metrics.proto fields 2-12).
METRIC_CLUSTERS = (
    "construction",
    "intersection",
    "pedestrian",
    "cyclist",
    "multi_lane_maneuver",
    "single_lane_maneuver",
    "cut_in",
    "foreign_object_debris",
    "special_vehicle",
    "spotlight",
    "others",
)
# Stems that name each cluster however the side file spells it ("Interections", "Cut_ins").
_STEMS = (
    ("inter", "intersection"),
    ("construct", "construction"),
    ("pedes", "pedestrian"),
    ("cycl", "cyclist"),
    ("multi", "multi_lane_maneuver"),
    ("single", "single_lane_maneuver"),
    ("cut", "cut_in"),
    ("foreign", "foreign_object_debris"),
    ("debris", "foreign_object_debris"),
    ("fod", "foreign_object_debris"),
    ("special", "special_vehicle"),
    ("spot", "spotlight"),
    ("other", "others"),
)
WAYPOINT_DT_S = 0.25


def cluster_key(name: str | None) -> str | None:
    """The metric cluster a side file's scenario name means (case and typo tolerant), or
    None for a name no cluster matches."""
    if not name:
        return None
    low = re.sub(r"[^a-z]", "", name.lower())
    for stem, key in _STEMS:
        if low.startswith(stem):
            return key
    return None


def plan_waypoints(plan: NDArray, step_s: float) -> NDArray[np.float64] | None:
    """(20, 2) waypoints at 0.25..5 s of a (T, 2+) plan at ``step_s`` spacing, or None
    when the plan does not reach 3 s."""
    plan = np.asarray(plan, np.float64)
    if len(plan) == 0 or len(plan) * step_s < 3.0 - 1e-9:
        return None
    t = step_s * np.arange(len(plan) + 1)
    xy = np.vstack([np.zeros((1, 2)), plan[:, :2]])
    want = WAYPOINT_DT_S * np.arange(1, RATED_STEPS + 1)
    out = np.stack([np.interp(want, t, xy[:, 0]), np.interp(want, t, xy[:, 1])], axis=1)
    beyond = want > t[-1]
    if beyond.any():
        velocity = (xy[-1] - xy[-2]) / step_s
        out[beyond] = xy[-1] + (want[beyond] - t[-1])[:, None] * velocity
    return out


def rfs_reference_plans(rows: Sequence[Mapping[str, Any]], step_s: float) -> dict[str, dict]:
    """The reference rows: the logged future (the source's own 4 Hz future where the
    record has it) and constant velocity straight ahead, as plans at 4 Hz."""
    expert, cv = {}, {}
    t = WAYPOINT_DT_S * np.arange(1, RATED_STEPS + 1)
    for r in rows:
        if r.get("source_future_xy") is not None:
            expert[r["record_id"]] = np.asarray(r["source_future_xy"], np.float64)
        else:
            expert[r["record_id"]] = plan_waypoints(np.asarray(r["future_xyyaw"]), step_s)
        v = r.get("source_speed_mps")
        v = float(r["speed_mps"] if v is None else v)
        cv[r["record_id"]] = np.stack([v * t, 0 * t], 1)
    return {"expert (logged future)": expert, "constant velocity": cv}


def _frame(r: Mapping[str, Any], waypoints: NDArray, logged: NDArray | None) -> dict[str, float]:
    """One rated frame's RFS, whether inside a trust region, the leaderboard's ADE at 3 s
    and 5 s, and the tutorial's ADE against ``logged`` (None without a logged future)."""
    rated, scores = np.asarray(r["rated_xy"], np.float64), np.asarray(r["rated_scores"])
    speed = r.get("source_speed_mps")
    speed = float(r["speed_mps"] if speed is None else speed)
    score, inside = frame_rfs(waypoints, rated, scores, speed)
    best = rated[int(np.argmax(scores))]
    err = np.linalg.norm(waypoints - best, axis=-1)
    n3 = CHECKPOINT_STEPS[0] + 1
    out = {
        "rfs": score,
        "inside": float(inside),
        "ade_3s": float(err[:n3].mean()),
        "ade_5s": float(err.mean()),
    }
    if logged is not None:
        out["tutorial_ade"] = float(np.linalg.norm(waypoints - logged, axis=-1).mean())
    return out


def _logged_future(r: Mapping[str, Any]) -> NDArray[np.float64] | None:
    """The frame's logged 20-waypoint future (the source's own), or None."""
    future = r.get("source_future_xy")
    if future is None:
        return None
    future = np.asarray(future, np.float64).reshape(-1, 2)
    return future if future.shape == (RATED_STEPS, 2) else None


def _mean(values: list[dict], key: str) -> float | None:
    values = [v[key] for v in values if key in v]
    return float(np.mean(values)) if values else None


def score_rfs(
    rows: Sequence[Mapping[str, Any]],
    plans: Mapping[str, Mapping[str, NDArray]],
    step_s: float,
    *,
    references: bool = True,
) -> dict[str, dict[str, Any]]:
    """RFS and ADE of each method's plans (record id -> (T, 3) at ``step_s``, or already
    (20, 2) at 4 Hz for the reference rows) over the rated records among ``rows``."""
    rated = [r for r in rows if r.get("rated_xy") is not None]
    placeholders = sum(
        1 for r in rows if r.get("rated_xy") is None and (r.get("rated_entries") or 0) > 0
    )
    every = dict(rfs_reference_plans(rated, step_s)) if references else {}
    every.update(plans)
    out = {}
    for name, method in every.items():
        frames, by_cluster, by_split = [], defaultdict(list), defaultdict(list)
        unplanned = too_short = 0
        for r in rated:
            plan = method.get(r["record_id"])
            if plan is None:
                unplanned += 1
                continue
            plan = np.asarray(plan, np.float64)
            waypoints = plan if plan.shape == (RATED_STEPS, 2) else plan_waypoints(plan, step_s)
            if waypoints is None:
                too_short += 1
                continue
            m = _frame(r, waypoints, _logged_future(r))
            frames.append(m)
            by_cluster[cluster_key(r.get("scenario_cluster")) or "unclustered"].append(m)
            by_split[r["split"]].append(m)
        clusters = {k: _mean(v, "rfs") for k, v in sorted(by_cluster.items())}
        named = [v for k, v in clusters.items() if k != "unclustered"]
        out[name] = {
            "frames": len(frames),
            "rfs": _mean(frames, "rfs"),
            "rfs_cluster_mean": float(np.mean(named)) if named else None,
            "inside_trust_region_share": _mean(frames, "inside"),
            "ade_3s_m": _mean(frames, "ade_3s"),
            "ade_5s_m": _mean(frames, "ade_5s"),
            "tutorial_ade_m": _mean(frames, "tutorial_ade"),
            "rfs_by_cluster": clusters,
            "rfs_by_split": {s: _mean(v, "rfs") for s, v in sorted(by_split.items())},
            "excluded": {
                "placeholder_only_frames": placeholders,
                "rated_frames_without_a_plan": unplanned,
                "plans_shorter_than_3s": too_short,
            },
            # Rated trajectories under 20 points, padded with their last point as RFS does
            # (how the challenge's ADE treats them is not published).
            "short_rated_trajectories": int(
                sum(1 for r in rated for p in r["rated_points"] if 0 < p < RATED_STEPS)
            ),
        }
    return out
