"""The elements of a nuScenes map expansion for the vector columns
(:class:`~nova_data.map_elements.MapElements`).

- lane_centerline: every lane and lane connector (connectors: through a junction), its
  centreline from its arcline paths
  (``arcline_path_3``, :mod:`nova_data.sources.nuscenes.arclines`), successors and
  predecessors from ``connectivity`` (outgoing / incoming, as the devkit's
  ``get_outgoing_lane_ids`` / ``get_incoming_lane_ids`` read them); nuScenes states no
  lane neighbours;
- lane_divider, road_divider: their lines;
- road_boundary: the rings of the road's outline: the union of the road_segment and lane
  polygons (the areas MapTR and VAD outline for their boundaries), each ring closed;
- ped_crossing, stop_line: their polygons' outlines, closed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from nova_data.map_elements import MapElement, MapElements
from nova_data.sources.nuscenes.arclines import lane_centerlines

__all__ = ["map_elements"]


def _closed(shell: list[tuple[float, float]]) -> np.ndarray:
    pts = np.asarray(shell, np.float64).reshape(-1, 2)
    return np.concatenate([pts, pts[:1]]) if len(pts) and np.any(pts[0] != pts[-1]) else pts


def _lanes(data: dict[str, Any]) -> list[MapElement]:
    arclines = data.get("arcline_path_3", {})
    links = data.get("connectivity", {})
    # A lane without a centreline in the expansion has none to give.
    records = [
        (layer, rec)
        for layer in ("lane", "lane_connector")
        for rec in data.get(layer, [])
        if arclines.get(rec["token"])
    ]
    lines = lane_centerlines([arclines[rec["token"]] for _, rec in records])
    out = []
    for (layer, rec), line in zip(records, lines):
        link = links.get(rec["token"], {})
        out.append(
            MapElement(
                "lane_centerline",
                rec["token"],
                line,
                successors=tuple(link.get("outgoing", ())),
                predecessors=tuple(link.get("incoming", ())),
                junction=layer == "lane_connector",
            )
        )
    return out


def _boundaries(areas: list) -> list[MapElement]:
    """The rings of the outline of the union of ``areas``, each an element."""
    if not areas:
        return []
    area = shapely.union_all(areas)
    rings = []
    for poly in getattr(area, "geoms", [area]):
        if poly.geom_type != "Polygon":
            continue
        rings += [poly.exterior, *poly.interiors]
    return [
        MapElement("road_boundary", f"road_outline:{k}", np.asarray(r.coords)[:, :2])
        for k, r in enumerate(rings)
    ]


def map_elements(
    data: dict[str, Any],
    polygons: dict[str, tuple[list, list]],
    lines: dict[str, list],
    road_areas: list,
    where: str,
) -> MapElements:
    """The elements of a parsed expansion document: ``polygons`` (token -> (shell, holes)
    coordinates) and ``lines`` (token -> coordinates) as the parse resolved them, and the
    road_segment and lane polygons whose outline is the road boundary."""
    elements = _lanes(data)
    for layer in ("lane_divider", "road_divider"):
        for rec in data.get(layer, []):
            pts = lines.get(rec["line_token"], [])
            if len(pts) >= 2:
                elements.append(MapElement(layer, rec["token"], pts))
    elements += _boundaries(road_areas)
    for layer in ("ped_crossing", "stop_line"):
        for rec in data.get(layer, []):
            shell = polygons.get(rec.get("polygon_token"), ([], []))[0]
            if len(shell) >= 3:
                elements.append(MapElement(layer, rec["token"], _closed(shell)))
    return MapElements.build(elements, where)
