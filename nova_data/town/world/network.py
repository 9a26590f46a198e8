"""Procedural road network: a jittered grid of junctions joined by (possibly curved) roads.

Roads carry one or two lanes per direction; junctions of degree 4 get traffic lights,
degree 3 all-way stop signs (or lights, with ``TownConfig.three_way_control``), degree 2
(bends) nothing. Lanes and junction connectors form a directed lane graph on which
routes are planned. World frame: x east, y north, metres.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np
import shapely
import shapely.ops
from numpy.typing import NDArray

from nova_data.town.config import TownConfig
from nova_data.town.world.polyline import arc_lengths, bezier, heading_at, offset_polyline

__all__ = ["Junction", "Lane", "Road", "RoadNetwork", "StopLine", "generate_network"]

FloatArray = NDArray[np.float64]

JUNCTION_RADIUS_M = 16.0  # roads end this far from the junction centre
CROSSWALK_DEPTH_M = 3.0  # crosswalk strip along the road, at the road end
STOP_LINE_GAP_M = 1.0  # stop line sits this far upstream of the crosswalk
STOP_LINE_DEPTH_M = 0.4


@dataclass(frozen=True)
class Lane:
    """A directed lane (or a junction connector) with its centreline, (N, 2) world metres."""

    lane_id: str
    centerline: FloatArray
    width_m: float
    is_connector: bool
    road_id: str  # "" for connectors
    lane_index: int  # 0 = next to the road's centre
    junction_id: int  # connectors: the junction crossed; lanes: the junction they enter

    @property
    def length_m(self) -> float:
        return float(arc_lengths(self.centerline)[-1])


@dataclass(frozen=True)
class Road:
    """A road between junctions ``node_a`` and ``node_b``; centreline runs a -> b."""

    road_id: str
    node_a: int
    node_b: int
    centerline: FloatArray
    lanes_ab: tuple[str, ...]
    lanes_ba: tuple[str, ...]
    lane_width_m: float
    shoulder_m: float

    @property
    def lanes_per_direction(self) -> int:
        return len(self.lanes_ab)

    @property
    def half_width_m(self) -> float:
        return self.lanes_per_direction * self.lane_width_m + self.shoulder_m


@dataclass(frozen=True)
class StopLine:
    """Where traffic entering ``junction_id`` from ``road_id`` stops (polygon across its lanes).

    ``stop_s_m`` maps each incoming lane id to the arc length of the line on that lane.
    """

    line_id: str
    junction_id: int
    road_id: str
    kind: str  # TRAFFIC_LIGHT or STOP_SIGN
    polygon: shapely.Polygon
    stop_s_m: dict[str, float]
    approach: int  # index of this approach at its junction (traffic-light phase)


@dataclass
class Junction:
    node_id: int
    center: FloatArray
    polygon: shapely.Polygon
    road_ids: list[str] = field(default_factory=list)
    control: str = "none"  # traffic_light | stop_sign | none
    phase_offset_s: float = 0.0

    @property
    def degree(self) -> int:
        return len(self.road_ids)


@dataclass
class RoadNetwork:
    roads: dict[str, Road]
    lanes: dict[str, Lane]
    junctions: dict[int, Junction]
    successors: dict[str, list[str]]
    stop_lines: dict[str, StopLine]
    drive_on_left: bool

    def predecessors(self) -> dict[str, list[str]]:
        pred: dict[str, list[str]] = {k: [] for k in self.lanes}
        for a, outs in self.successors.items():
            for b in outs:
                pred[b].append(a)
        return pred

    def shortest_route(self, start: str, goal: str) -> list[str] | None:
        """Lane ids from ``start`` to ``goal`` minimising length (Dijkstra), or None."""
        best = {start: 0.0}
        parent: dict[str, str] = {}
        heap = [(0.0, start)]
        while heap:
            cost, lane = heapq.heappop(heap)
            if lane == goal:
                route = [goal]
                while route[-1] != start:
                    route.append(parent[route[-1]])
                return route[::-1]
            if cost > best.get(lane, math.inf):
                continue
            for nxt in self.successors[lane]:
                c = cost + self.lanes[lane].length_m
                if c < best.get(nxt, math.inf):
                    best[nxt] = c
                    parent[nxt] = lane
                    heapq.heappush(heap, (c, nxt))
        return None


def _grid_nodes(rng: np.random.Generator, cfg: TownConfig, origin: FloatArray) -> FloatArray:
    nx, ny = cfg.grid
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(*cfg.block_m, nx - 1))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(*cfg.block_m, ny - 1))])
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    nodes = np.stack([gx.ravel(), gy.ravel()], 1) + origin
    return nodes + rng.uniform(-6.0, 6.0, nodes.shape)


def _grid_edges(rng: np.random.Generator, nx: int, ny: int) -> list[tuple[int, int]]:
    """Grid edges with some removed (making T junctions and bends), every node degree >= 2."""
    edges = [(i * ny + j, (i + 1) * ny + j) for i in range(nx - 1) for j in range(ny)]
    edges += [(i * ny + j, i * ny + j + 1) for i in range(nx) for j in range(ny - 1)]
    degree = np.zeros(nx * ny, int)
    for a, b in edges:
        degree[a] += 1
        degree[b] += 1
    kept = []
    keep_whole = (nx // 2) * ny + ny // 2  # the central junction keeps all four roads
    for idx in rng.permutation(len(edges)):
        a, b = edges[idx]
        protected = keep_whole in (a, b)
        if not protected and degree[a] > 2 and degree[b] > 2 and rng.random() < 0.3:
            degree[a] -= 1
            degree[b] -= 1
            continue
        kept.append((a, b))
    return sorted(kept)


def _trim(curve: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    keep = (np.linalg.norm(curve - a, axis=1) >= JUNCTION_RADIUS_M) & (
        np.linalg.norm(curve - b, axis=1) >= JUNCTION_RADIUS_M
    )
    return curve[keep]


def _turn(heading_in: float, heading_out: float) -> float:
    return math.atan2(math.sin(heading_out - heading_in), math.cos(heading_out - heading_in))


def generate_network(rng: np.random.Generator, cfg: TownConfig, origin: FloatArray) -> RoadNetwork:
    """A seeded road network; ``origin`` (2,) is the south-west junction's nominal position."""
    nx, ny = cfg.grid
    nodes = _grid_nodes(rng, cfg, np.asarray(origin, dtype=np.float64))
    side = 1.0 if cfg.spec.drive_on_left else -1.0  # lanes a->b sit on this side of the centre
    roads: dict[str, Road] = {}
    lanes: dict[str, Lane] = {}
    junctions = {i: Junction(i, nodes[i], shapely.Polygon()) for i in range(len(nodes))}
    for a, b in _grid_edges(rng, nx, ny):
        pa, pb = nodes[a], nodes[b]
        chord = pb - pa
        normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
        bend = rng.uniform(-14.0, 14.0) if rng.random() < 0.5 else 0.0
        curve = bezier(np.stack([pa, (pa + pb) / 2 + bend * normal, pb]), 240)
        center = _trim(curve, pa, pb)
        road_id = f"road-{a}-{b}"
        n_lanes = 1 + int(rng.random() < 0.45)
        ids_ab, ids_ba = [], []
        for i in range(n_lanes):
            off = side * (i + 0.5) * cfg.lane_width_m
            for ids, line, to_node in (
                (ids_ab, offset_polyline(center, off), b),
                (ids_ba, offset_polyline(center, -off)[::-1].copy(), a),
            ):
                lane_id = f"{road_id}-{'ab' if ids is ids_ab else 'ba'}-{i}"
                lanes[lane_id] = Lane(lane_id, line, cfg.lane_width_m, False, road_id, i, to_node)
                ids.append(lane_id)
        roads[road_id] = Road(
            road_id, a, b, center, tuple(ids_ab), tuple(ids_ba), cfg.lane_width_m, cfg.shoulder_m
        )
        junctions[a].road_ids.append(road_id)
        junctions[b].road_ids.append(road_id)

    successors: dict[str, list[str]] = {k: [] for k in lanes}
    for junction in junctions.values():
        _build_junction(rng, junction, roads, lanes, successors, cfg)
    stop_lines = _build_stop_lines(junctions, roads, lanes)
    return RoadNetwork(roads, lanes, junctions, successors, stop_lines, cfg.spec.drive_on_left)


def _road_end(road: Road, node: int) -> tuple[FloatArray, float]:
    """The road's end point at ``node`` and the heading pointing into the junction."""
    c = road.centerline
    if node == road.node_b:
        return c[-1], float(heading_at(c, arc_lengths(c)[-1]))
    return c[0], float(heading_at(c, 0.0)) + math.pi


def _build_junction(rng, junction, roads, lanes, successors, cfg) -> None:
    corners = []
    for rid in junction.road_ids:
        end, heading = _road_end(roads[rid], junction.node_id)
        n = np.array([-math.sin(heading), math.cos(heading)])
        hw = roads[rid].half_width_m
        corners += [end + hw * n, end - hw * n]
    junction.control = {4: "traffic_light", 3: cfg.three_way_control}.get(junction.degree, "none")
    junction.phase_offset_s = float(rng.uniform(0.0, 40.0))
    incoming = {rid: _lanes_into(roads[rid], junction.node_id) for rid in junction.road_ids}
    outgoing = {rid: _lanes_out_of(roads[rid], junction.node_id) for rid in junction.road_ids}
    near_side = 1.0 if cfg.spec.drive_on_left else -1.0  # sign of the kerb-side turn
    for rin in junction.road_ids:
        for rout in junction.road_ids:
            if rin == rout:
                continue
            ins, outs = incoming[rin], outgoing[rout]
            h_in = float(heading_at(lanes[ins[0]].centerline, lanes[ins[0]].length_m))
            h_out = float(heading_at(lanes[outs[0]].centerline, 0.0))
            turn = _turn(h_in, h_out)
            if junction.degree == 2 or abs(turn) < math.radians(35):
                pairs = [(i, min(i, len(outs) - 1)) for i in range(len(ins))]
            elif turn * near_side > 0:
                pairs = [(len(ins) - 1, len(outs) - 1)]
            else:
                pairs = [(0, 0)]
            for i, j in pairs:
                _add_connector(lanes, successors, ins[i], outs[j], junction.node_id)
    # The hull of the road mouths and of every connector swept by a full car width, so a
    # vehicle turning on any connector stays on the drivable area.
    sweeps = [
        shapely.LineString(lane.centerline).buffer(lane.width_m / 2 + 0.5)
        for lane in lanes.values()
        if lane.is_connector and lane.junction_id == junction.node_id
    ]
    junction.polygon = shapely.union_all(
        [shapely.MultiPoint(np.array(corners)), *sweeps]
    ).convex_hull


def _lanes_into(road: Road, node: int) -> tuple[str, ...]:
    return road.lanes_ab if node == road.node_b else road.lanes_ba


def _lanes_out_of(road: Road, node: int) -> tuple[str, ...]:
    return road.lanes_ba if node == road.node_b else road.lanes_ab


def _add_connector(lanes, successors, lane_in: str, lane_out: str, node: int) -> None:
    a, b = lanes[lane_in], lanes[lane_out]
    p0, p3 = a.centerline[-1], b.centerline[0]
    h0 = float(heading_at(a.centerline, a.length_m))
    h3 = float(heading_at(b.centerline, 0.0))
    reach = 0.4 * float(np.linalg.norm(p3 - p0))
    p1 = p0 + reach * np.array([math.cos(h0), math.sin(h0)])
    p2 = p3 - reach * np.array([math.cos(h3), math.sin(h3)])
    cid = f"conn-{lane_in}-to-{lane_out}"
    line = bezier(np.stack([p0, p1, p2, p3]), 24)
    lanes[cid] = Lane(cid, line, a.width_m, True, "", 0, node)
    successors[lane_in].append(cid)
    successors[cid] = [lane_out]


def _build_stop_lines(junctions, roads, lanes) -> dict[str, StopLine]:
    stop_lines: dict[str, StopLine] = {}
    for junction in junctions.values():
        if junction.control == "none":
            continue
        for approach, rid in enumerate(junction.road_ids):
            road = roads[rid]
            ins = _lanes_into(road, junction.node_id)
            stop_s = {}
            strips = []
            for lane_id in ins:
                lane = lanes[lane_id]
                s_line = lane.length_m - CROSSWALK_DEPTH_M - STOP_LINE_GAP_M
                stop_s[lane_id] = s_line
                line = shapely.LineString(lane.centerline)
                seg = shapely.ops.substring(line, s_line - STOP_LINE_DEPTH_M, s_line)
                strips.append(seg.buffer(lane.width_m / 2, cap_style="flat"))
            polygon = shapely.union_all(strips).convex_hull
            kind = "TRAFFIC_LIGHT" if junction.control == "traffic_light" else "STOP_SIGN"
            line_id = f"stop-{junction.node_id}-{rid}"
            stop_lines[line_id] = StopLine(
                line_id, junction.node_id, rid, kind, polygon, stop_s, approach
            )
    return stop_lines
