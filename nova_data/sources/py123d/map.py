"""A py123d map file (one row per map object: ``object_id``, ``map_layer``, ``features``
msgpack, ``wkb`` geometry) as a :class:`~nova_data.log_objects.VectorMap`.

Raster layers (:data:`nova_data.features.map_raster.LAYER_SOURCES`) from py123d's layers:
``drivable_area`` <- GENERIC_DRIVABLE, ``lane`` <- LANE outlines (py123d keeps lanes and
nuScenes' lane connectors alike as lanes), ``road_divider`` <- ROAD_LINE of a yellow
type, ``lane_divider`` <- every other ROAD_LINE (py123d does not keep which nuScenes
layer a divider came from, so the raster's ``divider``, which draws both, is what
compares), ``ped_crossing`` <- CROSSWALK, ``walkway`` <- WALKWAY, ``carpark_area`` <-
CARPARK, ``stop_line`` <- STOP_ZONE, ``traffic_control`` <- STOP_ZONE of the traffic-light
and stop-sign types (py123d keeps no traffic-light layer), ``road_segment`` <- the
LANE_GROUP and INTERSECTION outlines.

Vector elements: lane centrelines (LANE ``centerline``, its successor / predecessor ids,
its left / right lane ids, the junction flag from its lane group's intersection),
dividers, ROAD_EDGE lines as road boundaries, crossings' and stop zones' closed outlines.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import shapely

from nova_data.errors import SourceError
from nova_data.log_objects import VectorMap
from nova_data.map_elements import MapElement, MapElements
from nova_data.sources.py123d.arrow import ModalityFile, decode_features

__all__ = ["MAP_LAYERS", "read_map"]

# py123d's MapLayer values.
MAP_LAYERS = {
    0: "LANE",
    1: "LANE_GROUP",
    2: "INTERSECTION",
    3: "CROSSWALK",
    4: "WALKWAY",
    5: "CARPARK",
    6: "GENERIC_DRIVABLE",
    7: "STOP_ZONE",
    8: "ROAD_EDGE",
    9: "ROAD_LINE",
    10: "SPEED_BUMP",
}
YELLOW_LINES = {2, 5, 6, 8, 10, 13}  # RoadLineType: the yellow paints
CONTROL_STOP_ZONES = {1, 2}  # StopZoneType TRAFFIC_LIGHT, STOP_SIGN
_POLYGON_LAYER = {
    "GENERIC_DRIVABLE": "drivable_area",
    "LANE": "lane",
    "CROSSWALK": "ped_crossing",
    "WALKWAY": "walkway",
    "CARPARK": "carpark_area",
    "STOP_ZONE": "stop_line",
    "LANE_GROUP": "road_segment",
    "INTERSECTION": "road_segment",
}


def _closed(coords) -> np.ndarray:
    pts = np.asarray(coords, np.float64)[:, :2]
    return pts if len(pts) and np.all(pts[0] == pts[-1]) else np.concatenate([pts, pts[:1]])


def read_map(path: Path, location: str) -> VectorMap:
    """The map at ``path``; SourceError names the file and the object that does not read."""
    f = ModalityFile(path, "map")
    ids = f.ints("object_id")
    layers = f.ints("map_layer")
    feats = f.column("features").to_pylist()
    wkbs = f.column("wkb").to_pylist()
    out: dict[str, list] = defaultdict(list)
    elements: list[MapElement] = []
    lanes: list[tuple[int, dict]] = []
    group_junction: dict[int, bool] = {}
    for oid, layer, blob, wkb in zip(ids.tolist(), layers.tolist(), feats, wkbs):
        name = MAP_LAYERS.get(layer)
        where = f"{path}: object {oid} ({name or layer})"
        if name is None:
            raise SourceError(f"{where}: not a py123d map layer")
        features = decode_features(blob, where) if blob else {}
        try:
            geom = shapely.from_wkb(wkb) if wkb else None
        except shapely.errors.GEOSException as exc:
            raise SourceError(f"{where}: geometry does not parse ({exc})") from None
        if name in _POLYGON_LAYER and geom is not None and not geom.is_empty:
            out[_POLYGON_LAYER[name]].append(geom)
        if name == "STOP_ZONE" and features.get("stop_zone_type") in CONTROL_STOP_ZONES:
            out["traffic_control"].append(geom)
        if name == "LANE":
            lanes.append((oid, features))
        elif name == "LANE_GROUP":
            group_junction[oid] = features.get("intersection_id") is not None
        elif name == "ROAD_LINE" and geom is not None:
            kind = (
                "road_divider" if features.get("road_line_type") in YELLOW_LINES else "lane_divider"
            )
            out[kind].append(geom)
            elements.append(MapElement(kind, f"line:{oid}", np.asarray(geom.coords)[:, :2]))
        elif name == "ROAD_EDGE" and geom is not None:
            elements.append(
                MapElement("road_boundary", f"edge:{oid}", np.asarray(geom.coords)[:, :2])
            )
        elif name in ("CROSSWALK", "STOP_ZONE") and geom is not None:
            kind = "ped_crossing" if name == "CROSSWALK" else "stop_line"
            elements.append(MapElement(kind, f"{kind}:{oid}", _closed(geom.exterior.coords)))
    for oid, features in lanes:
        line = features.get("centerline")
        if line is None or len(line) < 2:
            continue

        def ref(v):
            return None if v is None else str(v)

        elements.append(
            MapElement(
                "lane_centerline",
                str(oid),
                np.asarray(line, np.float64)[:, :2],
                successors=tuple(str(s) for s in features.get("successor_ids") or ()),
                predecessors=tuple(str(p) for p in features.get("predecessor_ids") or ()),
                left=ref(features.get("left_lane_id")),
                right=ref(features.get("right_lane_id")),
                junction=group_junction.get(features.get("lane_group_id"), False),
            )
        )
    names = (*set(_POLYGON_LAYER.values()), "road_divider", "lane_divider", "traffic_control")
    vmap_layers = {n: tuple(out.get(n, ())) for n in sorted(set(names))}
    return VectorMap(location, vmap_layers, MapElements.build(elements, str(path)))
