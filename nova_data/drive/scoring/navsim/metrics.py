"""NAVSIM's sub-scores of one simulated plan in a :class:`NavsimScene`
(shared/reference/navsim-epdms.md sections 3-4; NAVSIM's pdm_scorer and
pdm_comfort_metrics, themselves from nuPlan).

States are :func:`nova_data.drive.scoring.navsim.tracking.simulate`'s, (41, STATE_SIZE)
at 0.1 s in the record's ego frame. The ego box is the record's (``ego_dimensions_m``:
length, width, rear overhang), placed on the rear-axle pose; its polygon is its four
corners, its centre ``length / 2 - overhang`` ahead of the rear axle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.signal import savgol_filter

from nova_data.drive.scoring.navsim.scene import LANE_HALF_WIDTH_M, NavsimScene
from nova_data.drive.scoring.navsim.tracking import (
    ACCEL,
    SPEED,
    STEPS,
    YAW,
    YAW_ACCEL,
    YAW_RATE,
)
from nova_data.geometry.boxes import box_corners, corners_overlap

__all__ = [
    "EgoAreas",
    "comfortable",
    "ego_areas",
    "ego_corners",
    "extended_comfort",
    "score_states",
]

STOPPED_MPS = 5e-2  # nuPlan: an ego or a track at or below this is stopped
TTC_STOPPED_MPS = 5e-3  # NAVSIM's stopped_speed_threshold for TTC
TTC_STEPS = (0, 3, 6, 9)  # the 1 s projection horizon at 0.3 s
DDC_WINDOW = 10  # steps before the current one: 1.0 s
DDC_OK_M, DDC_HALF_M = 2.0, 6.0
LK_LIMIT_M, LK_STEPS = 0.5, math.ceil(2.0 / 0.1)
# nuPlan's comfort bounds (strict) and NAVSIM's extended-comfort RMS thresholds.
LON_ACCEL = (-4.05, 2.40)
MAX_LAT_ACCEL, MAX_JERK, MAX_LON_JERK = 4.89, 8.37, 4.13
MAX_YAW_ACCEL, MAX_YAW_RATE = 1.93, 0.95
EC_THRESHOLDS = {"acceleration": 0.7, "jerk": 0.5, "yaw_rate": 0.1, "yaw_accel": 0.1}


def _boxes(states: NDArray, ego: tuple[float, float, float]) -> NDArray[np.float64]:
    """(T, 5) ego boxes (centre x, y, yaw, length, width) of (T, STATE) rear-axle states."""
    length, width, overhang = ego
    ahead = length / 2 - overhang
    yaw = states[:, YAW]
    cx = states[:, 0] + ahead * np.cos(yaw)
    cy = states[:, 1] + ahead * np.sin(yaw)
    return np.stack([cx, cy, yaw, np.full_like(yaw, length), np.full_like(yaw, width)], axis=1)


def ego_corners(states: NDArray, ego: tuple[float, float, float]) -> NDArray[np.float64]:
    """(T, 4, 2) corners front-left, rear-left, rear-right, front-right."""
    return box_corners(_boxes(states, ego))


@dataclass
class EgoAreas:
    """Per step (T,): corners touch more than one lane and no lane holds all four;
    a corner off the drivable area; the centre in no on-route lane; the centre / the
    rear axle in a junction lane."""

    multiple_lanes: NDArray[np.bool_]
    non_drivable: NDArray[np.bool_]
    oncoming: NDArray[np.bool_]
    centre_in_junction: NDArray[np.bool_]
    rear_in_junction: NDArray[np.bool_]


def _lane_hits(near: NDArray[np.bool_], scene: NavsimScene) -> NDArray[np.bool_]:
    """(U, K) of (K, L) point-near-lane flags: one row a lane id (a lane the window's
    records each clip is one lane)."""
    ids, which = np.unique(scene.lane_ids, return_inverse=True)
    out = np.zeros((len(ids), len(near)), bool)
    np.logical_or.at(out, which, near.T)
    return out


def ego_areas(states: NDArray, scene: NavsimScene, corners: NDArray | None = None) -> EgoAreas:
    """The per-step area flags of a simulated plan (the module doc, and the scene's);
    ``corners``: its (T, 4, 2) box corners where the caller has them. multiple_lanes as
    NAVSIM's: more than one lane holds a corner, and none holds all four."""
    if corners is None:
        corners = ego_corners(states, scene.ego)
    centre = _boxes(states, scene.ego)[:, :2]
    t = len(states)
    points = np.concatenate([corners.reshape(-1, 2), centre, states[:, :2]])
    near = scene.lane_distance(points, LANE_HALF_WIDTH_M) < np.inf  # (6T, L)
    per_lane = _lane_hits(near[: 4 * t], scene).reshape(-1, t, 4)  # (U, T, 4)
    centre_near, rear_near = near[4 * t : 5 * t], near[5 * t :]
    lanes_touched = per_lane.any(axis=2).sum(axis=0)  # (T,)
    holds_all = per_lane.all(axis=2).any(axis=0)
    return EgoAreas(
        multiple_lanes=(lanes_touched > 1) & ~holds_all,
        non_drivable=~scene.drivable(corners.reshape(-1, 2)).reshape(t, 4).all(axis=1),
        oncoming=~centre_near[:, scene.lane_on_route].any(axis=1),
        centre_in_junction=centre_near[:, scene.lane_junction].any(axis=1),
        rear_in_junction=rear_near[:, scene.lane_junction].any(axis=1),
    )


def _angle_to(states: NDArray, points: NDArray) -> NDArray[np.float64]:
    """Angle (rad) between the ego heading and the vector rear axle -> point, per row."""
    d = points - states[..., :2]
    norm = np.maximum(np.linalg.norm(d, axis=-1), 1e-12)
    dot = (np.cos(states[..., YAW]) * d[..., 0] + np.sin(states[..., YAW]) * d[..., 1]) / norm
    return np.arccos(np.clip(dot, -1.0, 1.0))


def _agent_corners(scene: NavsimScene) -> NDArray[np.float64]:
    """(N, 41, 4, 2) the agents' box corners (computed once per scene)."""
    if "agent_corners" not in scene.cache:
        scene.cache["agent_corners"] = box_corners(scene.agents)
    return scene.cache["agent_corners"]


def _initially_hit(scene: NavsimScene) -> set[int]:
    """Agents whose box meets the ego's at t = 0 (left out for the horizon, as NAVSIM's
    log replay does); a fresh set each call (the callers add to it)."""
    if "initially_hit" not in scene.cache:
        origin = np.zeros((1, len(scene.initial)))
        ego = ego_corners(origin, scene.ego)[0]
        at0 = corners_overlap(ego[None], _agent_corners(scene)[:, 0]) & scene.present[:, 0]
        scene.cache["initially_hit"] = frozenset(np.flatnonzero(at0).tolist())
    return set(scene.cache["initially_hit"])


def _collisions(states: NDArray, ego: NDArray, scene: NavsimScene, areas: EgoAreas) -> float:
    """NC: 0 for an at-fault collision with a vehicle or a person, 0.5 with anything else,
    1 without (nuPlan's collision types; a not-at-fault contact ignores that track).
    ``ego``: (T, 4, 2) the states' box corners."""
    agents = _agent_corners(scene)  # (N, T, 4, 2)
    touching = corners_overlap(ego[None], agents) & scene.present  # (N, T)
    ignored = _initially_hit(scene)
    score = 1.0
    for k in np.flatnonzero(touching.any(axis=0)):
        for n in np.flatnonzero(touching[:, k]):
            if n in ignored:
                continue
            if states[k, SPEED] <= STOPPED_MPS:
                kind = "stopped_ego"
            elif not scene.is_agent[n] or scene.agent_speed[n, k] <= STOPPED_MPS:
                kind = "stopped_track"
            elif _angle_to(states[k], scene.agents[n, k, :2]) > math.radians(150):
                kind = "active_rear"
            else:
                front = shapely.LineString([ego[k, 0], ego[k, 3]])
                poly = shapely.Polygon(agents[n, k])
                kind = "active_front" if front.intersects(poly) else "active_lateral"
            at_fault = kind in ("active_front", "stopped_track") or (
                kind == "active_lateral" and (areas.multiple_lanes[k] or areas.non_drivable[k])
            )
            if at_fault:
                score = min(score, 0.0 if scene.is_agent[n] else 0.5)
            else:
                ignored.add(int(n))
    return score


def _ttc(states: NDArray, ego: NDArray, scene: NavsimScene, areas: EgoAreas) -> float:
    """TTC: 0 when the ego box pushed ahead at its speed for 0, 0.3, 0.6, 0.9 s meets an
    agent ahead (or not behind, while the ego is across lanes, off the road or its rear
    axle in a junction) at that later step."""
    velocity = states[:, SPEED, None] * np.stack(
        [np.cos(states[:, YAW]), np.sin(states[:, YAW])], 1
    )
    agents = _agent_corners(scene)  # (N, T, 4, 2)
    ignored = _initially_hit(scene)
    steps = np.arange(STEPS - max(TTC_STEPS) + 1)  # (K,)
    shift = np.asarray(TTC_STEPS)  # (D,)
    moved = ego[steps, None] + velocity[steps, None, None] * (0.1 * shift)[None, :, None, None]
    later = steps[:, None] + shift[None]  # (K, D)
    # Every projected box against every agent at its later step at once: (N, K, D).
    hits = corners_overlap(moved[None], agents[:, later]) & scene.present[:, later]
    for k in steps:
        if states[k, SPEED] < TTC_STOPPED_MPS or not hits[:, k].any():
            continue
        for j, dk in enumerate(TTC_STEPS):
            later = k + dk
            for n in np.flatnonzero(hits[:, k, j]):
                if n in ignored:
                    continue
                angle = _angle_to(states[k], scene.agents[n, later, :2])
                risky = (
                    areas.multiple_lanes[k] or areas.non_drivable[k] or areas.rear_in_junction[k]
                )
                if angle < math.radians(30) or (risky and angle <= math.radians(150)):
                    return 0.0
                ignored.add(int(n))
    return 1.0


def _direction(states: NDArray, scene: NavsimScene, areas: EgoAreas) -> float:
    """DDC: the most the centre moves in 1 s against traffic (outside the route's lanes,
    not in a junction): under 2 m 1, under 6 m 0.5, else 0."""
    centre = _boxes(states, scene.ego)[:, :2]
    step = np.zeros(len(states))
    step[1:] = np.linalg.norm(np.diff(centre, axis=0), axis=1)
    step[~areas.oncoming | areas.centre_in_junction] = 0.0
    window = np.array([step[max(0, k - DDC_WINDOW) : k + 1].sum() for k in range(len(step))])
    worst = window.max()
    return 1.0 if worst < DDC_OK_M else 0.5 if worst < DDC_HALF_M else 0.0


def _lane_keeping(states: NDArray, scene: NavsimScene, areas: EgoAreas) -> float:
    """LK: 0 once the centre stays more than 0.5 m from the route's lane centrelines for
    2 s (steps in a junction neither count nor reset)."""
    centre = _boxes(states, scene.ego)[:, :2]
    route = scene.lane_on_route & ~scene.lane_junction
    if not route.any():
        return 1.0
    dist = scene.lane_distance(centre, LK_LIMIT_M)[:, route].min(axis=1)
    run = 0
    for k in range(len(states)):
        if areas.centre_in_junction[k]:
            continue
        run = run + 1 if dist[k] > LK_LIMIT_M else 0
        if run >= LK_STEPS:
            return 0.0
    return 1.0


def _traffic_light(ego: NDArray, scene: NavsimScene) -> float | None:
    """TLC: 0 when the ego polygon ((T, 4, 2) corners) meets the red stop line at a red
    step; None where the source records no light (not available)."""
    if scene.red is None:
        return None
    if scene.stop_line is None or not scene.red.any():
        return 1.0
    boxes = shapely.polygons(ego[scene.red])
    return 0.0 if shapely.intersects(boxes, scene.stop_line).any() else 1.0


def progress_m(states: NDArray, scene: NavsimScene) -> float:
    """Raw progress (m, >= 0): the centre's projections at 0 and 4 s onto the logged path
    (the route's centreline here: the logged rear-axle path moved to the box centre and
    extended 100 m straight on)."""
    length, _, overhang = scene.ego
    ahead = length / 2 - overhang
    path = np.vstack([[0.0, 0.0, 0.0], scene.human])
    xy = path[:, :2] + ahead * np.stack([np.cos(path[:, 2]), np.sin(path[:, 2])], 1)
    end = xy[-1] + 100.0 * np.array([math.cos(path[-1, 2]), math.sin(path[-1, 2])])
    start = xy[0] - 10.0 * np.array([1.0, 0.0])
    line = shapely.LineString(np.vstack([start, xy, end]))
    centre = _boxes(states[[0, -1]], scene.ego)[:, :2]
    s0, s1 = (line.project(shapely.Point(p)) for p in centre)
    return max(s1 - s0, 0.0)


@lru_cache(maxsize=64)
def _savgol_matrix(n: int, window: int, order: int, deriv: int, dt: float) -> NDArray:
    """(n, n) the linear map scipy's ``savgol_filter`` (mode "interp", NAVSIM's call)
    applies to a series of n samples: the filter of each unit impulse, one column each."""
    window = min(window, n)
    eye = np.eye(n)
    return savgol_filter(eye, window_length=window, polyorder=order, deriv=deriv, delta=dt, axis=0)


def _savgol(y: NDArray, window: int, order: int, deriv: int = 0, dt: float = 0.1) -> NDArray:
    """scipy's ``savgol_filter(y, window, order, deriv, delta=dt)`` of a (T,) series, as
    one matrix product (the filter is linear; equal to the call within 1e-12)."""
    return _savgol_matrix(len(y), window, order, deriv, dt) @ y


def _features(states: NDArray, ego: tuple[float, float, float]) -> dict[str, NDArray]:
    """The comfort signals of (T, STATE) states as nuPlan computes them (Savitzky-Golay
    filters; accelerations at the box centre by nuPlan's rigid-body shift)."""
    length, _, overhang = ego
    d = length / 2 - overhang
    lon = states[:, ACCEL] + d * states[:, YAW_RATE] ** 2 + d * states[:, YAW_ACCEL]
    lat = np.zeros(len(states))  # the bicycle's lateral acceleration, shifted: nuPlan's 0 + 0
    mag = np.abs(states[:, ACCEL])
    lon_f = np.round(_savgol(lon, 8, 2), 8)
    mag_f = np.round(_savgol(mag, 8, 2), 8)
    heading = np.unwrap(states[:, YAW])
    return {
        "lon_accel": lon_f,
        "lat_accel": np.round(_savgol(lat, 8, 2), 8),
        "acceleration": mag_f,
        "jerk": np.round(_savgol(mag_f, 15, 2, deriv=1), 8),
        "lon_jerk": np.round(_savgol(lon_f, 15, 2, deriv=1), 8),
        "yaw_rate": np.round(_savgol(heading, 5, 2, deriv=1), 8),
        "yaw_accel_comfort": np.round(_savgol(heading, 5, 3, deriv=2), 8),
        "yaw_accel": np.round(_savgol(heading, 5, 2, deriv=2), 8),
    }


def comfortable(states: NDArray, ego: tuple[float, float, float]) -> bool:
    """nuPlan's six comfort bounds over every step (strict inequalities)."""
    f = _features(states, ego)
    return bool(
        np.all((f["lon_accel"] > LON_ACCEL[0]) & (f["lon_accel"] < LON_ACCEL[1]))
        and np.all(np.abs(f["lat_accel"]) < MAX_LAT_ACCEL)
        and np.all(np.abs(f["jerk"]) < MAX_JERK)
        and np.all(np.abs(f["lon_jerk"]) < MAX_LON_JERK)
        and np.all(np.abs(f["yaw_accel_comfort"]) < MAX_YAW_ACCEL)
        and np.all(np.abs(f["yaw_rate"]) < MAX_YAW_RATE)
    )


def extended_comfort(current: NDArray, previous: NDArray, ego: tuple[float, float, float]) -> bool:
    """EC: the simulated states of two plans 0.5 s apart, overlapped (current[:-5] against
    previous[5:]): the RMS difference of acceleration, jerk, yaw rate and yaw
    acceleration each within NAVSIM's threshold."""
    a, b = _features(current[:-5], ego), _features(previous[5:], ego)
    return all(
        float(np.sqrt(np.mean((a[k] - b[k]) ** 2))) <= limit for k, limit in EC_THRESHOLDS.items()
    )


def score_states(
    states: NDArray, scene: NavsimScene, *, with_past: bool = True
) -> dict[str, float | None]:
    """Every sub-score but EP's normalisation and EC: NC, DAC, DDC, TLC (None where not
    available), raw progress (m), TTC, LK, HC (with the logged past unless
    ``with_past`` is False: the human's own score, as NAVSIM's filter scores it), C."""
    ego = ego_corners(states, scene.ego)  # (T, 4, 2)
    areas = ego_areas(states, scene, ego)
    # Without a logged past HC is 1, as NAVSIM scores it.
    history_ok = (
        not with_past
        or scene.past is None
        or comfortable(np.vstack([scene.past, states]), scene.ego)
    )
    return {
        "no_at_fault_collisions": _collisions(states, ego, scene, areas),
        "drivable_area_compliance": 0.0 if areas.non_drivable.any() else 1.0,
        "driving_direction_compliance": _direction(states, scene, areas),
        "traffic_light_compliance": _traffic_light(ego, scene),
        "progress_m": progress_m(states, scene),
        "time_to_collision_within_bound": _ttc(states, ego, scene, areas),
        "lane_keeping": _lane_keeping(states, scene, areas),
        "history_comfort": 1.0 if history_ok else 0.0,
        "comfort": 1.0 if comfortable(states, scene.ego) else 0.0,
    }
