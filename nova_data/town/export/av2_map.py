"""A town's map as an Argoverse 2 log map archive (``log_map_archive_*.json``) and ground
height surface (``*_ground_height_surface____<CITY>.npy`` with ``*___img_Sim2_city.json``).

- every lane and junction connector -> a lane segment: its boundaries the centreline
  offset half a lane each way, ``is_intersection`` for connectors, successors and
  predecessors as the town's, neighbours the adjacent lanes of the road whichever way they
  run (as AV2 lists them), mark types from the town's paint: the road's centre line
  ``DOUBLE_SOLID_YELLOW``, lane dividers ``DASHED_WHITE``, the kerb side ``SOLID_WHITE``,
  connectors ``NONE``;
- the drivable area -> drivable areas: AV2's have no holes, so the town's (with the
  blocks as holes) is cut into hole-free pieces along lines through each hole;
- pedestrian crossings -> ``edge1`` / ``edge2``, the two long sides of the crossing's
  rectangle, pointing the same way;
- the ground: flat (z = 0) within 5 m of the drivable area at 0.3 m, NaN elsewhere.

Coordinates are the town's world frame (the city frame), rounded to 1 cm as AV2's are.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import shapely
import shapely.ops

from nova_data.town.world.polyline import offset_polyline
from nova_data.town.world.town import Town

__all__ = ["GROUND_RESOLUTION_M", "hole_free", "map_archive", "write_ground_height"]

GROUND_RESOLUTION_M = 0.3
GROUND_BAND_M = 5.0


def _points(coords) -> list[dict[str, float]]:
    return [{"x": round(float(x), 2), "y": round(float(y), 2), "z": 0.0} for x, y in coords]


def hole_free(poly: shapely.Polygon) -> list[shapely.Polygon]:
    """``poly`` cut into polygons without holes: each cut a vertical line through a point
    inside a hole, so every hole opens into the outline of the pieces beside it."""
    if not poly.interiors:
        return [poly]
    x = shapely.Polygon(poly.interiors[0]).representative_point().x
    _, y0, _, y1 = poly.bounds
    cut = shapely.LineString([(x, y0 - 1.0), (x, y1 + 1.0)])
    out: list[shapely.Polygon] = []
    for piece in shapely.ops.split(poly, cut).geoms:
        out += hole_free(piece)
    return out


def _lane_sides(town: Town) -> dict[str, dict]:
    """lane id -> its marks and neighbours ("left"/"right": (mark, neighbour id or None))."""
    net = town.network
    centre, kerb = ("right", "left") if net.drive_on_left else ("left", "right")
    sides: dict[str, dict] = {}
    for road in net.roads.values():
        for same, other in ((road.lanes_ab, road.lanes_ba), (road.lanes_ba, road.lanes_ab)):
            for i, lane_id in enumerate(same):
                inner = same[i - 1] if i > 0 else other[0]
                outer = same[i + 1] if i + 1 < len(same) else None
                sides[lane_id] = {
                    centre: ("DASHED_WHITE" if i > 0 else "DOUBLE_SOLID_YELLOW", inner),
                    kerb: ("DASHED_WHITE" if outer else "SOLID_WHITE", outer),
                }
    return sides


def map_archive(town: Town) -> dict:
    """The town's map as an AV2 log map archive (the JSON document)."""
    net = town.network
    ids = {lid: 1000 + i for i, lid in enumerate(sorted(net.lanes))}
    preds = net.predecessors()
    sides = _lane_sides(town)
    lanes = {}
    for lid in sorted(net.lanes):
        lane = net.lanes[lid]
        side = sides.get(lid, {"left": ("NONE", None), "right": ("NONE", None)})
        seg = {
            "id": ids[lid],
            "is_intersection": bool(lane.is_connector),
            "lane_type": "VEHICLE",
            "left_lane_boundary": _points(offset_polyline(lane.centerline, lane.width_m / 2)),
            "right_lane_boundary": _points(offset_polyline(lane.centerline, -lane.width_m / 2)),
            "left_lane_mark_type": side["left"][0],
            "right_lane_mark_type": side["right"][0],
            "successors": [ids[s] for s in net.successors[lid]],
            "predecessors": [ids[p] for p in preds[lid]],
            "left_neighbor_id": None if side["left"][1] is None else ids[side["left"][1]],
            "right_neighbor_id": None if side["right"][1] is None else ids[side["right"][1]],
        }
        lanes[str(ids[lid])] = seg
    areas = {}
    drivable = town.layout.drivable_area
    for poly in getattr(drivable, "geoms", [drivable]):
        for piece in hole_free(poly):
            k = 100 + len(areas)
            areas[str(k)] = {"id": k, "area_boundary": _points(piece.exterior.coords)}
    crossings = {}
    for _, poly, _ in town.layout.ped_crossings:
        c = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)[:4]
        # The rectangle's two long sides, both from the same end of the crossing.
        a, b = (0, 1) if np.linalg.norm(c[1] - c[0]) >= np.linalg.norm(c[2] - c[1]) else (1, 2)
        edge1, edge2 = [c[a], c[b]], [c[(a + 3) % 4], c[(b + 1) % 4]]
        k = 10 + len(crossings)
        crossings[str(k)] = {"id": k, "edge1": _points(edge1), "edge2": _points(edge2)}
    return {"lane_segments": lanes, "drivable_areas": areas, "pedestrian_crossings": crossings}


def write_ground_height(town: Town, map_dir: Path, log_id: str, city: str) -> None:
    """The flat ground surface and its ``array_Sim2_city`` (s = 1 / 0.3, R = I,
    t = minus the array's origin), as AV2's map folder has them."""
    band = town.layout.drivable_area.buffer(GROUND_BAND_M)
    xmin, ymin, xmax, ymax = band.bounds
    cols = int(np.ceil((xmax - xmin) / GROUND_RESOLUTION_M))
    rows = int(np.ceil((ymax - ymin) / GROUND_RESOLUTION_M))
    xs = xmin + (np.arange(cols) + 0.5) * GROUND_RESOLUTION_M
    ys = ymin + (np.arange(rows) + 0.5) * GROUND_RESOLUTION_M
    gx, gy = np.meshgrid(xs, ys)
    inside = shapely.contains_xy(band, gx, gy)
    height = np.where(inside, 0.0, np.nan).astype(np.float16)
    np.save(map_dir / f"{log_id}_ground_height_surface____{city}.npy", height)
    sim2 = {"R": [1.0, 0.0, 0.0, 1.0], "t": [-xmin, -ymin], "s": 1.0 / GROUND_RESOLUTION_M}
    (map_dir / f"{log_id}___img_Sim2_city.json").write_text(json.dumps(sim2))
