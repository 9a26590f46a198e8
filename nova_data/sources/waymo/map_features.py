"""Waymo v1 map features (TFRecord ``Frame.map_features``) to a :class:`VectorMap`.

Field numbers follow waymo_open_dataset's dataset.proto / map.proto (see town/export/waymo_map.py).
Map points are in the map frame: world = map point - map_pose_offset.

Layer mapping (Waymo has polylines, nuScenes-style layers are areas):
- lane centre lines -> ``lane`` (buffered by half of ``LANE_WIDTH_M``); drivable area =
  the faces enclosed by road edges that contain a lane, else the union of lane areas;
- road lines: yellow types -> ``road_divider``, white types -> ``lane_divider``;
- crosswalks -> ``ped_crossing``; driveways -> ``carpark_area``; speed bumps -> their own
  ``speed_bump`` layer (no raster layer draws it by default);
- stop signs -> ``traffic_control`` (1 m discs). Waymo has no stop lines: ``stop_line`` is empty.

The vector elements (``VectorMap.elements``, the ``map_vec_*`` columns) are the features'
own points: lanes as lane centrelines (exit / entry lanes as successors / predecessors,
the first left / right neighbour listed as the neighbours, ``interpolating`` lanes as
through a junction), road lines as road or lane
dividers (yellow or not, as the layers), road edges as road boundaries, crosswalks as
pedestrian crossings (closed), stop signs as points; speed bumps and driveways have no
vector class.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from nova_data.errors import SourceError
from nova_data.formats.protobuf_wire import double_field, packed_varints
from nova_data.formats.protobuf_wire import fields_by_number as _fields
from nova_data.formats.tfrecord import read_records
from nova_data.log_objects import VectorMap
from nova_data.map_elements import MapElement, MapElements

__all__ = ["LANE_WIDTH_M", "read_map"]

LANE_WIDTH_M = 3.5
YELLOW = {4, 5, 6, 7, 8}


# What the fields used are (waymo_open_dataset's map.proto, dataset.proto), checked by
# fields_by_number: a file of another kind is refused before it is read as a map.
MAP_POINT = {1: "double", 2: "double", 3: "double"}
FRAME_MAP = {10: "message", 11: "message"}
MAP_FEATURE = {1: "int", 3: "message", 4: "message", 5: "message", 7: "message"}
MAP_FEATURE.update({8: "message", 9: "message", 10: "message"})
LANE = {3: "int", 8: "message", 9: "ints", 10: "ints", 11: "message", 12: "message"}
LANE_NEIGHBOR = {1: "int"}
ROAD_LINE = {1: "int", 2: "message"}
STOP_SIGN = {2: "message"}
POLYGON = {1: "message"}


def _point(data, where: str) -> tuple[float, float]:
    f = _fields(data, where, MAP_POINT)
    return double_field(f, 1), double_field(f, 2)


def _polyline(values, offset, where) -> np.ndarray:
    return np.array([_point(v, where) for v in values]) - offset[:2]


def read_map(path: Path, segment: str) -> VectorMap | None:
    """The segment's vector map, or None when no frame carries map features."""
    offset, features = None, None
    for k, record in enumerate(read_records(path)):
        f = _fields(record, f"{path}#{k}", FRAME_MAP)
        if 11 in f and offset is None:
            o = _fields(f[11][0], f"{path}#{k} map_pose_offset", MAP_POINT)
            offset = np.array([double_field(o, i) for i in (1, 2, 3)])
        if 10 in f:
            features = f[10]
            break
    if features is None:
        return None
    if offset is None:
        raise SourceError(f"{path}: segment {segment} has map features but no map_pose_offset")
    parsed = _Parsed()
    for i, feat in enumerate(features):
        _feature(parsed, feat, offset, f"{path} map feature {i}", i)
    lane_areas = [ln.buffer(LANE_WIDTH_M / 2, cap_style="flat") for ln in parsed.lanes]
    drivable = _drivable(parsed.edges, parsed.lanes, lane_areas)
    layers = {
        "drivable_area": tuple(getattr(drivable, "geoms", [drivable]))
        if not drivable.is_empty
        else (),
        "lane": tuple(lane_areas),
        "road_divider": tuple(ln for ln, y in parsed.dividers if y),
        "lane_divider": tuple(ln for ln, y in parsed.dividers if not y),
        "ped_crossing": tuple(parsed.crossings),
        "carpark_area": tuple(parsed.driveways),
        "speed_bump": tuple(parsed.bumps),
        "traffic_control": tuple(parsed.stops),
        "stop_line": (),
        "walkway": (),
    }
    elements = MapElements.build(parsed.elements, f"{path} map features")
    return VectorMap(segment, layers, elements)


class _Parsed:
    """The map features read so far: the layers' geometry and the vector elements."""

    def __init__(self) -> None:
        self.lanes, self.dividers, self.edges, self.crossings = [], [], [], []
        self.driveways, self.bumps, self.stops = [], [], []
        self.elements: list[MapElement] = []


def _ints(values: list, where: str) -> list[int]:
    """A repeated int64 field's values, packed or not."""
    out = []
    for v in values:
        out += [v] if isinstance(v, int) else packed_varints(v, where)
    return out


def _neighbour(values: list, where: str) -> str | None:
    """The first LaneNeighbor's feature id (None: no neighbour listed)."""
    for v in values:
        body = _fields(v, f"{where} neighbour", LANE_NEIGHBOR)
        if 1 in body:
            return str(body[1][0])
    return None


def _feature(out: _Parsed, feat, offset: np.ndarray, where: str, position: int) -> None:
    """One MapFeature into ``out``'s layers and elements (its id: field 1, else its
    position in the frame's list)."""
    f = _fields(feat, where, MAP_FEATURE)
    fid = str(f[1][0]) if 1 in f else f"#{position}"
    if 3 in f:
        lane = _fields(f[3][0], where, LANE)
        pts = _polyline(lane.get(8, []), offset, where)
        if len(pts) >= 2:
            out.lanes.append(shapely.LineString(pts))
            out.elements.append(
                MapElement(
                    "lane_centerline",
                    fid,
                    pts,
                    successors=[str(v) for v in _ints(lane.get(10, []), where)],
                    predecessors=[str(v) for v in _ints(lane.get(9, []), where)],
                    left=_neighbour(lane.get(11, []), where),
                    right=_neighbour(lane.get(12, []), where),
                    junction=bool(lane.get(3, [0])[0]),  # interpolating: a lane in a junction
                )
            )
    elif 4 in f or 5 in f:
        body = _fields((f.get(4) or f.get(5))[0], where, ROAD_LINE)
        kind = body[1][0] if 1 in body else 0
        pts = _polyline(body.get(2, []), offset, where)
        if len(pts) < 2:
            return
        if 4 in f:
            out.dividers.append((shapely.LineString(pts), kind in YELLOW))
            out.elements.append(
                MapElement("road_divider" if kind in YELLOW else "lane_divider", fid, pts)
            )
        else:
            out.edges.append(shapely.LineString(pts))
            out.elements.append(MapElement("road_boundary", fid, pts))
    elif 7 in f:
        body = _fields(f[7][0], where, STOP_SIGN)
        if 2 in body:
            x, y = _point(body[2][0], where)
            xy = (x - offset[0], y - offset[1])
            out.stops.append(shapely.Point(*xy).buffer(1.0))
            out.elements.append(MapElement("stop_sign", fid, np.array([xy])))
    elif 8 in f or 9 in f or 10 in f:
        number = 8 if 8 in f else 9 if 9 in f else 10
        body = _fields(f[number][0], where, POLYGON)
        pts = _polyline(body.get(1, []), offset, where)
        if len(pts) >= 3:
            poly = shapely.make_valid(shapely.Polygon(pts))
            {8: out.crossings, 9: out.bumps, 10: out.driveways}[number].append(poly)
            if number == 8:
                out.elements.append(MapElement("ped_crossing", fid, np.vstack([pts, pts[:1]])))


def _drivable(edges, lanes, lane_areas):
    if edges:
        faces = list(shapely.polygonize(edges).geoms)
        keep = [
            face
            for face in faces
            if any(face.contains(ln.interpolate(0.5, normalized=True)) for ln in lanes)
        ]
        if keep:
            return shapely.union_all(keep)
    return shapely.union_all(lane_areas) if lane_areas else shapely.Polygon()
