"""The nuScenes map expansion v1.3 JSON of a town (maps/expansion/<location>.json).

Layers and record fields follow nuScenes' map expansion (see
shared/reference/nuscenes-format.md): nodes, lines and polygons hold the geometry; every
semantic layer refers to them by token. Lanes' ``arcline_path_3`` entries are straight
segments (shape "LSL" with zero-length arcs), which the devkit's lane discretisation reads.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from nova_data.log_objects import VectorMap
from nova_data.map_elements import MapElements
from nova_data.sources.nuscenes.map_elements import map_elements
from nova_data.sources.nuscenes.map_expansion import (
    CONTROL_STOP_LINES,
    LIGHT_BUFFER_M,
    LINE_LAYERS,
    POLYGON_LAYERS,
)
from nova_data.town.export.tokens import Tokens
from nova_data.town.world.network import RoadNetwork
from nova_data.town.world.polyline import heading_at
from nova_data.town.world.signals import SignalHead, signal_heads
from nova_data.town.world.town import Town

__all__ = ["MAP_VERSION", "build_map_expansion", "town_vector_map"]

MAP_VERSION = "1.3"
_LIST_LAYERS = (
    "node",
    "line",
    "polygon",
    "drivable_area",
    "road_segment",
    "road_block",
    "lane",
    "ped_crossing",
    "walkway",
    "stop_line",
    "carpark_area",
    "road_divider",
    "lane_divider",
    "traffic_light",
    "lane_connector",
)


# Node coordinates are written to 4 decimals (0.1 mm); points written alike share one
# node, so the elements of the map meet where their geometry meets, as in the real map
# expansion (get_next_roads follows shared nodes). Points computed by different formulas
# for one place differ by ~1e-12 m, far below the written precision.
NODE_DECIMALS = 4
# A joint within this distance of a polygon's edge becomes a vertex of it (m).
JOINT_TOLERANCE_M = 1e-3


class _MapBuilder:
    """Nodes, lines and polygons. A node is shared by every element with a vertex at its
    written coordinates; ``joints`` are points (lane and road ends) that become a vertex
    of the road-layer polygons whose boundary passes within ``JOINT_TOLERANCE_M`` of them
    (the rendered layers keep their vertices, so their rasters do not move)."""

    def __init__(self, tokens: Tokens, joints: np.ndarray) -> None:
        self.tok = tokens
        self.layers: dict[str, list[dict[str, Any]]] = {name: [] for name in _LIST_LAYERS}
        self._n = 0
        self._by_xy: dict[tuple[float, float], str] = {}
        self._xy_of: dict[str, tuple[float, float]] = {}
        self.joints = np.asarray(joints, np.float64).reshape(-1, 2)
        # Each polygon's and line's geometry at the written coordinates, by token.
        self.geometry: dict[str, shapely.Geometry] = {}
        # The lanes' arcline paths and connectivity, by lane token.
        self.arclines: dict[str, list] = {}
        self.connectivity: dict[str, dict[str, list[str]]] = {}

    def _nodes(self, points) -> list[str]:
        """The node tokens of the (N, 2) points (m), new nodes made where none is."""
        coords = np.round(np.asarray(points, np.float64).reshape(-1, 2), NODE_DECIMALS)
        tokens = []
        for x, y in coords.tolist():
            token = self._by_xy.get((x, y))
            if token is None:
                self._n += 1
                token = self._by_xy[(x, y)] = self.tok("node", self._n)
                self._xy_of[token] = (x, y)
                self.layers["node"].append({"token": token, "x": x, "y": y})
            tokens.append(token)
        return tokens

    def _ring_with_joints(self, ring: np.ndarray) -> np.ndarray:
        """``ring`` (N, 2, open) with every joint that lies on one of its edges (within
        JOINT_TOLERANCE_M, not at a vertex) inserted as a vertex, in order along the edge."""
        if not len(self.joints):
            return ring
        tol = JOINT_TOLERANCE_M
        lo, hi = ring.min(axis=0) - tol, ring.max(axis=0) + tol
        near = self.joints[np.all((self.joints >= lo) & (self.joints <= hi), axis=1)]
        if len(near):
            on_ring = shapely.distance(shapely.points(near), shapely.LinearRing(ring)) <= tol
            near = near[on_ring]
        if len(near):
            to_vertex = np.linalg.norm(near[:, None, :] - ring[None], axis=-1).min(axis=1)
            near = near[to_vertex > tol]
        if not len(near):
            return ring
        a, b = ring, np.roll(ring, -1, axis=0)
        ab = b - a
        length2 = np.maximum((ab**2).sum(axis=1), 1e-18)
        t = np.clip(((near[:, None, :] - a[None]) * ab[None]).sum(-1) / length2, 0.0, 1.0)
        dist = np.linalg.norm(a[None] + t[..., None] * ab[None] - near[:, None, :], axis=-1)
        edges = dist.argmin(axis=1)
        inserts: dict[int, list[tuple[float, np.ndarray]]] = {}
        for j, edge in enumerate(edges):
            inserts.setdefault(int(edge), []).append((float(t[j, edge]), near[j]))
        out = []
        for i, vertex in enumerate(ring):
            out.append(vertex)
            out += [p for _, p in sorted(inserts.get(i, []), key=lambda e: e[0])]
        return np.asarray(out)

    def _ring_nodes(self, ring: np.ndarray) -> list[str]:
        """Node tokens of an open ring, vertices that snap onto their neighbour's node
        dropped (a ring never repeats a node in a row, nor ends on its first)."""
        tokens = self._nodes(ring)
        kept = [t for i, t in enumerate(tokens) if i == 0 or t != tokens[i - 1]]
        return kept[:-1] if len(kept) > 1 and kept[-1] == kept[0] else kept

    def polygon(self, key: str, poly: shapely.Polygon, *, joints: bool = False) -> str:
        """A polygon record; ``joints``: insert the joints on its edges as vertices (the
        road layers get_next_roads walks: road_segment, road_block, lane)."""
        ext = np.asarray(poly.exterior.coords)[:-1]
        if joints:
            ext = self._ring_with_joints(ext)
        token = self.tok("polygon", key)
        holes = [
            {"node_tokens": self._ring_nodes(np.asarray(r.coords)[:-1])} for r in poly.interiors
        ]
        shell = self._ring_nodes(ext)
        self.layers["polygon"].append(
            {"token": token, "exterior_node_tokens": shell, "holes": holes}
        )
        rings = [self._xy(shell)] + [self._xy(h["node_tokens"]) for h in holes]
        self.geometry[token] = shapely.Polygon(rings[0], rings[1:])
        return token

    def line(self, key: str, coords) -> tuple[str, list[str]]:
        token = self.tok("line", key)
        nodes = self._nodes(coords)
        self.layers["line"].append({"token": token, "node_tokens": nodes})
        self.geometry[token] = shapely.LineString(self._xy(nodes))
        return token, nodes

    def _xy(self, tokens: list[str]) -> list[tuple[float, float]]:
        return [self._xy_of[t] for t in tokens]

    def expansion(self, town: Town) -> dict[str, Any]:
        """The map expansion document of the built map."""
        return {
            "version": MAP_VERSION,
            "canvas_edge": list(town.config.spec.canvas_edge_m),
            **self.layers,
            "arcline_path_3": self.arclines,
            "connectivity": self.connectivity,
        }


def _largest(geom) -> shapely.Polygon:
    parts = list(getattr(geom, "geoms", [geom]))
    return max(parts, key=lambda p: p.area)


def _straight_arclines(points: np.ndarray) -> list[dict[str, Any]]:
    out = []
    for a, b in zip(points[:-1], points[1:]):
        yaw = math.atan2(b[1] - a[1], b[0] - a[0])
        length = float(np.linalg.norm(b - a))
        if length < 1e-6:
            continue
        out.append(
            {
                "start_pose": [float(a[0]), float(a[1]), yaw],
                "end_pose": [float(b[0]), float(b[1]), yaw],
                "shape": "LSL",
                "radius": 999.999,
                "segment_length": [0.0, length, 0.0],
            }
        )
    return out


def _end_edge(centerline: np.ndarray, half_width_m: float, end: int) -> np.ndarray:
    """(2, 2) the edge line across a lane or road at its start (``end`` 0) or end (-1):
    left point, then right, relative to the direction of travel."""
    h = float(heading_at(centerline, 0.0 if end == 0 else 1e9))
    n = np.array([-math.sin(h), math.cos(h)]) * half_width_m
    c = centerline[end]
    return np.stack([c + n, c - n])


def _joints(net: RoadNetwork) -> np.ndarray:
    """The corners of every lane's and road's end edges: where lanes meet junctions and
    each other."""
    points = []
    for lane in net.lanes.values():
        if not lane.is_connector:
            points += [_end_edge(lane.centerline, lane.width_m / 2, end) for end in (0, -1)]
    for road in net.roads.values():
        points += [_end_edge(road.centerline, road.half_width_m, end) for end in (0, -1)]
    return np.concatenate(points) if points else np.zeros((0, 2))


def build_map_expansion(town: Town) -> dict[str, Any]:
    """The map expansion JSON (as a dict) for ``town``, under its configured location.

    Layers are written in a fixed order (each layer's nodes and lines are numbered as
    they are made, so the order is part of the file's bytes)."""
    return _build(town).expansion(town)


def town_vector_map(town: Town) -> VectorMap:
    """The town's map exactly as its exports write it (every coordinate at the written
    precision): the VectorMap a reader of any of them gets, from the town's own geometry.
    Its layers are the nuScenes reader's (sources/nuscenes/map_expansion.py): the record
    rasters the closed loop draws are the training shards' (tested against the reader)."""
    mb = _build(town)
    layers: dict[str, tuple] = {}
    for name in POLYGON_LAYERS:
        layers[name] = tuple(
            mb.geometry[tok]
            for rec in mb.layers[name]
            for tok in rec.get("polygon_tokens") or [rec["polygon_token"]]
        )
    for name in LINE_LAYERS:
        layers[name] = tuple(mb.geometry[rec["line_token"]] for rec in mb.layers[name])
    control = [
        mb.geometry[rec["polygon_token"]]
        for rec in mb.layers["stop_line"]
        if rec["stop_line_type"] in CONTROL_STOP_LINES
    ]
    control += [line.buffer(LIGHT_BUFFER_M) for line in layers["traffic_light"]]
    layers["traffic_control"] = tuple(control)
    return VectorMap(town.config.location, layers, _elements(mb, layers))


def _elements(mb: _MapBuilder, layers: dict[str, tuple]) -> MapElements:
    """The map's vector elements as the nuScenes reader makes them from the written map."""
    polygons, lines = {}, {}
    for token, geom in mb.geometry.items():
        if geom.geom_type == "Polygon":
            holes = [list(r.coords)[:-1] for r in geom.interiors]
            polygons[token] = (list(geom.exterior.coords)[:-1], holes)
        else:
            lines[token] = list(geom.coords)
    data = {**mb.layers, "arcline_path_3": mb.arclines, "connectivity": mb.connectivity}
    road = [*layers["road_segment"], *layers["lane"]]
    return map_elements(data, polygons, lines, road, f"town map {mb.tok.namespace}")


def _build(town: Town) -> _MapBuilder:
    """The town's map built: every layer's records and geometry."""
    net: RoadNetwork = town.network
    lay = town.layout
    tok = Tokens(f"map/{town.seed}/{town.config.location}")
    mb = _MapBuilder(tok, _joints(net))
    segment_of = _road_segments(mb, tok, lay)
    block_of = _road_blocks(mb, tok, net, lay, segment_of)
    mb.arclines, mb.connectivity = _lanes(mb, tok, net, lay)
    crossing_tokens = _crossings_and_walkways(mb, tok, lay, segment_of)
    _stop_lines(mb, tok, net, crossing_tokens, block_of)
    _carparks_and_dividers(mb, tok, lay, block_of, segment_of)
    return mb


def _road_segments(mb: _MapBuilder, tok: Tokens, lay) -> dict[str, str]:
    """The drivable area and the road segments; returns road segment id -> token."""
    L = mb.layers
    drivable_token = tok("drivable_area")
    parts = list(getattr(lay.drivable_area, "geoms", [lay.drivable_area]))
    L["drivable_area"].append(
        {
            "token": drivable_token,
            "polygon_tokens": [mb.polygon(f"da-{i}", p) for i, p in enumerate(parts)],
        }
    )
    segment_of: dict[str, str] = {}
    # Road segments tile the road as in the real map: an intersection is its junction's
    # area outside the roads, so its boundary runs along the road ends, where the lanes
    # end (get_next_roads finds a lane's next road by the nodes of its end edge).
    roads = shapely.union_all([poly for _, poly, is_int in lay.road_segments if not is_int])
    for sid, poly, is_int in lay.road_segments:
        if is_int:
            poly = poly.difference(roads)
        token = tok("road_segment", sid)
        segment_of[sid] = token
        L["road_segment"].append(
            {
                "token": token,
                "polygon_token": mb.polygon(sid, _largest(poly), joints=True),
                "is_intersection": bool(is_int),
                "drivable_area_token": drivable_token,
            }
        )
    return segment_of


def _road_blocks(
    mb: _MapBuilder, tok: Tokens, net: RoadNetwork, lay, segment_of: dict[str, str]
) -> dict[str, str]:
    """One road block per road, with its end edges; returns road id -> block token."""
    block_of: dict[str, str] = {}
    for rid, road in net.roads.items():
        poly = next(p for s, p, _ in lay.road_segments if s == rid)
        edges = [
            mb.line(f"block-edge-{rid}-{end}", _end_edge(road.centerline, road.half_width_m, end))[
                0
            ]
            for end in (0, -1)
        ]
        token = tok("road_block", rid)
        block_of[rid] = token
        mb.layers["road_block"].append(
            {
                "token": token,
                "polygon_token": mb.polygon(f"block-{rid}", _largest(poly), joints=True),
                "from_edge_line_token": edges[0],
                "to_edge_line_token": edges[1],
                "road_segment_token": segment_of[rid],
            }
        )
    return block_of


def _lanes(mb: _MapBuilder, tok: Tokens, net: RoadNetwork, lay) -> tuple[dict, dict]:
    """Lanes and lane connectors; returns their arcline paths and connectivity by token."""
    lane_token = {lid: tok("lane", lid) for lid in net.lanes}
    arclines: dict[str, list] = {}
    connectivity: dict[str, dict[str, list[str]]] = {}
    preds = net.predecessors()
    for lid, lane in net.lanes.items():
        poly = _largest(lay.lane_polygons[lid])
        token = lane_token[lid]
        if lane.is_connector:
            mb.layers["lane_connector"].append(
                {"token": token, "polygon_token": mb.polygon(f"lane-{lid}", poly)}
            )
        else:
            edge_lines = [
                mb.line(
                    f"lane-edge-{lid}-{end}", _end_edge(lane.centerline, lane.width_m / 2, end)
                )[0]
                for end in (0, -1)
            ]
            mb.layers["lane"].append(
                {
                    "token": token,
                    "polygon_token": mb.polygon(f"lane-{lid}", poly, joints=True),
                    "lane_type": "CAR",
                    "from_edge_line_token": edge_lines[0],
                    "to_edge_line_token": edge_lines[1],
                    "left_lane_divider_segments": [],
                    "right_lane_divider_segments": [],
                }
            )
        arclines[token] = _straight_arclines(lane.centerline)
        connectivity[token] = {
            "incoming": [lane_token[p] for p in preds[lid]],
            "outgoing": [lane_token[s] for s in net.successors[lid]],
        }
    return arclines, connectivity


def _crossings_and_walkways(
    mb: _MapBuilder, tok: Tokens, lay, segment_of: dict[str, str]
) -> dict[str, str]:
    """Pedestrian crossings and walkways; returns crossing id -> token."""
    crossing_tokens: dict[str, str] = {}
    for cid, poly, rid in lay.ped_crossings:
        token = tok("ped_crossing", cid)
        crossing_tokens[cid] = token
        mb.layers["ped_crossing"].append(
            {
                "token": token,
                "polygon_token": mb.polygon(cid, _largest(poly)),
                "road_segment_token": segment_of[rid],
            }
        )
    for i, poly in enumerate(lay.walkways):
        mb.layers["walkway"].append(
            {"token": tok("walkway", i), "polygon_token": mb.polygon(f"walk-{i}", poly)}
        )
    return crossing_tokens


def _stop_lines(
    mb: _MapBuilder,
    tok: Tokens,
    net: RoadNetwork,
    crossing_tokens: dict[str, str],
    block_of: dict[str, str],
) -> None:
    """Stop lines, each with its traffic light (at a signalled one) and crossing."""
    heads = {h.line_id: h for h in signal_heads(net)}
    for sid, stop in net.stop_lines.items():
        lights = []
        if stop.kind == "TRAFFIC_LIGHT":
            lights.append(_traffic_light(mb, tok, sid, stop, heads[sid], block_of))
        ped = [
            crossing_tokens[c]
            for c in crossing_tokens
            if c == f"ped-{stop.junction_id}-{stop.road_id}"
        ]
        mb.layers["stop_line"].append(
            {
                "token": tok("stop_line", sid),
                "polygon_token": mb.polygon(sid, stop.polygon),
                "stop_line_type": stop.kind,
                "ped_crossing_tokens": ped,
                "traffic_light_tokens": lights,
                "road_block_token": block_of[stop.road_id],
            }
        )


def _carparks_and_dividers(
    mb: _MapBuilder, tok: Tokens, lay, block_of: dict[str, str], segment_of: dict[str, str]
) -> None:
    """Car parks, road dividers and lane dividers."""
    L = mb.layers
    for i, (poly, orientation, rid) in enumerate(lay.carparks):
        L["carpark_area"].append(
            {
                "token": tok("carpark", i),
                "polygon_token": mb.polygon(f"park-{i}", poly),
                "orientation": float(orientation),
                "road_block_token": block_of[rid],
            }
        )
    for i, (line, rid) in enumerate(lay.road_dividers):
        L["road_divider"].append(
            {
                "token": tok("road_divider", i),
                "line_token": mb.line(f"rd-{i}", line.coords)[0],
                "road_segment_token": segment_of[rid],
            }
        )
    for i, line in enumerate(lay.lane_dividers):
        token, nodes = mb.line(f"ld-{i}", line.coords)
        L["lane_divider"].append(
            {
                "token": tok("lane_divider", i),
                "line_token": token,
                "lane_divider_segments": [
                    {"node_token": n, "segment_type": "DOUBLE_DASHED_WHITE"} for n in nodes
                ],
            }
        )


def _traffic_light(mb, tok, sid, stop, head: SignalHead, block_of) -> str:
    """The light at its head over the junction, facing the approaching traffic
    (:func:`nova_data.town.world.signals.signal_heads`: where the sensors see it)."""
    pos = np.array(head.center[:2])
    facing = np.array([math.cos(head.yaw_rad), math.sin(head.yaw_rad)])
    line_token, _ = mb.line(f"tl-{sid}", np.stack([pos, pos + 0.3 * facing]))
    pose = {
        "tx": float(pos[0]),
        "ty": float(pos[1]),
        "tz": head.center[2],
        "rx": 0.0,
        "ry": 0.0,
        "rz": head.yaw_rad,
    }
    items = [
        {
            "color": c,
            "shape": "CIRCLE",
            "rel_pos": {"tx": 0.0, "ty": 0.0, "tz": 0.3 * k, "rx": 0.0, "ry": 0.0, "rz": 0.0},
            "to_road_block_tokens": [],
        }
        for k, c in enumerate(("GREEN", "YELLOW", "RED"))
    ]
    token = tok("traffic_light", sid)
    mb.layers["traffic_light"].append(
        {
            "token": token,
            "line_token": line_token,
            "traffic_light_type": "VERTICAL",
            "from_road_block_token": block_of[stop.road_id],
            "items": items,
            "pose": pose,
        }
    )
    return token
