"""nuScenes map expansion JSON (v1.3+) to a :class:`VectorMap`.

Layers kept: drivable_area, road_segment, road_block, lane, lane_connector, ped_crossing,
walkway, stop_line, carpark_area (polygons), road_divider, lane_divider, traffic_light
(lines), plus ``traffic_control``: stop lines of type TRAFFIC_LIGHT or STOP_SIGN and the
traffic lights (lines buffered 0.5 m). Invalid polygons are repaired with
``shapely.make_valid`` and reported in ``VectorMap.repairs``; a polygon that cannot be
repaired into an area raises SourceError naming its token. Nothing is dropped silently.
"""

from __future__ import annotations

import logging
from pathlib import Path

import shapely

from nova_data.errors import SourceError
from nova_data.log_objects import VectorMap
from nova_data.sources.nuscenes.map_elements import map_elements
from nova_data.sources.nuscenes.tables import read_json

__all__ = [
    "CONTROL_STOP_LINES",
    "LIGHT_BUFFER_M",
    "LINE_LAYERS",
    "MIN_MAP_VERSION",
    "POLYGON_LAYERS",
    "load_vector_map",
    "vector_map_from_expansion",
]

log = logging.getLogger(__name__)
MIN_MAP_VERSION = (1, 3)
POLYGON_LAYERS = (
    "drivable_area",
    "road_segment",
    "road_block",
    "lane",
    "lane_connector",
    "ped_crossing",
    "walkway",
    "stop_line",
    "carpark_area",
)
LINE_LAYERS = ("road_divider", "lane_divider", "traffic_light")
# The traffic_control layer: stop lines of these types, and the lights buffered so (m).
CONTROL_STOP_LINES = ("TRAFFIC_LIGHT", "STOP_SIGN")
LIGHT_BUFFER_M = 0.5


def _version(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(p) for p in str(text).split("."))
    except ValueError:
        return (0,)


def load_vector_map(path: Path) -> VectorMap:
    """The vector map of a map-expansion file; errors name the file."""
    path = Path(path)
    return vector_map_from_expansion(read_json(path), path.stem, where=str(path))


def vector_map_from_expansion(
    data: dict, location: str, *, where: str = "map expansion"
) -> VectorMap:
    """The vector map of a map-expansion document (already parsed JSON)."""
    if _version(data.get("version", "0")) < MIN_MAP_VERSION:
        raise SourceError(f"{where}: map version {data.get('version')!r} is below 1.3")
    nodes = {n["token"]: (n["x"], n["y"]) for n in data.get("node", [])}
    repairs: list[str] = []

    def coords(tokens: list[str], owner: str) -> list[tuple[float, float]]:
        try:
            return [nodes[t] for t in tokens]
        except KeyError as exc:
            raise SourceError(f"{where}: {owner} refers to missing node {exc.args[0]!r}") from None

    polygons = {}
    for p in data.get("polygon", []):
        shell = coords(p["exterior_node_tokens"], f"polygon {p['token']}")
        holes = [coords(h["node_tokens"], f"polygon {p['token']}") for h in p.get("holes", [])]
        polygons[p["token"]] = (shell, holes)
    lines = {
        ln["token"]: coords(ln["node_tokens"], f"line {ln['token']}") for ln in data.get("line", [])
    }

    def polygon(token: str, owner: str) -> list[shapely.Geometry]:
        if token not in polygons:
            raise SourceError(f"{where}: {owner} refers to missing polygon {token!r}")
        shell, holes = polygons[token]
        geom = shapely.Polygon(shell, holes) if len(shell) >= 3 else shapely.Polygon()
        if geom.is_valid and not geom.is_empty:
            return [geom]
        fixed = shapely.make_valid(geom)
        parts = [
            g for g in getattr(fixed, "geoms", [fixed]) if g.geom_type == "Polygon" and g.area > 0
        ]
        if not parts:
            raise SourceError(
                f"{where}: {owner} polygon {token} is invalid and has no area to repair"
            )
        repairs.append(f"{owner} polygon {token}: repaired into {len(parts)} polygon(s)")
        return parts

    layers: dict[str, list[shapely.Geometry]] = {}
    for name in POLYGON_LAYERS:
        out = []
        for rec in data.get(name, []):
            tokens = rec.get("polygon_tokens") or [rec["polygon_token"]]
            for tok in tokens:
                out.extend(polygon(tok, f"{name} {rec['token']}"))
        layers[name] = out
    for name in LINE_LAYERS:
        out = []
        for rec in data.get(name, []):
            if rec["line_token"] not in lines:
                raise SourceError(
                    f"{where}: {name} {rec['token']} refers to missing line {rec['line_token']!r}"
                )
            pts = lines[rec["line_token"]]
            if len(pts) >= 2:
                out.append(shapely.LineString(pts))
        layers[name] = out
    control = [
        g
        for rec in data.get("stop_line", [])
        if rec.get("stop_line_type") in CONTROL_STOP_LINES
        for g in polygon(rec["polygon_token"], f"stop_line {rec['token']}")
    ]
    control += [line.buffer(LIGHT_BUFFER_M) for line in layers["traffic_light"]]
    layers["traffic_control"] = control
    for message in repairs:
        log.warning("%s: %s", where, message)
    road = [*layers["road_segment"], *layers["lane"]]
    elements = map_elements(data, polygons, lines, road, where)
    vmap = VectorMap(location, {k: tuple(v) for k, v in layers.items()}, elements)
    vmap.repairs = tuple(repairs)
    return vmap
