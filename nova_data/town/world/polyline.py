"""2-D polylines in the world frame (x east, y north, metres): arc length, sampling, offsets.

A polyline is an (N, 2) float64 array of vertices with N >= 2 and no repeated vertices.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "arc_lengths",
    "bezier",
    "heading_at",
    "offset_polyline",
    "point_at",
    "project_to_polyline",
    "resample",
]

FloatArray = NDArray[np.float64]


def arc_lengths(points: FloatArray) -> FloatArray:
    """(N,) cumulative arc length (m) at each vertex of an (N, 2) polyline, starting at 0."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def bezier(control: FloatArray, n: int) -> FloatArray:
    """(n, 2) points of the Bézier curve with (K, 2) control points, evenly in the parameter."""
    from math import comb

    ctrl = np.asarray(control, dtype=np.float64)
    k = len(ctrl) - 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    weights = [comb(k, i) * t**i * (1 - t) ** (k - i) for i in range(k + 1)]
    return sum(w * ctrl[i] for i, w in enumerate(weights))


def resample(points: FloatArray, step_m: float) -> FloatArray:
    """The polyline resampled every ``step_m`` metres (endpoints kept), (M, 2) float64."""
    s = arc_lengths(points)
    n = max(2, int(np.ceil(s[-1] / step_m)) + 1)
    targets = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(targets, s, points[:, 0]), np.interp(targets, s, points[:, 1])], 1)


def point_at(points: FloatArray, s_m: FloatArray | float) -> FloatArray:
    """Point(s) at arc length ``s_m`` (clamped to the ends): (2,) or (K, 2) float64."""
    s = arc_lengths(points)
    q = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, s[-1])
    return np.stack([np.interp(q, s, points[:, 0]), np.interp(q, s, points[:, 1])], -1)


def heading_at(points: FloatArray, s_m: FloatArray | float) -> FloatArray:
    """Heading (rad, CCW from east) of the segment holding arc length ``s_m``."""
    s = arc_lengths(points)
    d = np.diff(points, axis=0)
    seg_heading = np.arctan2(d[:, 1], d[:, 0])
    idx = np.clip(
        np.searchsorted(s, np.asarray(s_m, dtype=np.float64), side="right") - 1, 0, len(d) - 1
    )
    return seg_heading[idx]


def offset_polyline(points: FloatArray, offset_m: float) -> FloatArray:
    """The polyline shifted ``offset_m`` to its left (negative = right), vertex normals averaged."""
    d = np.diff(points, axis=0)
    seg_t = d / np.linalg.norm(d, axis=1, keepdims=True)
    tangents = np.concatenate([seg_t[:1], seg_t[:-1] + seg_t[1:], seg_t[-1:]])
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
    return points + offset_m * normals


def project_to_polyline(points: FloatArray, query: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Arc length (m) and signed lateral offset (m, left positive) of (K, 2) query points.

    Returns ((K,), (K,)) float64: the closest point on the polyline to each query point.
    """
    q = np.atleast_2d(np.asarray(query, dtype=np.float64))
    a = points[:-1]
    d = np.diff(points, axis=0)
    seg_len2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    rel = q[:, None, :] - a[None]
    t = np.clip(np.einsum("kij,ij->ki", rel, d) / seg_len2, 0.0, 1.0)
    closest = a[None] + t[..., None] * d[None]
    dist2 = np.sum((q[:, None, :] - closest) ** 2, axis=-1)
    best = np.argmin(dist2, axis=1)
    rows = np.arange(len(q))
    s0 = arc_lengths(points)[:-1]
    s = s0[best] + t[rows, best] * np.sqrt(seg_len2[best])
    dd = d[best]
    rr = rel[rows, best]
    cross = dd[:, 0] * rr[:, 1] - dd[:, 1] * rr[:, 0]
    lateral = np.sign(cross) * np.sqrt(dist2[rows, best])
    return s, lateral
