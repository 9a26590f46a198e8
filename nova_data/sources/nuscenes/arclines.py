"""nuScenes' lane centrelines from their arcline paths (the map expansion's
``arcline_path_3``): each path is three segments (an arc, a straight or an arc, then an
arc), given by a start pose, the shape (``LSR``: left, straight, right), a radius and the
three segment lengths. A segment of curvature k = sign / radius moves a pose by
(sin(k s) / k, (1 - cos(k s)) / k) in its own frame after s metres, turning it by k s
(straight: (s, 0)); which sign each segment has follows from the shape as the devkit's
map API reads it (its ``arcline_path_utils``, the test oracle)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["arcline_points", "lane_centerline", "lane_centerlines", "path_points", "segment_signs"]

_LEFT_FIRST = ("LRL", "LSL", "LSR")
_LEFT_LAST = ("LRL", "LSL", "RSL")


def segment_signs(shape: str) -> tuple[int, int, int]:
    """(first, middle, last) segment signs of an arcline shape: 1 left, -1 right, 0
    straight (the middle of an ``xSx`` shape)."""
    first = 1 if shape in _LEFT_FIRST else -1
    middle = {"RLR": 1, "LRL": -1}.get(shape, 0)
    last = 1 if shape in _LEFT_LAST else -1
    return first, middle, last


def _advance(x, y, yaw, k, s):
    """Poses (arrays) after ``s`` metres from (x, y, yaw) along segments of curvature ``k``
    (all arrays of one shape; a curvature below 1e-6 1/m is straight)."""
    straight = np.abs(k) < 1e-6
    safe = np.where(straight, 1.0, k)
    turn = k * s
    dx = np.where(straight, s, np.sin(turn) / safe)
    dy = np.where(straight, 0.0, (1.0 - np.cos(turn)) / safe)
    c, si = np.cos(yaw), np.sin(yaw)
    return x + c * dx - si * dy, y + si * dx + c * dy, yaw + np.where(straight, 0.0, turn)


def _paths_table(paths: Sequence[dict[str, Any]]) -> tuple[NDArray, NDArray, NDArray]:
    """(P, 3) start poses, (P, 3) segment curvatures (1/m) and (P, 3) lengths (m)."""
    start = np.array([[float(v) for v in p["start_pose"][:3]] for p in paths]).reshape(-1, 3)
    radius = np.array([float(p["radius"]) for p in paths])
    signs = np.array([segment_signs(str(p["shape"])) for p in paths], np.float64).reshape(-1, 3)
    lengths = np.array([[float(v) for v in p["segment_length"]] for p in paths]).reshape(-1, 3)
    with np.errstate(divide="ignore"):
        k = np.where(radius[:, None] > 0, signs / np.where(radius > 0, radius, 1.0)[:, None], 0.0)
    return start, k, np.maximum(lengths, 0.0)


def _flat_points(
    paths: Sequence[dict[str, Any]], step_m: float
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Every path's points one after the other, (N, 2), and the (P + 1,) offsets of each
    path's: its start, then its samples at most ``step_m`` apart to its end."""
    start, k, length = _paths_table(paths)
    n_paths = len(paths)
    # The pose at the start of each segment: the path's start, then each segment's end.
    seg_start = np.empty((n_paths, 3, 3))
    pose = (start[:, 0], start[:, 1], start[:, 2])
    for j in range(3):
        seg_start[:, j] = np.stack(pose, axis=1)
        pose = _advance(*pose, k[:, j], length[:, j])
    counts = np.where(length > 0, np.maximum(np.ceil(length / step_m), 1), 0).astype(np.int64)
    flat = counts.ravel()
    seg = np.repeat(np.arange(flat.size), flat)  # (path, segment) of each sample, in order
    local = np.arange(flat.sum()) - np.repeat(np.cumsum(flat) - flat, flat) + 1
    s = length.ravel()[seg] * local / flat[seg]
    x0, y0, yaw0 = (seg_start.reshape(-1, 3)[seg, i] for i in range(3))
    x, y, _ = _advance(x0, y0, yaw0, k.ravel()[seg], s)
    per_path = counts.sum(axis=1) + 1  # the start point, then the samples
    offsets = np.concatenate([[0], np.cumsum(per_path)])
    points = np.empty((offsets[-1], 2))
    is_start = np.zeros(offsets[-1], bool)
    is_start[offsets[:-1]] = True
    points[is_start] = start[:, :2]
    points[~is_start] = np.stack([x, y], axis=1)
    return points, offsets


def path_points(paths: Sequence[dict[str, Any]], step_m: float = 0.5) -> list[NDArray[np.float64]]:
    """(N, 2) points along each arcline path, at most ``step_m`` apart, both ends included,
    world frame (m): every path at once (a city's tens of thousands in one pass)."""
    if not paths:
        return []
    points, offsets = _flat_points(paths, step_m)
    return np.split(points, offsets[1:-1])


def arcline_points(path: dict[str, Any], step_m: float = 0.5) -> NDArray[np.float64]:
    """(N, 2) points along one arcline path (:func:`path_points` of one)."""
    return path_points([path], step_m)[0]


def lane_centerlines(
    lanes: Sequence[Sequence[dict[str, Any]]], step_m: float = 0.5
) -> list[NDArray[np.float64]]:
    """(N, 2) centreline of each lane (at least one path each) from its arcline paths in
    order, consecutive duplicate points dropped."""
    if not lanes:
        return []
    points, offsets = _flat_points([p for paths in lanes for p in paths], step_m)
    lane_start = offsets[np.concatenate([[0], np.cumsum([len(paths) for paths in lanes])])]
    keep = np.ones(len(points), bool)
    keep[1:] = np.any(np.abs(np.diff(points, axis=0)) > 1e-9, axis=1)
    keep[lane_start[:-1]] = True  # each lane's first point
    kept_before = np.concatenate([[0], np.cumsum(keep)])
    return np.split(points[keep], kept_before[lane_start[1:-1]])


def lane_centerline(paths: Sequence[dict[str, Any]], step_m: float = 0.5) -> NDArray[np.float64]:
    """(N, 2) centreline of one lane (:func:`lane_centerlines` of one)."""
    return lane_centerlines([paths], step_m)[0]
