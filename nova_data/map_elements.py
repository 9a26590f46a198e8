"""A map's elements as polylines with ids and a lane graph: what the vector-map columns
(``map_vec_*``, record contract v5) are cut from.

A source that reads a map also gives its :class:`MapElements` (``VectorMap.elements``):
every lane centreline (in the direction of travel), lane and road divider, road boundary,
pedestrian crossing and stop line outline (closed: last point = first) and stop sign (one
point), in the world frame, each with its source id, and for lane centrelines their
successors, predecessors and same-direction neighbours as element indices. The arrays
are flat (points of all elements one after the other), so a map of thousands of elements
is a handful of arrays to cache and to query by bounding box.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.contract import MAP_VECTOR_CLASSES
from nova_data.errors import SourceError

__all__ = ["MAP_VECTOR_CLASSES", "MapElement", "MapElements", "element_id_code"]


@dataclass(frozen=True)
class MapElement:
    """One element as a source gives it: its class (a MAP_VECTOR_CLASSES name), source
    id, (N, 2) world points (m) and, for a lane centreline, the source ids of the lanes it
    leads into, comes from, and its left / right same-direction neighbours (or None), and
    whether it runs through a junction."""

    kind: str
    id: str
    points: Any
    successors: Sequence[str] = ()
    predecessors: Sequence[str] = ()
    left: str | None = None
    right: str | None = None
    junction: bool = False


def element_id_code(kind: str, source_id: str) -> int:
    """The element's stable int64 id: the first 8 bytes of sha256('<kind>:<source id>')."""
    digest = hashlib.sha256(f"{kind}:{source_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little", signed=True)


def _csr(lists: list[list[int]]) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    offsets = np.zeros(len(lists) + 1, np.int64)
    offsets[1:] = np.cumsum([len(x) for x in lists])
    flat = np.array([v for x in lists for v in x], np.int32)
    return offsets, flat


CHUNK_SEGMENTS = 32  # segments per chunk of the window query's index


def _chunks(offsets: NDArray[np.int64], points: NDArray[np.float64]) -> tuple[NDArray, ...]:
    """(bounds (C, 4), element (C,), first (C,), last (C,)) of the elements cut into runs of
    CHUNK_SEGMENTS segments; a one-point element is one chunk of that point."""
    n_elem = len(offsets) - 1
    if n_elem == 0:
        return np.zeros((0, 4)), *(np.zeros(0, np.int64) for _ in range(3))
    counts = np.diff(offsets)
    segs = np.maximum(counts - 1, 1)  # a one-point element: one segment (j, j)
    owner = np.repeat(np.arange(n_elem), segs)
    local = np.arange(segs.sum()) - np.repeat(np.cumsum(segs) - segs, segs)
    a = offsets[owner] + local
    b = np.minimum(a + 1, offsets[owner + 1] - 1)
    lo = np.minimum(points[a], points[b])
    hi = np.maximum(points[a], points[b])
    starts = np.flatnonzero((local % CHUNK_SEGMENTS) == 0)
    bounds = np.concatenate(
        [np.minimum.reduceat(lo, starts), np.maximum.reduceat(hi, starts)], axis=1
    )
    ends = np.append(starts[1:], len(a)) - 1
    return bounds, owner[starts], a[starts], b[ends]


def _check_arrays(a: dict[str, np.ndarray], n: int) -> None:
    """ValueError unless the arrays describe ``n`` elements of MapElements' shapes."""
    shapes = {"points": (2,), "bounds": (4,)}
    for name, tail in shapes.items():
        if a[name].ndim != 2 or a[name].shape[1:] != tail or a[name].dtype != np.float64:
            raise ValueError(f"{name}: shape {a[name].shape} {a[name].dtype}, not (n, {tail[0]})")
    for name in ("offsets", "succ_offsets", "pred_offsets"):
        off = a[name]
        if off.ndim != 1 or len(off) != n + 1 or off[0] != 0 or np.any(np.diff(off) < 0):
            raise ValueError(f"{name}: not {n + 1} increasing offsets from 0")
    if a["offsets"][-1] != len(a["points"]) or np.any(np.diff(a["offsets"]) < 1):
        raise ValueError("offsets: do not cover the points, one or more per element")
    for name, off in (("succ", "succ_offsets"), ("pred", "pred_offsets")):
        if a[off][-1] != len(a[name]) or np.any((a[name] < 0) | (a[name] >= n)):
            raise ValueError(f"{name}: links do not fit {n} elements")
    for name in ("kinds", "codes", "left", "right", "junction"):
        if a[name].shape != (n,):
            raise ValueError(f"{name}: shape {a[name].shape}, not ({n},)")
    if np.any((a["kinds"] < 0) | (a["kinds"] >= len(MAP_VECTOR_CLASSES))):
        raise ValueError("kinds: a class index out of range")
    if np.any((a["left"] < -1) | (a["left"] >= n)) or np.any((a["right"] < -1) | (a["right"] >= n)):
        raise ValueError("left / right: a neighbour out of range")


@dataclass(frozen=True)
class MapElements:
    """Every element of a map, flat (see the module doc).

    Attributes:
        kinds: (E,) int8 class indices into MAP_VECTOR_CLASSES.
        ids: the E source ids.
        codes: (E,) int64 stable ids (:func:`element_id_code`).
        offsets: (E + 1,) int64: element i's points are ``points[offsets[i]:offsets[i+1]]``.
        points: (P, 2) float64 world x, y, m.
        bounds: (E, 4) float64 each element's (minx, miny, maxx, maxy), m.
        succ_offsets, succ: the successors of element i, ``succ[succ_offsets[i]:...]``
            (element indices); pred_offsets, pred: its predecessors, alike.
        left, right: (E,) int32 the same-direction neighbour's index, -1 for none.
        junction: (E,) bool whether the element is a lane through a junction.
        chunk_bounds, chunk_element, chunk_first, chunk_last: the elements cut into runs
            of at most CHUNK_SEGMENTS segments (derived, not stored): each chunk's
            bounding box (C, 4), element (C,) and first / last global point index (C,),
            so a window query meets the few hundred metres of a city-long road boundary
            near the ego, not all of it.
    """

    kinds: NDArray[np.int8]
    ids: tuple[str, ...]
    codes: NDArray[np.int64]
    offsets: NDArray[np.int64]
    points: NDArray[np.float64]
    bounds: NDArray[np.float64]
    succ_offsets: NDArray[np.int64]
    succ: NDArray[np.int32]
    pred_offsets: NDArray[np.int64]
    pred: NDArray[np.int32]
    left: NDArray[np.int32]
    right: NDArray[np.int32]
    junction: NDArray[np.bool_]
    chunk_bounds: NDArray[np.float64] = field(init=False, repr=False)
    chunk_element: NDArray[np.int64] = field(init=False, repr=False)
    chunk_first: NDArray[np.int64] = field(init=False, repr=False)
    chunk_last: NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name, value in zip(
            ("chunk_bounds", "chunk_element", "chunk_first", "chunk_last"),
            _chunks(self.offsets, self.points),
        ):
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def build(cls, elements: Sequence[MapElement], where: str) -> MapElements:
        """The elements of ``elements`` (a graph link to an id the map does not hold is
        left out); SourceError naming ``where`` for an unknown class, a point that is not
        finite, or an element with no point."""
        index = {(e.kind, e.id): i for i, e in enumerate(elements)}
        kinds, parts, succ, pred, left, right = [], [], [], [], [], []
        for e in elements:
            if e.kind not in MAP_VECTOR_CLASSES:
                raise SourceError(f"{where}: element {e.id}: unknown class {e.kind!r}")
            pts = np.asarray(e.points, np.float64).reshape(-1, 2)
            if not len(pts) or not np.all(np.isfinite(pts)):
                raise SourceError(f"{where}: {e.kind} {e.id}: no points, or points not finite")
            kinds.append(MAP_VECTOR_CLASSES.index(e.kind))
            parts.append(pts)

            succ.append([index[(e.kind, j)] for j in e.successors if (e.kind, j) in index])
            pred.append([index[(e.kind, j)] for j in e.predecessors if (e.kind, j) in index])
            left.append(index.get((e.kind, e.left), -1) if e.left is not None else -1)
            right.append(index.get((e.kind, e.right), -1) if e.right is not None else -1)
        offsets = np.zeros(len(parts) + 1, np.int64)
        offsets[1:] = np.cumsum([len(p) for p in parts])
        points = np.concatenate(parts) if parts else np.zeros((0, 2))
        bounds = np.array([[*p.min(axis=0), *p.max(axis=0)] for p in parts], np.float64).reshape(
            -1, 4
        )
        so, s = _csr(succ)
        po, p = _csr(pred)
        return cls(
            kinds=np.array(kinds, np.int8),
            ids=tuple(e.id for e in elements),
            codes=np.array([element_id_code(e.kind, e.id) for e in elements], np.int64),
            offsets=offsets,
            points=points,
            bounds=bounds,
            succ_offsets=so,
            succ=s,
            pred_offsets=po,
            pred=p,
            left=np.array(left, np.int32),
            right=np.array(right, np.int32),
            junction=np.array([bool(e.junction) for e in elements], bool),
        )

    # The arrays a cache stores (the chunks are derived from them on load).
    ARRAYS = ("kinds", "codes", "offsets", "points", "bounds", "succ_offsets", "succ")
    ARRAYS += ("pred_offsets", "pred", "left", "right", "junction")

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The arrays to cache (the ids go with them as a list: :meth:`from_arrays`)."""
        return {name: getattr(self, name) for name in self.ARRAYS}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], ids: Sequence[str]) -> MapElements:
        """The elements :meth:`to_arrays` and ``ids`` describe; ValueError when they do
        not fit together."""
        if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
            raise ValueError("the element ids are not a list of strings")
        _check_arrays(arrays, len(ids))
        return cls(ids=tuple(ids), **{k: arrays[k] for k in cls.ARRAYS})

    def polyline(self, i: int) -> NDArray[np.float64]:
        return self.points[self.offsets[i] : self.offsets[i + 1]]

    def successors(self, i: int) -> NDArray[np.int32]:
        return self.succ[self.succ_offsets[i] : self.succ_offsets[i + 1]]

    def predecessors(self, i: int) -> NDArray[np.int32]:
        return self.pred[self.pred_offsets[i] : self.pred_offsets[i + 1]]
