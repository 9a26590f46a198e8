"""A log's map archive (``map/log_map_archive_*.json``) as a
:class:`~nova_data.log_objects.VectorMap`: the raster's layers and the vector elements, in
the city frame (m).

- lane segments -> ``lane`` polygons (left boundary, then the right one reversed) and
  lane centrelines: each boundary resampled to ``CENTERLINE_POINTS`` points by chordal
  arc length in 3-D and the two averaged, as av2's ``get_lane_segment_centerline`` does
  (a one-point boundary pairs with every point of the other); successors and
  predecessors as listed; the left / right neighbours where they run the same way (AV2
  lists the adjacent lane either way); ``is_intersection`` as through a junction;
- painted lane boundaries -> ``road_divider`` (yellow paint) or ``lane_divider`` (any
  other paint; unpainted ``NONE`` / ``UNKNOWN`` boundaries draw nothing), each shared
  boundary once;
- drivable areas -> ``drivable_area`` polygons, their outlines as road boundaries;
- pedestrian crossings -> ``ped_crossing`` polygons (edge1, then edge2 reversed, as av2's
  ``PedestrianCrossing.polygon``).

AV2 maps have no stop lines, walkways, car parks or traffic controls: those layers are
empty.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import shapely
from numpy.typing import NDArray

from nova_data.errors import SourceError
from nova_data.log_objects import VectorMap
from nova_data.map_elements import MapElement, MapElements

__all__ = ["CENTERLINE_POINTS", "lane_centerline", "read_vector_map"]

CENTERLINE_POINTS = 10  # av2's NUM_CENTERLINE_INTERP_PTS


class _Point(msgspec.Struct):
    x: float
    y: float
    z: float


class _Lane(msgspec.Struct):
    id: int
    is_intersection: bool
    lane_type: str
    left_lane_boundary: list[_Point]
    right_lane_boundary: list[_Point]
    left_lane_mark_type: str
    right_lane_mark_type: str
    successors: list[int]
    predecessors: list[int]
    left_neighbor_id: int | None = None
    right_neighbor_id: int | None = None


class _Area(msgspec.Struct):
    id: int
    area_boundary: list[_Point]


class _Crossing(msgspec.Struct):
    id: int
    edge1: list[_Point]
    edge2: list[_Point]


class _Archive(msgspec.Struct):
    lane_segments: dict[str, _Lane]
    drivable_areas: dict[str, _Area]
    pedestrian_crossings: dict[str, _Crossing]


def _xyz(points: list[_Point], where: str) -> NDArray[np.float64]:
    out = np.array([(p.x, p.y, p.z) for p in points], np.float64).reshape(-1, 3)
    if not len(out) or not np.isfinite(out).all():
        raise SourceError(f"{where}: empty or not finite")
    return out


def _resample(points: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """(n, D) points equally spaced by chordal arc length along (P, D) ``points``."""
    chord = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if not len(chord) or chord.sum() == 0.0:
        return np.repeat(points[:1], n, axis=0)
    s = np.concatenate([[0.0], np.cumsum(chord)]) / chord.sum()
    want = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(want, s, points[:, k]) for k in range(points.shape[1])], 1)


def lane_centerline(
    left: NDArray[np.float64], right: NDArray[np.float64], n: int = CENTERLINE_POINTS
) -> NDArray[np.float64]:
    """(n, 3) the centreline of a lane from its (L, 3) left and (R, 3) right boundaries
    (a one-point boundary: (max(L, R), 3), each point of the other paired with it)."""
    if len(left) == 1 or len(right) == 1:
        single, arc = (left, right) if len(left) == 1 else (right, left)
        return (single + arc) / 2.0
    return (_resample(left, n) + _resample(right, n)) / 2.0


def _same_way(a: NDArray, b: NDArray) -> bool:
    return float(np.dot(a[-1, :2] - a[0, :2], b[-1, :2] - b[0, :2])) > 0.0


def _neighbour(centres: dict[int, NDArray], own: int, other: int | None) -> str | None:
    """The neighbour's id where it exists and runs the same way as the lane, else None."""
    ok = other in centres and _same_way(centres[own], centres[other])
    return str(other) if ok else None


def _painted(kind: str) -> str | None:
    if kind in ("NONE", "UNKNOWN"):
        return None
    return "road_divider" if "YELLOW" in kind else "lane_divider"


def _lanes(archive: _Archive, where: str) -> tuple[list, list, list]:
    """Lane polygons, centreline elements, divider lines and divider elements."""
    polys, elements, lines, dividers = [], [], [], []
    centres = {}
    for key, lane in archive.lane_segments.items():
        left = _xyz(lane.left_lane_boundary, f"{where} lane {key} left boundary")
        right = _xyz(lane.right_lane_boundary, f"{where} lane {key} right boundary")
        centres[lane.id] = lane_centerline(left, right)
        ring = np.vstack([left[:, :2], right[::-1, :2]])
        if len(ring) >= 3:
            polys.append(shapely.make_valid(shapely.Polygon(ring)))
        for boundary, mark, side in (
            (left, lane.left_lane_mark_type, "left"),
            (right, lane.right_lane_mark_type, "right"),
        ):
            kind = _painted(mark)
            seen = tuple(np.round(boundary[[0, -1], :2], 2).ravel())
            if kind is None or seen in dividers or seen[2:] + seen[:2] in dividers:
                continue
            dividers.append(seen)
            lines.append((kind, shapely.LineString(boundary[:, :2])))
            elements.append(MapElement(kind, f"{lane.id}:{side}", boundary[:, :2]))
    for lane in archive.lane_segments.values():
        elements.append(
            MapElement(
                "lane_centerline",
                str(lane.id),
                centres[lane.id][:, :2],
                successors=tuple(str(s) for s in lane.successors),
                predecessors=tuple(str(p) for p in lane.predecessors),
                left=_neighbour(centres, lane.id, lane.left_neighbor_id),
                right=_neighbour(centres, lane.id, lane.right_neighbor_id),
                junction=lane.is_intersection,
            )
        )
    return polys, elements, lines


def read_vector_map(path: Path, city: str) -> VectorMap:
    """The map archive at ``path`` (its log's ``city``); SourceError names the file and the
    element that does not parse."""
    try:
        archive = msgspec.json.decode(Path(path).read_bytes(), type=_Archive)
    except (OSError, msgspec.DecodeError) as exc:
        raise SourceError(f"{path}: not an AV2 map archive ({exc})") from exc
    where = str(path)
    lane_polys, elements, lines = _lanes(archive, where)
    areas = []
    for key, area in archive.drivable_areas.items():
        ring = _xyz(area.area_boundary, f"{where} drivable area {key}")[:, :2]
        if len(ring) < 3:
            raise SourceError(f"{where} drivable area {key}: under 3 points")
        areas.append(shapely.make_valid(shapely.Polygon(ring)))
        elements.append(MapElement("road_boundary", f"area:{key}", np.vstack([ring, ring[:1]])))
    crossings = []
    for key, c in archive.pedestrian_crossings.items():
        e1 = _xyz(c.edge1, f"{where} crossing {key} edge1")[:, :2]
        e2 = _xyz(c.edge2, f"{where} crossing {key} edge2")[:, :2]
        ring = np.vstack([e1, e2[::-1], e1[:1]])
        crossings.append(shapely.make_valid(shapely.Polygon(ring)))
        elements.append(MapElement("ped_crossing", str(c.id), ring))
    layers = {
        "drivable_area": tuple(areas),
        "lane": tuple(lane_polys),
        "road_divider": tuple(g for k, g in lines if k == "road_divider"),
        "lane_divider": tuple(g for k, g in lines if k == "lane_divider"),
        "ped_crossing": tuple(crossings),
    }
    return VectorMap(city, layers, MapElements.build(elements, where))
