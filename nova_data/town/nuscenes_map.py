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

from nova_data.town.network import RoadNetwork
from nova_data.town.polyline import heading_at
from nova_data.town.signals import SignalHead, signal_heads
from nova_data.town.tokens import Tokens
from nova_data.town.world import Town

__all__ = ["MAP_VERSION", "build_map_expansion"]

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


class _MapBuilder:
    def __init__(self, tokens: Tokens) -> None:
        self.tok = tokens
        self.layers: dict[str, list[dict[str, Any]]] = {name: [] for name in _LIST_LAYERS}
        self._n = 0

    def _node(self, x: float, y: float) -> str:
        self._n += 1
        token = self.tok("node", self._n)
        self.layers["node"].append(
            {"token": token, "x": round(float(x), 4), "y": round(float(y), 4)}
        )
        return token

    def polygon(self, key: str, poly: shapely.Polygon) -> str:
        ext = np.asarray(poly.exterior.coords)[:-1]
        token = self.tok("polygon", key)
        holes = [
            {"node_tokens": [self._node(*p) for p in np.asarray(r.coords)[:-1]]}
            for r in poly.interiors
        ]
        self.layers["polygon"].append(
            {"token": token, "exterior_node_tokens": [self._node(*p) for p in ext], "holes": holes}
        )
        return token

    def line(self, key: str, coords) -> tuple[str, list[str]]:
        token = self.tok("line", key)
        nodes = [self._node(*p) for p in np.asarray(coords)]
        self.layers["line"].append({"token": token, "node_tokens": nodes})
        return token, nodes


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


def build_map_expansion(town: Town) -> dict[str, Any]:
    """The map expansion JSON (as a dict) for ``town``, under its configured location."""
    net: RoadNetwork = town.network
    lay = town.layout
    tok = Tokens(f"map/{town.seed}/{town.config.location}")
    mb = _MapBuilder(tok)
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
    for sid, poly, is_int in lay.road_segments:
        token = tok("road_segment", sid)
        segment_of[sid] = token
        L["road_segment"].append(
            {
                "token": token,
                "polygon_token": mb.polygon(sid, _largest(poly)),
                "is_intersection": bool(is_int),
                "drivable_area_token": drivable_token,
            }
        )
    block_of: dict[str, str] = {}
    for rid, road in net.roads.items():
        poly = next(p for s, p, _ in lay.road_segments if s == rid)
        hw = road.half_width_m
        edges = []
        for end in (0, -1):
            h = float(heading_at(road.centerline, 0.0 if end == 0 else 1e9))
            n = np.array([-math.sin(h), math.cos(h)])
            c = road.centerline[end]
            edges.append(mb.line(f"block-edge-{rid}-{end}", np.stack([c + hw * n, c - hw * n]))[0])
        token = tok("road_block", rid)
        block_of[rid] = token
        L["road_block"].append(
            {
                "token": token,
                "polygon_token": mb.polygon(f"block-{rid}", _largest(poly)),
                "from_edge_line_token": edges[0],
                "to_edge_line_token": edges[1],
                "road_segment_token": segment_of[rid],
            }
        )
    lane_token = {lid: tok("lane", lid) for lid in net.lanes}
    arclines: dict[str, list] = {}
    connectivity: dict[str, dict[str, list[str]]] = {}
    preds = net.predecessors()
    for lid, lane in net.lanes.items():
        poly = _largest(lay.lane_polygons[lid])
        token = lane_token[lid]
        if lane.is_connector:
            L["lane_connector"].append(
                {"token": token, "polygon_token": mb.polygon(f"lane-{lid}", poly)}
            )
        else:
            edge_lines = []
            for end in (0, -1):
                h = float(heading_at(lane.centerline, 0.0 if end == 0 else 1e9))
                n = np.array([-math.sin(h), math.cos(h)]) * lane.width_m / 2
                c = lane.centerline[end]
                edge_lines.append(mb.line(f"lane-edge-{lid}-{end}", np.stack([c + n, c - n]))[0])
            L["lane"].append(
                {
                    "token": token,
                    "polygon_token": mb.polygon(f"lane-{lid}", poly),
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
    crossing_tokens: dict[str, str] = {}
    for cid, poly, rid in lay.ped_crossings:
        token = tok("ped_crossing", cid)
        crossing_tokens[cid] = token
        L["ped_crossing"].append(
            {
                "token": token,
                "polygon_token": mb.polygon(cid, _largest(poly)),
                "road_segment_token": segment_of[rid],
            }
        )
    for i, poly in enumerate(lay.walkways):
        L["walkway"].append(
            {"token": tok("walkway", i), "polygon_token": mb.polygon(f"walk-{i}", poly)}
        )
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
        L["stop_line"].append(
            {
                "token": tok("stop_line", sid),
                "polygon_token": mb.polygon(sid, stop.polygon),
                "stop_line_type": stop.kind,
                "ped_crossing_tokens": ped,
                "traffic_light_tokens": lights,
                "road_block_token": block_of[stop.road_id],
            }
        )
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
    return {
        "version": MAP_VERSION,
        "canvas_edge": list(town.config.spec.canvas_edge_m),
        **L,
        "arcline_path_3": arclines,
        "connectivity": connectivity,
    }


def _traffic_light(mb, tok, sid, stop, head: SignalHead, block_of) -> str:
    """The light at its head over the junction, facing the approaching traffic
    (:func:`nova_data.town.signals.signal_heads`: where the sensors see it)."""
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
