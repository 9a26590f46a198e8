"""Map layers of the town: drivable area, lanes, markings, crosswalks, walkways, buildings.

Turns a :class:`RoadNetwork` into shapely geometry per layer (world frame, metres) plus the
static obstacles (buildings, parked cars). These layers are what the nuScenes map
expansion and Waymo map features are written from, what the camera texture is painted
from, and what the closed-loop checks (off drivable area) test against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.ops
from numpy.typing import NDArray

from nova_data.town.world.boxes import footprint_polygon
from nova_data.town.world.network import CROSSWALK_DEPTH_M, RoadNetwork
from nova_data.town.world.polyline import arc_lengths, heading_at, offset_polyline, point_at

__all__ = ["CAR_SIZE_LWH", "PED_SIZE_LWH", "StaticBox", "TownLayout", "build_layout"]

CAR_SIZE_LWH = (4.5, 1.9, 1.6)
PED_SIZE_LWH = (0.6, 0.6, 1.75)
WALKWAY_WIDTH_M = 3.0


@dataclass(frozen=True)
class StaticBox:
    """An upright box that never moves: centre (x, y, z) m, size (l, w, h) m, yaw rad."""

    box_id: str
    kind: str  # building | parked_car
    center: tuple[float, float, float]
    size_lwh: tuple[float, float, float]
    yaw_rad: float


@dataclass
class TownLayout:
    """Per-layer geometry. Polygon layers hold shapely Polygons, line layers LineStrings."""

    drivable_area: shapely.Geometry
    road_segments: list[tuple[str, shapely.Polygon, bool]]  # (id, polygon, is_intersection)
    lane_polygons: dict[str, shapely.Polygon]
    ped_crossings: list[tuple[str, shapely.Polygon, str]]  # (id, polygon, road id)
    walkways: list[shapely.Polygon]
    carparks: list[tuple[shapely.Polygon, float, str]]  # (polygon, orientation rad, road id)
    road_dividers: list[tuple[shapely.LineString, str]]
    lane_dividers: list[shapely.LineString]
    buildings: list[StaticBox]
    parked_cars: list[StaticBox]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return tuple(self.drivable_area.buffer(40.0).bounds)


def _road_polygon(center: NDArray[np.float64], left_m: float, right_m: float) -> shapely.Polygon:
    left = offset_polyline(center, left_m)
    right = offset_polyline(center, -right_m)
    return shapely.Polygon(np.concatenate([left, right[::-1]])).buffer(0)


def build_layout(rng: np.random.Generator, net: RoadNetwork, parked_per_road: float) -> TownLayout:
    road_segments, lane_polys = [], {}
    ped_crossings, road_dividers, lane_dividers, carparks, parked = [], [], [], [], []
    road_polys = []
    for rid, road in net.roads.items():
        hw = road.half_width_m
        poly = _road_polygon(road.centerline, hw, hw)
        road_polys.append(poly)
        road_segments.append((rid, poly, False))
        for lane_id in road.lanes_ab + road.lanes_ba:
            lane = net.lanes[lane_id]
            lane_polys[lane_id] = _road_polygon(lane.centerline, lane.width_m / 2, lane.width_m / 2)
        road_dividers.append((shapely.LineString(road.centerline), rid))
        for i in range(1, road.lanes_per_direction):
            for sign in (1.0, -1.0):
                off = sign * i * road.lane_width_m
                lane_dividers.append(shapely.LineString(offset_polyline(road.centerline, off)))
        length = float(arc_lengths(road.centerline)[-1])
        for end_s, jid in ((0.0, road.node_a), (length - CROSSWALK_DEPTH_M, road.node_b)):
            if net.junctions[jid].degree < 3:
                continue
            seg = shapely.ops.substring(
                shapely.LineString(road.centerline), end_s, end_s + CROSSWALK_DEPTH_M
            )
            ped_crossings.append((f"ped-{jid}-{rid}", seg.buffer(hw, cap_style="flat"), rid))
        carparks_r, parked_r = _parking(rng, road, length, parked_per_road, net.drive_on_left)
        carparks += carparks_r
        parked += parked_r
    for lane_id, lane in net.lanes.items():
        if lane.is_connector:
            lane_polys[lane_id] = shapely.LineString(lane.centerline).buffer(
                lane.width_m / 2, cap_style="flat"
            )
    junction_polys = []
    for jid, junction in net.junctions.items():
        junction_polys.append(junction.polygon)
        road_segments.append((f"junction-{jid}", junction.polygon, True))
    drivable = shapely.union_all(road_polys + junction_polys)
    walkways = _walkways(net, drivable)
    buildings = _buildings(rng, net, drivable, walkways)
    return TownLayout(
        drivable,
        road_segments,
        lane_polys,
        ped_crossings,
        walkways,
        carparks,
        road_dividers,
        lane_dividers,
        buildings,
        parked,
    )


def _parking(rng, road, length, per_road, drive_on_left):
    """Parked cars on the kerb-side shoulder, and the carpark strip around each group."""
    carparks, parked = [], []
    count = rng.poisson(per_road)
    if count == 0 or length < 50:
        return carparks, parked
    kerb = road.lanes_per_direction * road.lane_width_m + road.shoulder_m / 2
    for k in range(count):
        s = rng.uniform(20.0, length - 20.0)
        # Either side of the road: the kerb of the a->b direction or of the b->a one.
        base = 1.0 if drive_on_left else -1.0  # side of the a->b lanes
        side = base if rng.random() < 0.5 else -base
        centre = offset_polyline(road.centerline, side * kerb)
        xy = point_at(centre, s)
        # Parked cars face the traffic of the lane beside them.
        yaw = float(heading_at(centre, s)) + (0.0 if side == base else math.pi)
        box = StaticBox(
            f"parked-{road.road_id}-{k}",
            "parked_car",
            (float(xy[0]), float(xy[1]), CAR_SIZE_LWH[2] / 2),
            CAR_SIZE_LWH,
            yaw,
        )
        if any(math.dist(box.center[:2], p.center[:2]) < 6.0 for p in parked):
            continue
        parked.append(box)
        seg = shapely.ops.substring(shapely.LineString(centre), s - 3.5, s + 3.5)
        carparks.append((seg.buffer(road.shoulder_m / 2, cap_style="flat"), yaw, road.road_id))
    return carparks, parked


def _walkways(net: RoadNetwork, drivable) -> list[shapely.Polygon]:
    strips = []
    for road in net.roads.values():
        hw = road.half_width_m
        for sign in (1.0, -1.0):
            inner = offset_polyline(road.centerline, sign * hw)
            outer = offset_polyline(road.centerline, sign * (hw + WALKWAY_WIDTH_M))
            strips.append(shapely.Polygon(np.concatenate([inner, outer[::-1]])).buffer(0))
    merged = shapely.union_all(strips).difference(drivable)
    parts = merged.geoms if hasattr(merged, "geoms") else [merged]
    return [p for p in parts if p.area > 1.0]


def _buildings(rng, net, drivable, walkways) -> list[StaticBox]:
    keep_out = shapely.union_all([drivable, *walkways]).buffer(1.5)
    placed: list[shapely.Polygon] = []
    boxes = []
    for road in net.roads.values():
        length = float(arc_lengths(road.centerline)[-1])
        for sign in (1.0, -1.0):
            s = rng.uniform(0.0, 8.0)
            while s < length:
                size_l = rng.uniform(10.0, 24.0)
                depth = rng.uniform(8.0, 16.0)
                off = sign * (road.half_width_m + WALKWAY_WIDTH_M + 2.0 + depth / 2)
                line = offset_polyline(road.centerline, off)
                xy = point_at(line, s + size_l / 2)
                yaw = float(heading_at(line, s + size_l / 2))
                poly = footprint_polygon(xy, yaw, size_l, depth)
                if not poly.intersects(keep_out) and not any(poly.intersects(p) for p in placed):
                    placed.append(poly)
                    height = rng.uniform(6.0, 22.0)
                    boxes.append(
                        StaticBox(
                            f"building-{len(boxes)}",
                            "building",
                            (float(xy[0]), float(xy[1]), height / 2),
                            (size_l, depth, height),
                            yaw,
                        )
                    )
                s += size_l + rng.uniform(2.0, 10.0)
    return boxes
