"""Waymo v1 ``Frame.map_features`` of a town, encoded with the protobuf wire format.

Field numbers (waymo_open_dataset map.proto): MapFeature id 1, lane 3, road_line 4,
road_edge 5, stop_sign 7, crosswalk 8; LaneCenter speed_limit_mph 1, type 2,
interpolating 3, polyline 8, entry_lanes 9, exit_lanes 10; RoadLine / RoadEdge type 1,
polyline 2; StopSign lane 1, position 2; Crosswalk polygon 1; MapPoint x 1, y 2, z 3.
Points are in the map frame: map point = world point + map_pose_offset.
"""

from __future__ import annotations

import numpy as np

from nova_data.formats.protobuf_wire import Message
from nova_data.town.world.town import Town

__all__ = ["ROAD_EDGE_BOUNDARY", "ROAD_LINE_TYPES", "map_feature_messages"]

LANE_SURFACE_STREET = 2
ROAD_LINE_TYPES = {"BROKEN_SINGLE_WHITE": 1, "SOLID_DOUBLE_YELLOW": 7}
ROAD_EDGE_BOUNDARY = 1
MPS_TO_MPH = 2.2369362920544


def _point(x: float, y: float, z: float = 0.0) -> Message:
    return Message().double(1, float(x)).double(2, float(y)).double(3, float(z))


def _polyline(msg: Message, field: int, coords, offset: np.ndarray) -> None:
    for x, y in np.asarray(coords)[:, :2]:
        msg.message(field, _point(x + offset[0], y + offset[1], offset[2]))


def map_feature_messages(town: Town, offset: np.ndarray) -> list[Message]:
    """MapFeature messages for ``town``; ``offset`` (3,) = map_pose_offset (map - world)."""
    net, lay = town.network, town.layout
    lane_ids = {lid: 100 + i for i, lid in enumerate(sorted(net.lanes))}
    preds = net.predecessors()
    features: list[Message] = []
    for lid in sorted(net.lanes):
        lane = net.lanes[lid]
        body = (
            Message()
            .double(1, town.config.speed_limit_mps * MPS_TO_MPH)
            .int(2, LANE_SURFACE_STREET)
        )
        body.bool(3, lane.is_connector)
        _polyline(body, 8, lane.centerline, offset)
        body.packed_ints(9, [lane_ids[p] for p in preds[lid]])
        body.packed_ints(10, [lane_ids[s] for s in net.successors[lid]])
        features.append(Message().int(1, lane_ids[lid]).message(3, body))
    next_id = 100 + len(lane_ids)
    lines = [(ln.coords, "SOLID_DOUBLE_YELLOW") for ln, _ in lay.road_dividers]
    lines += [(ln.coords, "BROKEN_SINGLE_WHITE") for ln in lay.lane_dividers]
    for coords, kind in lines:
        body = Message().int(1, ROAD_LINE_TYPES[kind])
        _polyline(body, 2, coords, offset)
        features.append(Message().int(1, next_id).message(4, body))
        next_id += 1
    parts = getattr(lay.drivable_area, "geoms", [lay.drivable_area])
    for poly in parts:
        for ring in [poly.exterior, *poly.interiors]:
            body = Message().int(1, ROAD_EDGE_BOUNDARY)
            _polyline(body, 2, ring.coords, offset)
            features.append(Message().int(1, next_id).message(5, body))
            next_id += 1
    for sid in sorted(net.stop_lines):
        stop = net.stop_lines[sid]
        if stop.kind != "STOP_SIGN":
            continue
        c = stop.polygon.centroid
        body = Message().packed_ints(1, [lane_ids[k] for k in sorted(stop.stop_s_m)])
        body.message(2, _point(c.x + offset[0], c.y + offset[1], offset[2]))
        features.append(Message().int(1, next_id).message(7, body))
        next_id += 1
    for _, poly, _ in lay.ped_crossings:
        body = Message()
        _polyline(body, 1, np.asarray(poly.exterior.coords)[:-1], offset)
        features.append(Message().int(1, next_id).message(8, body))
        next_id += 1
    return features
