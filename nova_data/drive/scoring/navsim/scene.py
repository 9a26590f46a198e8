"""What NAVSIM's metric cache holds, built from a scene's records: for one record, its
world over the next 4 s in its own ego frame (rear axle at the origin, x forward, y left).

- **Agents**: every agent of the records from t to t + 4 s (and the first after it), by
  track id, moved from each record's ego frame into this one and interpolated linearly to
  the 41 steps at 0.1 s in (x, y, unwrapped yaw, vx, vy), as NAVSIM's metric cache
  interpolates its 2 Hz detections; each keeps the box it had when first seen and exists
  only within the span it was seen in. An agent whose box meets the ego's at t = 0 is left
  out (NAVSIM's log replay does the same).
- **Drivable area**: the map rasters of the records from t to t + 4 s, one every
  ``MAP_STEP_S`` (drivable area, lanes and car parks: the areas NAVSIM's drivable map
  holds), each covering 50 x 50 m around its pose; a point no raster covers is not
  drivable (the map is unknown there).
- **Lanes**: the lane centrelines of the same records (the vector-map columns,
  ``--map-vectors``), with their junction flags; a point is in a lane within
  ``LANE_HALF_WIDTH_M`` of its centreline.
- **Route**: the lanes the logged future runs along (within half a lane, heading within
  45 degrees) and the same-direction lanes beside them (NAVSIM's route is the roadblocks
  the log drives through; a roadblock holds a road's lanes of one direction).
- **Red lights** (only where the source records the light ahead, the town): the first
  stop line ahead on the logged path (extended ``STOP_LOOKAHEAD_M`` straight on), red at
  each step the record of that time says the light ahead is red and the logged ego has
  not reached it.
- The logged future (the human's plan, up to 4 s), the ego's past poses (1.5 s back, at
  0.1 s) and the initial state (speed, acceleration from the past speeds, steering).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from nova_data.drive.scoring.navsim.tracking import (
    ACCEL,
    SPEED,
    STATE_SIZE,
    STEER,
    STEPS,
    YAW_RATE,
)
from nova_data.drive.scoring.planning import pose_xyyaw
from nova_data.features.motion import MotionConfig
from nova_data.geometry.se2 import wrap_angle, xy_from_frame, xy_to_frame
from nova_data.map_elements import MAP_VECTOR_CLASSES

__all__ = [
    "DRIVABLE_LAYERS",
    "LANE_HALF_WIDTH_M",
    "NAVSIM_COLUMNS",
    "NavsimScene",
    "episode_scenes",
]

LANE_HALF_WIDTH_M = 1.75  # nominal: the lanes are centrelines (half of a 3.5 m lane)
DRIVABLE_LAYERS = ("drivable_area", "lane", "carpark_area")
WINDOW_S = 4.0
PAST_S = 1.5
STOP_LOOKAHEAD_M = 30.0  # how far past the logged path's end a red light's stop line counts
# The spacing of the records whose maps a scene joins: their windows (60 x 30 m vectors,
# 50 x 50 m rasters) overlap at any speed a road allows.
MAP_STEP_S = 1.0
NAVSIM_COLUMNS = (
    "record_id",
    "split",
    "episode_id",
    "dataset",
    "timestamp_us",
    "ego_pose",
    "ego_dimensions_m",
    "agents",
    "agents_available",
    "future_xyyaw",
    "future_valid",
    "speed_mps",
    "steer_rad",
    "past_speed_mps",
    "map_available",
    "map_bits",
    "map_resolution_m",
    "map_vec_points",
    "map_vec_valid",
    "map_vec_class",
    "map_vec_id",
    "map_vec_junction",
    "light_ahead",
)
_LANE = MAP_VECTOR_CLASSES.index("lane_centerline")
_STOP = MAP_VECTOR_CLASSES.index("stop_line")
# Categories NAVSIM counts as agents (a collision with one scores 0; anything else 0.5).
_AGENT_PREFIXES = ("vehicle.", "human.")


@dataclass
class NavsimScene:
    """One record's world over 4 s (see the module doc). Shapes: ``agents`` (N, 41, 5) x, y,
    yaw, length, width (m, rad) with ``present`` (N, 41) and ``agent_speed`` (N, 41) m/s,
    ``is_agent`` (N,) (vehicle or person, else a static object); ``lanes`` a list of (P, 2)
    centrelines with ``lane_ids`` (int64), ``lane_junction`` and ``lane_on_route`` (bool);
    ``red`` (41,) bool and ``stop_line`` a polygon or None; ``human`` (T, 3) or None;
    ``past`` (K, STATE_SIZE) states before t = 0 or None; ``initial`` (STATE_SIZE,)."""

    record_id: str
    split: str
    episode_id: str
    timestamp_us: int
    ego: tuple[float, float, float]
    wheelbase_m: float
    initial: NDArray[np.float64]
    human: NDArray[np.float64] | None
    past: NDArray[np.float64] | None
    agents: NDArray[np.float64]
    present: NDArray[np.bool_]
    agent_speed: NDArray[np.float64]
    is_agent: NDArray[np.bool_]
    track_ids: tuple[str, ...]
    lanes: list[NDArray[np.float64]]
    lane_ids: NDArray[np.int64]
    lane_junction: NDArray[np.bool_]
    lane_on_route: NDArray[np.bool_]
    drivable_tiles: list[tuple[tuple[float, float, float], NDArray[np.bool_], float]]
    red: NDArray[np.bool_] | None
    stop_line: Any
    # The lanes' index (built from ``lanes`` when not given).
    index: LaneIndex | None = field(default=None, repr=False, compare=False)
    # What the metrics derive from the scene alone, once for every plan scored in it.
    cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.index is None:
            self.index = LaneIndex(self.lanes)

    def lane_distance(self, points: NDArray[np.float64], within_m: float) -> NDArray[np.float64]:
        """(K, L) distance (m) from each (K, 2) point to each lane centreline, inf where it
        is more than ``within_m``."""
        return self.index.distance(points, within_m)

    def drivable(self, points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(K,) whether each (K, 2) point (this ego frame) is on a raster's drivable pixel."""
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        out = np.zeros(len(pts), bool)
        for (x, y, yaw), mask, res in self.drivable_tiles:
            rel = pts - (x, y)
            c, s = math.cos(yaw), math.sin(yaw)
            fwd, left = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
            n = mask.shape[0]
            r = res * n / 2
            # pixel (row, col) is centred at x = r - (row + 1) res, y = r - (col + 1) res
            row = np.floor((r - fwd) / res - 0.5).astype(np.int64)
            col = np.floor((r - left) / res - 0.5).astype(np.int64)
            inside = (row >= 0) & (row < n) & (col >= 0) & (col < n)
            hit = np.zeros(len(pts), bool)
            hit[inside] = mask[row[inside], col[inside]]
            out |= hit
        return out


class LaneIndex:
    """Polylines' segments indexed by their midpoints (a k-d tree), for the distances from
    points to lanes within a bound: only segments that can come that close are measured."""

    def __init__(self, lines: Sequence[NDArray]) -> None:
        starts, ends, owner = [], [], []
        for k, line in enumerate(lines):
            line = np.asarray(line, np.float64).reshape(-1, 2)
            if len(line) == 1:  # a one-point line is one zero-length segment
                line = np.vstack([line, line])
            starts.append(line[:-1])
            ends.append(line[1:])
            owner.append(np.full(len(line) - 1, k))
        self.lines = len(lines)
        self.starts = np.concatenate(starts) if starts else np.zeros((0, 2))
        self.ends = np.concatenate(ends) if ends else np.zeros((0, 2))
        self.owner = np.concatenate(owner) if owner else np.zeros(0, np.int64)
        half = np.linalg.norm(self.ends - self.starts, axis=1) / 2
        self.reach = float(half.max()) if len(half) else 0.0
        self.tree = cKDTree((self.starts + self.ends) / 2) if len(half) else None

    def distance(self, points: NDArray, within_m: float) -> NDArray[np.float64]:
        """(K, L) distance (m) from each (K, 2) point to each line, inf where it is more
        than ``within_m``."""
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        out = np.full((len(pts), self.lines), np.inf)
        if self.tree is None or not len(pts):
            return out
        near = self.tree.query_ball_point(pts, within_m + self.reach)
        counts = np.fromiter((len(n) for n in near), np.int64, len(near))
        if not counts.sum():
            return out
        point = np.repeat(np.arange(len(pts)), counts)
        seg = np.fromiter(chain.from_iterable(near), np.int64, int(counts.sum()))
        a, d = self.starts[seg], self.ends[seg] - self.starts[seg]
        rel = pts[point] - a
        t = np.clip(
            np.einsum("nd,nd->n", rel, d) / np.maximum(np.einsum("nd,nd->n", d, d), 1e-18), 0.0, 1.0
        )
        gap = rel - t[:, None] * d
        dist = np.sqrt(np.einsum("nd,nd->n", gap, gap))
        keep = dist <= within_m
        np.minimum.at(out, (point[keep], self.owner[seg[keep]]), dist[keep])
        return out


def _to_frame(xy: NDArray, src: tuple, dst: tuple) -> NDArray[np.float64]:
    """(..., 2) points from the ego frame at world pose ``src`` (x, y, yaw) to the one at
    ``dst``."""
    flat = np.asarray(xy, np.float64).reshape(-1, 2)
    world = xy_from_frame(flat, src[:2], src[2])
    return xy_to_frame(world, dst[:2], dst[2]).reshape(np.shape(xy))


def _agent_tracks(window: list[dict], here: tuple, t0_us: int) -> dict[str, dict]:
    """Per track id: its samples (times s from t0, x, y, yaw, vx, vy in this frame), its
    first box size and category."""
    tracks: dict[str, dict] = {}
    for r in window:
        pose, t = r["_pose"], (int(r["timestamp_us"]) - t0_us) / 1e6
        for a in r["agents"] or ():
            xy = _to_frame(np.array([a["x_m"], a["y_m"]]), pose, here)
            v = _to_frame(
                np.array([a["vx_mps"], a["vy_mps"]]), (0.0, 0.0, pose[2]), (0, 0, here[2])
            )
            tr = tracks.setdefault(
                a["track_id"],
                {"t": [], "s": [], "size": (a["length_m"], a["width_m"]), "cat": a["category"]},
            )
            tr["t"].append(t)
            tr["s"].append((xy[0], xy[1], a["yaw_rad"] + pose[2] - here[2], v[0], v[1]))
    return tracks


def _interpolate_agents(tracks: dict[str, dict]) -> tuple:
    """(N, 41, 5) boxes, (N, 41) present, (N, 41) speeds, (N,) is_agent, track ids."""
    times = 0.1 * np.arange(STEPS + 1)
    ids = sorted(tracks)
    boxes = np.zeros((len(ids), STEPS + 1, 5))
    present = np.zeros((len(ids), STEPS + 1), bool)
    speed = np.zeros((len(ids), STEPS + 1))
    for k, tid in enumerate(ids):
        tr = tracks[tid]
        order = np.argsort(tr["t"])
        t = np.asarray(tr["t"])[order]
        s = np.asarray(tr["s"], np.float64)[order]
        s[:, 2] = np.unwrap(s[:, 2])
        present[k] = (times >= t[0] - 1e-6) & (times <= t[-1] + 1e-6)
        x, y, yaw, vx, vy = (np.interp(times, t, s[:, j]) for j in range(5))
        boxes[k] = np.column_stack(
            [x, y, yaw, np.full_like(x, tr["size"][0]), np.full_like(x, tr["size"][1])]
        )
        speed[k] = np.hypot(vx, vy)
    is_agent = np.array([str(tracks[t]["cat"]).startswith(_AGENT_PREFIXES) for t in ids], bool)
    return boxes, present, speed, is_agent, tuple(ids)


def _lanes(window: list[dict], here: tuple) -> tuple[list, NDArray, NDArray, list]:
    """The window records' lane centrelines in this frame (ids, junction flags) and their
    stop lines (polygons)."""
    lanes, ids, junction, stops = [], [], [], []
    for r in window:
        if r.get("map_vec_points") is None:
            continue
        pts, valid, cls = r["map_vec_points"], r["map_vec_valid"], r["map_vec_class"]
        for k in np.flatnonzero(valid & (cls == _LANE)):
            lanes.append(_to_frame(np.asarray(pts[k], np.float64), r["_pose"], here))
            ids.append(int(r["map_vec_id"][k]))
            junction.append(bool(r["map_vec_junction"][k]))
        for k in np.flatnonzero(valid & (cls == _STOP)):
            ring = _to_frame(np.asarray(pts[k], np.float64), r["_pose"], here)
            if len(ring) >= 3:
                stops.append(shapely.Polygon(ring).buffer(0))
    return lanes, np.array(ids, np.int64), np.array(junction, bool), stops


def _headings(line: NDArray) -> NDArray[np.float64]:
    d = np.diff(line, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.append(h, h[-1:]) if len(h) else np.zeros(len(line))


def _route(
    lanes: list, index: LaneIndex, human_xy: NDArray, human_yaw: NDArray, junction: NDArray
) -> NDArray:
    """(L,) on-route lanes: those the logged path runs along (a pose within half a lane,
    heading within 45 degrees of the lane at its nearest point), and the same-direction
    lanes beside those that are not junction lanes (within two lane widths, heading within
    30 degrees at their nearest point). ``index``: the lanes' :class:`LaneIndex`."""
    near = index.distance(human_xy, LANE_HALF_WIDTH_M) < np.inf  # (K, L)
    on = np.zeros(len(lanes), bool)
    for k in np.flatnonzero(near.any(axis=0)):
        ln = lanes[k]
        nearest = np.argmin(np.linalg.norm(human_xy[:, None] - ln[None], axis=-1), axis=1)
        turn = np.abs(wrap_angle(human_yaw - _headings(ln)[nearest]))
        on[k] = bool((near[:, k] & (turn <= math.pi / 4)).any())
    if not on.any():
        return on
    route_pts = np.concatenate([lanes[k] for k in np.flatnonzero(on)])
    route_yaw = np.concatenate([_headings(lanes[k]) for k in np.flatnonzero(on)])
    for k in np.flatnonzero(~on & ~junction):
        ln = lanes[k]
        d = np.linalg.norm(ln[:, None, :] - route_pts[None], axis=-1)
        j = np.argmin(d, axis=1)
        diff = np.abs(wrap_angle(_headings(ln) - route_yaw[j]))
        close = (d[np.arange(len(ln)), j] <= 4 * LANE_HALF_WIDTH_M) & (diff <= math.pi / 6)
        on[k] = close.mean() >= 0.5
    return on


def _initial(r: Mapping[str, Any], wheelbase_m: float, past_step_s: float) -> NDArray[np.float64]:
    """The state at t = 0: speed, acceleration from the last past speed (``past_step_s``
    earlier: the records' motion.past_dt_s), steering."""
    state = np.zeros(STATE_SIZE)
    v = float(r["speed_mps"])
    past = r.get("past_speed_mps")
    state[SPEED] = v
    state[ACCEL] = (v - float(past[0])) / past_step_s if past is not None and len(past) else 0.0
    state[STEER] = float(r["steer_rad"])
    state[YAW_RATE] = v * math.tan(state[STEER]) / wheelbase_m
    return state


def _past_states(past: list[dict], here: tuple, t0_us: int) -> NDArray[np.float64] | None:
    """(K, STATE_SIZE) logged ego states at 0.1 s from -PAST_S to -0.2 s (NAVSIM drops the
    last 2 Hz sample before t = 0), or None without two past records."""
    if len(past) < 2:
        return None
    t = np.array([(int(r["timestamp_us"]) - t0_us) / 1e6 for r in past])
    xy = np.array([_to_frame(np.zeros(2), r["_pose"], here) for r in past])
    yaw = np.unwrap([r["_pose"][2] - here[2] for r in past])
    v = np.array([float(r["speed_mps"]) for r in past])
    want = np.round(np.arange(t[0], -0.15, 0.1), 6)
    if len(want) < 3:
        return None
    out = np.zeros((len(want), STATE_SIZE))
    out[:, 0], out[:, 1] = np.interp(want, t, xy[:, 0]), np.interp(want, t, xy[:, 1])
    out[:, 2], out[:, SPEED] = np.interp(want, t, yaw), np.interp(want, t, v)
    out[:, ACCEL] = np.gradient(out[:, SPEED], 0.1)
    out[:, YAW_RATE] = np.gradient(out[:, 2], 0.1)
    return out


def _human(r: Mapping[str, Any], step_s: float) -> NDArray[np.float64] | None:
    """The logged future up to 4 s (its valid prefix), or None when it is shorter."""
    future = np.asarray(r["future_xyyaw"], np.float64).reshape(-1, 3)
    valid = np.asarray(r["future_valid"], bool)
    n = round(WINDOW_S / step_s)
    if len(future) < n or not valid[:n].all():
        return None
    return future[:n]


def _tiles(window: list[dict], here: tuple, layers: Sequence[str]) -> list:
    """(pose in this frame, drivable mask, resolution) of each window record's raster."""
    idx = [layers.index(name) for name in DRIVABLE_LAYERS if name in layers]
    out = []
    for r in window:
        if not r.get("map_available") or r.get("map_bits") is None or not idx:
            continue
        origin = _to_frame(np.zeros(2), r["_pose"], here)
        if "_drivable" not in r:  # one mask per record, shared by the scenes that see it
            r["_drivable"] = np.asarray(r["map_bits"])[idx].any(axis=0)
        mask = r["_drivable"]
        out.append(
            (
                (float(origin[0]), float(origin[1]), r["_pose"][2] - here[2]),
                mask,
                float(r["map_resolution_m"]),
            )
        )
    return out


def _red_light(
    r: Mapping[str, Any],
    window: list[dict],
    here: tuple,
    stops: list,
    human_xy: NDArray,
    human_yaw: float,
    t0_us: int,
) -> tuple[NDArray[np.bool_] | None, Any]:
    """(41,) red steps and the stop line they hold, or (None, None) where the source records
    no light (TLC is then not available), ((41,) False, None) with no stop line ahead."""
    if r.get("light_ahead") is None:
        return None, None
    # The logged path, extended straight on (a car waiting at a red light barely moves).
    end = human_xy[-1] + STOP_LOOKAHEAD_M * np.array([math.cos(human_yaw), math.sin(human_yaw)])
    path = shapely.LineString(np.vstack([human_xy, end]))
    ahead = []
    for poly in stops:
        c = poly.centroid
        if path.distance(c) <= 2 * LANE_HALF_WIDTH_M and path.project(c) > 0.0:
            ahead.append((path.project(c), poly))
    red = np.zeros(STEPS + 1, bool)
    if not ahead:
        return red, None
    s_stop, line = min(ahead, key=lambda a: a[0])
    times = np.array([(int(w["timestamp_us"]) - t0_us) / 1e6 for w in window])
    for k in range(STEPS + 1):
        j = int(np.searchsorted(times, 0.1 * k + 1e-6) - 1)
        w = window[max(j, 0)]
        ego_s = path.project(shapely.Point(_to_frame(np.zeros(2), w["_pose"], here)))
        red[k] = w.get("light_ahead") == "red" and ego_s < s_stop
    return red, line


def _map_records(window: list[dict], t0_us: int) -> list[dict]:
    """The window's records whose maps the scene joins: one every MAP_STEP_S (the first
    at or after each step; a 10 Hz source's neighbours hold nearly the same map)."""
    out, next_us = [], t0_us
    for w in window:
        if int(w["timestamp_us"]) >= next_us:
            out.append(w)
            next_us = int(w["timestamp_us"]) + round(MAP_STEP_S * 1e6) - 1000
    return out


def _scene(
    rows: list[dict],
    times_us: NDArray[np.int64],
    i: int,
    layers: Sequence[str],
    steps_s: tuple[float, float],
    wheelbase_m: float,
) -> NavsimScene:
    """Record ``i``'s scene; ``times_us``: the (N,) sorted records' times; ``steps_s``: the
    future and past steps' spacing."""
    r = rows[i]
    here, t0 = r["_pose"], int(r["timestamp_us"])
    human = _human(r, steps_s[0])
    last = int(np.searchsorted(times_us, t0 + (WINDOW_S + 0.26) * 1e6, side="right"))
    first = int(np.searchsorted(times_us, t0 - PAST_S * 1e6 - 1e3, side="left"))
    window, past = rows[i:last], rows[first:i]
    boxes, present, speed, is_agent, ids = _interpolate_agents(_agent_tracks(window, here, t0))
    maps = _map_records(window, t0)
    lanes, lane_ids, junction, stops = _lanes(maps, here)
    human_xy = np.vstack([[0.0, 0.0], human[:, :2]])
    human_yaw = np.concatenate([[0.0], human[:, 2]])
    index = LaneIndex(lanes)
    on_route = _route(lanes, index, human_xy, human_yaw, junction)
    red, stop_line = _red_light(r, window, here, stops, human_xy, float(human_yaw[-1]), t0)
    length, width, overhang = (float(v) for v in r["ego_dimensions_m"])
    return NavsimScene(
        record_id=r["record_id"],
        split=r["split"],
        episode_id=r["episode_id"],
        timestamp_us=t0,
        ego=(length, width, overhang),
        wheelbase_m=wheelbase_m,
        initial=_initial(r, wheelbase_m, steps_s[1]),
        human=human,
        past=_past_states(past, here, t0),
        agents=boxes,
        present=present,
        agent_speed=speed,
        is_agent=is_agent,
        track_ids=ids,
        lanes=lanes,
        lane_ids=lane_ids,
        lane_junction=junction,
        lane_on_route=on_route,
        drivable_tiles=_tiles(maps, here, layers),
        red=red,
        stop_line=stop_line,
        index=index,
    )


def _why_not(r: Mapping[str, Any], step_s: float) -> str | None:
    """Why a record cannot be scored, or None."""
    if not r.get("agents_available", True):
        return "records_without_agent_labels"
    if not r.get("map_available") or r.get("map_vec_points") is None:
        return "records_without_map_vectors"
    if _human(r, step_s) is None:
        return "records_without_a_4s_logged_future"
    return None


def episode_scenes(
    rows: Sequence[Mapping[str, Any]],
    layers: Sequence[str],
    step_s: float,
    wheelbase_m: Mapping[str, float],
    *,
    past_step_s: float = MotionConfig().past_dt_s,
) -> tuple[list[NavsimScene], dict[str, int]]:
    """The scenes of one episode's records (any order; NAVSIM_COLUMNS each) and the count
    of records left out, by reason. ``layers``: the shards' map layer names; ``step_s``:
    the future steps' spacing; ``wheelbase_m``: by dataset; ``past_step_s``: the spacing
    of ``past_speed_mps`` (the records' motion.past_dt_s)."""
    ordered = sorted((dict(r) for r in rows), key=lambda r: int(r["timestamp_us"]))
    for r in ordered:
        r["_pose"] = pose_xyyaw(r["ego_pose"])
    times_us = np.array([int(r["timestamp_us"]) for r in ordered], np.int64)
    scenes, skipped = [], {}
    for i, r in enumerate(ordered):
        why = _why_not(r, step_s)
        if why is not None:
            skipped[why] = skipped.get(why, 0) + 1
            continue
        steps = (step_s, past_step_s)
        scenes.append(_scene(ordered, times_us, i, layers, steps, wheelbase_m[r["dataset"]]))
    return scenes, skipped
