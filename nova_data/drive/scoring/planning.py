"""Open-loop planning metrics as the nuScenes planning literature reports them: trajectory
L2 (m) and box collision rate (%) at 1, 2 and 3 s, in its two conventions side by side.

* ``stp3`` (ST-P3, VAD and the works that compare with them): the value at t is the mean
  over the future steps up to t (at 2 Hz, 1 s averages the 0.5 s and 1 s steps). A record
  counts at t when every step up to t can be scored.
* ``uniad`` (UniAD's own tables): the value at the step at t alone. A record counts at t
  when that step can be scored.

A planned trajectory is (T, 3) x, y (m), yaw (rad) in the record's ego frame at the
record's future steps (``future_xyyaw``'s times). L2 is against ``future_xyyaw`` at the
steps ``future_valid`` marks. Collision at a step: the ego box (``ego_dimensions_m``:
length, width, rear overhang; the box's centre is ``length / 2 - overhang`` ahead of the
rear axle, which the trajectory follows) placed on the planned pose overlaps an agent box
as the episode's record at that time holds it (every agent of that record, moved into the
current record's ego frame through the two ego poses). The later record is the one within
a quarter step of the step's time; a step with none (past the episode's end, or a gap) is
excluded from collision and counted, and so is each agent of the current record that the
later record no longer holds (matched by track id). Unlike ST-P3 and UniAD, which rasterise
the boxes to a 0.5 m BEV grid, boxes are tested exactly.

Steps where the logged future itself collides: ST-P3's ``evaluate_coll`` (which UniAD and
VAD inherit) counts a plan's collision at such a step as none, the record still counted
("obviously the expert did not crash"). ``exclude_logged_collisions`` (the default) does
the same; without it every collision counts, and the expert row shows the floor. Either
way the result says how many steps the logged future collides at
(``excluded.steps_where_the_logged_future_collides``) and which convention it used.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.geometry import bicycle_rollout
from nova_data.geometry.boxes import box_corners, corners_overlap

__all__ = [
    "CONVENTIONS",
    "HORIZONS_S",
    "PLANNING_COLUMNS",
    "PlanningRecord",
    "boxes_overlap",
    "held_action_plan",
    "logged_collisions",
    "planning_records",
    "pose_xyyaw",
    "reference_plans",
    "score_plans",
    "waypoint_plan",
]

HORIZONS_S = (1.0, 2.0, 3.0)
CONVENTIONS = {
    "stp3": "ST-P3 / VAD: mean over the future steps up to t",
    "uniad": "UniAD: at the step at t",
}
# What planning_records reads from the shards.
PLANNING_COLUMNS = (
    "record_id",
    "split",
    "episode_id",
    "timestamp_us",
    "ego_pose",
    "ego_dimensions_m",
    "agents",
    "future_xyyaw",
    "future_valid",
    "speed_mps",
    "steer_rad",
    "dataset",
    "agents_available",
)
# The ego box of shards written before contract v3 (no ego_dimensions_m), by dataset.
_OLDER_EGO_DIMENSIONS_M = {
    "nuscenes": (4.084, 1.730, 0.657),
    "waymo": (4.682, 2.011, 0.846),
    "synthetic": (4.5, 1.9, 0.9),
}


@dataclass(frozen=True)
class PlanningRecord:
    """What scoring a plan needs of one record: ``pose`` (x m, y m, yaw rad) world; ``ego``
    (length, width, rear overhang) m; ``track_ids`` (N,) and ``boxes`` (N, 5) x, y, yaw,
    length, width in the record's ego frame; ``future`` (T, 3); ``valid`` (T,) bool."""

    record_id: str
    split: str
    episode_id: str
    timestamp_us: int
    pose: tuple[float, float, float]
    ego: tuple[float, float, float]
    track_ids: tuple[str, ...]
    boxes: NDArray[np.float64]
    future: NDArray[np.float64]
    valid: NDArray[np.bool_]
    speed_mps: float
    steer_rad: float
    agents_labelled: bool = True


def pose_xyyaw(pose7: Sequence[float]) -> tuple[float, float, float]:
    """(x m, y m, yaw rad) of a record's (7,) pose x, y, z, qw, qx, qy, qz."""
    x, y, _, w, qx, qy, qz = (float(v) for v in pose7)
    return x, y, math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


def planning_records(rows: Sequence[Mapping[str, Any]]) -> list[PlanningRecord]:
    """PlanningRecords of decoded records holding PLANNING_COLUMNS (``ego_dimensions_m``
    may be missing in shards older than contract v3: the dataset's vehicle is used)."""
    out = []
    for r in rows:
        agents = r["agents"]
        boxes = np.array(
            [[a["x_m"], a["y_m"], a["yaw_rad"], a["length_m"], a["width_m"]] for a in agents],
            np.float64,
        ).reshape(-1, 5)
        ego = r.get("ego_dimensions_m")
        ego = _OLDER_EGO_DIMENSIONS_M[r["dataset"]] if ego is None else tuple(map(float, ego))
        out.append(
            PlanningRecord(
                record_id=r["record_id"],
                split=r["split"],
                episode_id=r["episode_id"],
                timestamp_us=int(r["timestamp_us"]),
                pose=pose_xyyaw(r["ego_pose"]),
                ego=ego,
                track_ids=tuple(a["track_id"] for a in agents),
                boxes=boxes,
                future=np.asarray(r["future_xyyaw"], np.float64).reshape(-1, 3),
                valid=np.asarray(r["future_valid"], bool),
                speed_mps=float(r["speed_mps"]),
                steer_rad=float(r["steer_rad"]),
                # Shards before contract v4 come from sources that label road users.
                agents_labelled=bool(r.get("agents_available", True)),
            )
        )
    return out


def boxes_overlap(box: NDArray[np.float64], others: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(N,) whether the (5,) box overlaps each of the (N, 5) boxes (x, y, yaw, length,
    width; separating-axis test; touching edges overlap)."""
    if len(others) == 0:
        return np.zeros(0, bool)
    return corners_overlap(box_corners(box)[None], box_corners(others))


def _to_frame(
    boxes: NDArray[np.float64], src: tuple[float, float, float], dst: tuple[float, float, float]
) -> NDArray[np.float64]:
    """(N, 5) boxes from the ego frame at world pose ``src`` to the one at ``dst``."""
    out = boxes.copy()
    c, s = math.cos(src[2]), math.sin(src[2])
    wx = src[0] + c * boxes[:, 0] - s * boxes[:, 1]
    wy = src[1] + s * boxes[:, 0] + c * boxes[:, 1]
    c, s = math.cos(dst[2]), math.sin(dst[2])
    dx, dy = wx - dst[0], wy - dst[1]
    out[:, 0], out[:, 1] = c * dx + s * dy, -s * dx + c * dy
    out[:, 2] = boxes[:, 2] + src[2] - dst[2]
    return out


@dataclass
class _FutureWorld:
    """Per record: for each future step, the agent boxes in its ego frame, or None."""

    boxes: dict[str, list[NDArray[np.float64] | None]]
    steps_without_record: int
    agents_left: int


def _future_world(records: Sequence[PlanningRecord], step_s: float) -> _FutureWorld:
    by_episode: dict[str, list[PlanningRecord]] = defaultdict(list)
    for r in records:
        by_episode[r.episode_id].append(r)
    world: dict[str, list[NDArray[np.float64] | None]] = {}
    missing = left = 0
    tolerance_us = step_s * 1e6 / 4
    for recs in by_episode.values():
        recs = sorted(recs, key=lambda r: r.timestamp_us)
        times = np.array([r.timestamp_us for r in recs], np.int64)
        for r in recs:
            steps: list[NDArray[np.float64] | None] = []
            for k in range(1, len(r.future) + 1):
                want = r.timestamp_us + k * step_s * 1e6
                j = int(np.argmin(np.abs(times - want)))
                if abs(times[j] - want) > tolerance_us:
                    steps.append(None)
                    missing += 1
                    continue
                later = recs[j]
                left += len(set(r.track_ids) - set(later.track_ids))
                steps.append(_to_frame(later.boxes, later.pose, r.pose))
            world[r.record_id] = steps
    return _FutureWorld(world, missing, left)


def _step_rows(
    rec: PlanningRecord, plan: NDArray[np.float64], future: list[NDArray[np.float64] | None]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(T,) L2 (m) and (T,) collision (1.0 / 0.0) of one plan; NaN where not scored."""
    plan = np.asarray(plan, np.float64).reshape(-1, 3)
    steps = min(len(plan), len(rec.future))
    l2 = np.full(len(rec.future), np.nan)
    col = np.full(len(rec.future), np.nan)
    length, width, overhang = rec.ego
    ahead = length / 2 - overhang
    for k in range(steps):
        if rec.valid[k]:
            l2[k] = float(np.hypot(*(plan[k, :2] - rec.future[k, :2])))
        if future[k] is not None and rec.agents_labelled:
            x, y, yaw = plan[k]
            box = np.array(
                [x + ahead * math.cos(yaw), y + ahead * math.sin(yaw), yaw, length, width]
            )
            col[k] = float(boxes_overlap(box, future[k]).any())
    return l2, col


def _aggregate(l2: NDArray, col: NDArray, step_s: float) -> dict[str, Any]:
    """The two conventions' L2 (m) and collision rate (%) at each horizon, with the count
    of records each value is over, from (R, T) per-step arrays (NaN: not scored)."""
    out: dict[str, Any] = {}
    for name in CONVENTIONS:
        vals: dict[str, Any] = {}
        for h in HORIZONS_S:
            k = round(h / step_s)
            tag = f"{h:g}s"
            if k < 1 or k > l2.shape[1]:
                vals[f"l2_{tag}_m"] = vals[f"collision_{tag}_pct"] = None
                vals[f"records_{tag}"] = 0
                continue
            if name == "uniad":
                a, c = l2[:, k - 1], col[:, k - 1]
            else:
                a, c = l2[:, :k].mean(1), col[:, :k].mean(1)  # NaN when any step is not scored
            a, c = a[np.isfinite(a)], c[np.isfinite(c)]
            vals[f"l2_{tag}_m"] = float(a.mean()) if len(a) else None
            vals[f"collision_{tag}_pct"] = float(100 * c.mean()) if len(c) else None
            vals[f"records_{tag}"] = int(min(len(a), len(c)))
        l2s = [vals[f"l2_{h:g}s_m"] for h in HORIZONS_S]
        cols = [vals[f"collision_{h:g}s_pct"] for h in HORIZONS_S]
        vals["l2_avg_m"] = float(np.mean(l2s)) if None not in l2s else None
        vals["collision_avg_pct"] = float(np.mean(cols)) if None not in cols else None
        out[name] = vals
    return out


def held_action_plan(
    steer_rad: float, speed_mps: float, wheelbase_m: float, step_s: float, steps: int
) -> NDArray[np.float64]:
    """(steps, 3) plan of an action held from the ego origin (kinematic bicycle, 0.05 s
    integration steps): how a steer / speed prediction becomes a trajectory."""
    sub = max(round(step_s / 0.05), 1)
    states = bicycle_rollout(
        [0.0, 0.0, 0.0],
        steer_rad,
        speed_mps,
        wheelbase_m=wheelbase_m,
        dt_s=step_s / sub,
        steps=steps * sub,
    )
    return states[sub::sub]


def waypoint_plan(points: Sequence[tuple[float, float]]) -> NDArray[np.float64]:
    """(N, 3) plan of stated (x, y) waypoints at the record's future steps (a text answer's):
    the heading of each step is that of its displacement from the previous point (the
    origin before the first), the previous heading where the point does not move. Steps
    past the last waypoint are not scored."""
    xy = np.asarray(points, np.float64).reshape(-1, 2)
    yaw = np.zeros(len(xy))
    prev, heading = np.zeros(2), 0.0
    for k, point in enumerate(xy):
        d = point - prev
        if np.hypot(*d) > 1e-6:
            heading = math.atan2(d[1], d[0])
        yaw[k], prev = heading, point
    return np.column_stack([xy, yaw])


def reference_plans(
    records: Sequence[PlanningRecord], step_s: float
) -> dict[str, dict[str, NDArray[np.float64]]]:
    """The reference rows' plans: ``expert`` (the logged future, up to its first invalid
    step: the padding after it is not a place the expert went) and ``constant velocity``
    (straight ahead at the record's speed)."""
    expert = {r.record_id: _logged_plan(r) for r in records}
    cv = {}
    for r in records:
        t = step_s * np.arange(1, len(r.future) + 1)
        cv[r.record_id] = np.stack([r.speed_mps * t, 0 * t, 0 * t], 1)
    return {"expert (logged future)": expert, "constant velocity": cv}


def _logged_plan(rec: PlanningRecord) -> NDArray[np.float64]:
    """The logged future up to its first invalid step (zeros pad it past the log's end)."""
    invalid = np.flatnonzero(~rec.valid)
    return rec.future[: invalid[0]] if len(invalid) else rec.future


def logged_collisions(
    records: Sequence[PlanningRecord], step_s: float
) -> dict[str, NDArray[np.bool_]]:
    """Record id -> (T,) whether the logged future's ego box overlaps an agent at each step
    (False where the step is not scored)."""
    world = _future_world(records, step_s)
    return {
        r.record_id: _step_rows(r, _logged_plan(r), world.boxes[r.record_id])[1] == 1.0
        for r in records
    }


def score_plans(
    records: Sequence[PlanningRecord],
    plans: Mapping[str, NDArray[np.float64]],
    step_s: float,
    *,
    exclude_logged_collisions: bool = True,
    logged: Mapping[str, NDArray[np.bool_]] | None = None,
) -> dict[str, Any]:
    """Planning metrics of ``plans`` (record id -> (T, 3) trajectory) over ``records``
    (all of them supply the future agents; those without a plan are not scored), overall
    and per split, with the counts of what was excluded. ``step_s``: the future steps'
    spacing (the record config's ``motion.future_dt_s``); ``exclude_logged_collisions``:
    a collision at a step where the logged future collides counts as none (ST-P3 /
    UniAD, the module doc); ``logged``: :func:`logged_collisions` of ``records``, when the
    caller scores several methods (computed here otherwise)."""
    world = _future_world(records, step_s)
    if logged is None:
        logged = logged_collisions(records, step_s)
    rows = defaultdict(list)
    not_finite = 0
    for r in records:
        if r.record_id not in plans:
            continue
        plan = np.asarray(plans[r.record_id], np.float64)
        if not np.all(np.isfinite(plan)):  # counted, never scored as "not scored" steps
            not_finite += 1
            continue
        l2, col = _step_rows(r, plan, world.boxes[r.record_id])
        if exclude_logged_collisions:
            col[logged[r.record_id] & np.isfinite(col)] = 0.0
        rows[r.split].append((l2, col))

    def agg(group: list) -> dict[str, Any]:
        if not group:
            return {"records": 0}
        l2 = np.stack([g[0] for g in group])
        col = np.stack([g[1] for g in group])
        return {"records": len(group), **_aggregate(l2, col, step_s)}

    everything = [g for split in sorted(rows) for g in rows[split]]
    return {
        "all": agg(everything),
        "by_split": {split: agg(rows[split]) for split in sorted(rows)},
        "excluded": {
            "future_steps_without_a_record": world.steps_without_record,
            "agents_gone_from_a_later_record": world.agents_left,
            # A source that labels no road users (WOD-E2E) has no collision to score.
            "records_without_agent_labels": sum(1 for r in records if not r.agents_labelled),
            "plans_not_finite": not_finite,
            "steps_where_the_logged_future_collides": int(
                sum(int(logged[r.record_id].sum()) for r in records if r.record_id in plans)
            ),
        },
        "conventions": CONVENTIONS,
        "logged_collisions_excluded": exclude_logged_collisions,
    }
