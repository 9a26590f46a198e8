"""The map as vectors around the ego: a record's ``map_vec_*`` columns (contract v5).

From a map's :class:`~nova_data.map_elements.MapElements` (world frame) and the ego pose,
:func:`map_vectors` keeps the elements within an ego-centred window (default 60 m along x
by 30 m along y, as VAD and MapTR use; 50 x 50 m is the raster's extent), clips each to
the window (a polyline to its pieces inside, an outline to the closed outline of its part
inside), resamples every piece to ``points`` points by arc length, and fills fixed-size
arrays class by class, nearest first, up to each class's maximum; what a maximum leaves
out is counted (``map_vec_dropped``), never dropped silently. Lane centrelines keep the
lane graph as row indices into the record's own list. Pure: no files, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from nova_data.config.settings import setting
from nova_data.map_elements import MAP_VECTOR_CLASSES, MapElements

__all__ = ["CLOSED_CLASSES", "MapVectorConfig", "empty_vectors", "map_vectors"]

# Classes whose elements are outlines (clipped as polygons, closed); a stop sign is a point.
CLOSED_CLASSES = ("ped_crossing", "stop_line")
_POINT_CLASSES = ("stop_sign",)
# Classes whose elements a window query takes whole (indices into MAP_VECTOR_CLASSES).
_WHOLE = [MAP_VECTOR_CLASSES.index(n) for n in (*CLOSED_CLASSES, *_POINT_CLASSES)]


@dataclass(frozen=True)
class MapVectorConfig:
    """The vector columns' settings (``[map_vectors]`` of a build's TOML, or
    ``build-shards --map-vectors`` for the defaults)."""

    enabled: bool = setting(False, "Write the vector-map columns (contract v5).", cli=None)
    range_x_m: float = setting(
        30.0, "The window reaches this far ahead and behind the ego, m.", low=1.0, cli=None
    )
    range_y_m: float = setting(
        15.0, "The window reaches this far to each side of the ego, m.", low=1.0, cli=None
    )
    points: int = setting(20, "Points per element.", low=2, high=1000, cli=None)
    max_lane_centerline: int = setting(
        64, "Most lane centrelines a record holds.", low=0, high=4096, cli=None
    )
    max_lane_divider: int = setting(
        24, "Most lane dividers a record holds.", low=0, high=4096, cli=None
    )
    max_road_divider: int = setting(
        16, "Most road dividers a record holds.", low=0, high=4096, cli=None
    )
    max_road_boundary: int = setting(24, "Most road boundary pieces.", low=0, high=4096, cli=None)
    max_ped_crossing: int = setting(
        12, "Most pedestrian crossings a record holds.", low=0, high=4096, cli=None
    )
    max_stop_line: int = setting(12, "Most stop lines a record holds.", low=0, high=4096, cli=None)
    max_stop_sign: int = setting(8, "Most stop signs a record holds.", low=0, high=4096, cli=None)

    @property
    def maxima(self) -> tuple[int, ...]:
        """Each class's maximum, in MAP_VECTOR_CLASSES order."""
        return tuple(getattr(self, f"max_{name}") for name in MAP_VECTOR_CLASSES)

    @property
    def elements(self) -> int:
        """Rows a record holds: the sum of the maxima."""
        return sum(self.maxima)

    def __post_init__(self) -> None:
        names = {f.name for f in fields(self)}
        missing = [n for n in MAP_VECTOR_CLASSES if f"max_{n}" not in names]
        if missing:
            raise TypeError(f"MapVectorConfig has no maximum for {missing}")


LINKS = 4  # lane-graph links per element and direction (contract dim map_vec_links)


def empty_vectors(cfg: MapVectorConfig) -> dict[str, NDArray]:
    """The columns of a record with no element (every row padding)."""
    n = cfg.elements
    return {
        "map_vec_points": np.zeros((n, cfg.points, 2), np.float32),
        "map_vec_valid": np.zeros(n, bool),
        "map_vec_class": np.full(n, -1, np.int8),
        "map_vec_id": np.zeros(n, np.int64),
        "map_vec_successors": np.full((n, LINKS), -1, np.int16),
        "map_vec_predecessors": np.full((n, LINKS), -1, np.int16),
        "map_vec_left": np.full(n, -1, np.int16),
        "map_vec_right": np.full(n, -1, np.int16),
        "map_vec_junction": np.zeros(n, bool),
        "map_vec_dropped": np.zeros(len(MAP_VECTOR_CLASSES), np.int16),
    }


@dataclass
class _Pieces:
    """The clipped pieces of one frame: per piece its element and (P, 2) points."""

    element: NDArray[np.int64]
    points: NDArray[np.float64]
    distance: NDArray[np.float64]


def map_vectors(
    elements: MapElements, x_m: float, y_m: float, yaw_rad: float, cfg: MapVectorConfig
) -> dict[str, NDArray]:
    """The ``map_vec_*`` columns of an ego at world (``x_m``, ``y_m``) heading ``yaw_rad``
    (see the module doc for what they hold)."""
    out = empty_vectors(cfg)
    pieces = _clip(elements, x_m, y_m, yaw_rad, cfg)
    if not len(pieces.element):
        return out
    rows = _choose(elements, pieces, cfg, out)
    _fill(elements, pieces, rows, cfg.maxima, out)
    return out


def _runs(
    elements: MapElements, x: float, y: float, cfg: MapVectorConfig
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """The stretches of the elements that may meet the window (any heading: a circle's
    bounding box): (element (R,), point indices (N,) into ``elements.points``, run of each
    point (N,)). A line is the run of its chunks that meet the box, joined where they touch
    (and across a closed ring's start); an outline or a point is always whole."""
    r = float(np.hypot(cfg.range_x_m, cfg.range_y_m))
    b = elements.chunk_bounds
    hit = np.flatnonzero(
        (b[:, 0] <= x + r) & (b[:, 2] >= x - r) & (b[:, 1] <= y + r) & (b[:, 3] >= y - r)
    )
    elem = elements.chunk_element[hit]
    first, last = elements.chunk_first[hit].copy(), elements.chunk_last[hit].copy()
    whole = np.isin(elements.kinds[elem], _WHOLE)
    first[whole] = elements.offsets[elem[whole]]
    last[whole] = elements.offsets[elem[whole] + 1] - 1
    order = np.lexsort((first, elem))
    elem, first, last = elem[order], first[order], last[order]
    if not len(elem):
        return elem, elem, elem
    new = np.ones(len(elem), bool)
    new[1:] = (elem[1:] != elem[:-1]) | (first[1:] > np.maximum.accumulate(last)[:-1])
    starts = np.flatnonzero(new)
    elem, first, last = elem[starts], first[starts], np.maximum.reduceat(last, starts)
    pieces = [[(int(a), int(b))] for a, b in zip(first, last)]
    keep = _join_ring_ends(elements, elem, first, last, pieces)
    elem = elem[keep]
    spans = [s for k in np.flatnonzero(keep) for s in pieces[k]]
    span_run = np.repeat(np.arange(len(elem)), [len(pieces[k]) for k in np.flatnonzero(keep)])
    lo = np.array([s[0] for s in spans], np.int64)
    n = np.array([s[1] - s[0] + 1 for s in spans], np.int64)
    index = np.repeat(lo - np.cumsum(n) + n, n) + np.arange(n.sum())
    return elem, index, np.repeat(span_run, n)


def _join_ring_ends(elements, elem, first, last, pieces) -> NDArray[np.bool_]:
    """Join a closed line's run that ends on its last point to the run that starts on its
    first (the same point): one piece across the ring's start. Returns the runs kept."""
    keep = np.ones(len(elem), bool)
    begin, end = elements.offsets[elem], elements.offsets[elem + 1] - 1
    for k in np.flatnonzero((last == end) & (first > begin)):
        e = elem[k]
        head = np.flatnonzero((elem == e) & (first == begin[k]))
        ring = np.array_equal(elements.points[begin[k]], elements.points[end[k]])
        if len(head) and ring and head[0] != k:
            h = int(head[0])
            pieces[k] = [(int(first[k]), int(last[k])), (int(first[h]) + 1, int(last[h]))]
            keep[h] = False
    return keep


def _clip(elements: MapElements, x: float, y: float, yaw: float, cfg: MapVectorConfig) -> _Pieces:
    """Every piece of the elements inside the window, resampled."""
    run_elem, index, owner = _runs(elements, x, y, cfg)
    rel = elements.points[index] - (x, y)
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], 1)
    names = np.array(MAP_VECTOR_CLASSES)[elements.kinds[run_elem]]
    box = (-cfg.range_x_m, -cfg.range_y_m, cfg.range_x_m, cfg.range_y_m)
    geoms = np.empty(len(run_elem), dtype=object)
    closed = np.isin(names, CLOSED_CLASSES)
    single = np.isin(names, _POINT_CLASSES)
    counts = np.bincount(owner, minlength=len(run_elem))
    lines = ~closed & ~single & (counts >= 2)
    rings = closed & (counts >= 3)
    if lines.any():
        keep = lines[owner]
        geoms[lines] = shapely.linestrings(pts[keep], indices=_dense(owner[keep]))
    if rings.any():
        keep = rings[owner]
        geoms[rings] = shapely.polygons(shapely.linearrings(pts[keep], indices=_dense(owner[keep])))
    made = lines | rings
    clipped = np.empty(len(run_elem), dtype=object)
    clipped[made] = shapely.clip_by_rect(geoms[made], *box)
    parts, of = [], []
    for k in np.flatnonzero(made):
        for part in getattr(clipped[k], "geoms", [clipped[k]]):
            if part.is_empty or part.geom_type not in ("LineString", "LinearRing", "Polygon"):
                continue  # a line that only touches the window's edge leaves a point
            parts.append(part.exterior if part.geom_type == "Polygon" else part)
            of.append(k)
    points = _resample(parts, cfg.points) if parts else np.zeros((0, cfg.points, 2))
    for k in np.flatnonzero(single):
        p = pts[owner == k][0]
        if abs(p[0]) <= cfg.range_x_m and abs(p[1]) <= cfg.range_y_m:
            points = np.concatenate([points, np.repeat(p[None, None], cfg.points, axis=1)])
            of.append(k)
    element = run_elem[np.array(of, np.int64)] if of else np.zeros(0, np.int64)
    distance = np.linalg.norm(points, axis=2).min(axis=1) if len(points) else np.zeros(0)
    return _Pieces(element, points, distance)


def _dense(owner: NDArray[np.int64]) -> NDArray[np.int64]:
    """``owner`` renumbered 0, 1, ... in order (shapely's indices must be contiguous)."""
    _, dense = np.unique(owner, return_inverse=True)
    return dense


def _resample(parts: list[Any], n: int) -> NDArray[np.float64]:
    """(len(parts), n, 2): each line resampled to ``n`` points evenly spaced by arc length,
    all at once (one sort of every point by (line, distance along it))."""
    coords, index = shapely.get_coordinates(np.array(parts, dtype=object), return_index=True)
    step = np.zeros(len(coords))
    same = index[1:] == index[:-1]
    step[1:] = np.where(same, np.linalg.norm(np.diff(coords, axis=0), axis=1), 0.0)
    along = np.cumsum(step)
    first = np.searchsorted(index, np.arange(len(parts)))
    start = along[first]
    length = np.append(along[first[1:] - 1], along[-1]) - start
    # One global axis: line k occupies [k * span, k * span + length_k].
    span = float(length.max()) + 1.0
    key = along - start[index] + index * span
    t = (
        np.linspace(0.0, 1.0, n)[None, :] * length[:, None]
        + (np.arange(len(parts)) * span)[:, None]
    )
    x = np.interp(t.ravel(), key, coords[:, 0]).reshape(len(parts), n)
    y = np.interp(t.ravel(), key, coords[:, 1]).reshape(len(parts), n)
    return np.stack([x, y], axis=2)


def _choose(
    elements: MapElements, pieces: _Pieces, cfg: MapVectorConfig, out: dict
) -> NDArray[np.int64]:
    """The pieces kept, in row order: by class, nearest first (ties by element, then
    piece), up to each class's maximum; the rest counted in ``map_vec_dropped``."""
    kinds = elements.kinds[pieces.element].astype(np.int64)
    order = np.lexsort((np.arange(len(kinds)), pieces.element, pieces.distance, kinds))
    rows = []
    for c, limit in enumerate(cfg.maxima):
        mine = order[kinds[order] == c]
        rows.extend(mine[:limit].tolist())
        out["map_vec_dropped"][c] = max(len(mine) - limit, 0)
    return np.array(rows, np.int64)


def _fill(
    elements: MapElements,
    pieces: _Pieces,
    rows: NDArray[np.int64],
    maxima: tuple[int, ...],
    out: dict,
) -> None:
    """The kept pieces' columns, at rows grouped by class (class c's rows start after
    the maxima of the classes before it); the lane graph as row indices."""
    start = np.concatenate([[0], np.cumsum(maxima)])[:-1]
    kinds = elements.kinds[pieces.element[rows]].astype(np.int64)
    slot = np.zeros(len(rows), np.int64)
    for c in range(len(MAP_VECTOR_CLASSES)):
        mine = np.flatnonzero(kinds == c)
        slot[mine] = start[c] + np.arange(len(mine))
    elem = pieces.element[rows]
    out["map_vec_points"][slot] = pieces.points[rows].astype(np.float32)
    out["map_vec_valid"][slot] = True
    out["map_vec_class"][slot] = kinds
    out["map_vec_id"][slot] = elements.codes[elem]
    out["map_vec_junction"][slot] = elements.junction[elem]
    lane = MAP_VECTOR_CLASSES.index("lane_centerline")
    first, last = {}, {}
    for s, e, k in zip(slot.tolist(), elem.tolist(), kinds.tolist()):
        if k == lane:
            first.setdefault(e, s)
            last[e] = s
    for e, s in last.items():
        succ = [first[j] for j in elements.successors(e).tolist() if j in first][:LINKS]
        out["map_vec_successors"][s, : len(succ)] = succ
    for e, s in first.items():
        pred = [last[j] for j in elements.predecessors(e).tolist() if j in last][:LINKS]
        out["map_vec_predecessors"][s, : len(pred)] = pred
        left, right = int(elements.left[e]), int(elements.right[e])
        out["map_vec_left"][s] = first.get(left, -1)
        out["map_vec_right"][s] = first.get(right, -1)
