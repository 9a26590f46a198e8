"""Oriented boxes in the plane: (..., 5) arrays of centre x, y (m), yaw (rad), length and
width (m), as the scorers' ego and agent boxes are."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["box_corners", "corners_overlap"]

# Corner order: front-left, rear-left, rear-right, front-right (0-3 is the front edge).
_SIGNS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], np.float64)


def box_corners(boxes: NDArray) -> NDArray[np.float64]:
    """(..., 4, 2) the corners of (..., 5) boxes, front-left, rear-left, rear-right,
    front-right."""
    boxes = np.asarray(boxes, np.float64)
    c, s = np.cos(boxes[..., 2, None]), np.sin(boxes[..., 2, None])
    dx = _SIGNS[:, 0] * (boxes[..., 3, None] / 2)
    dy = _SIGNS[:, 1] * (boxes[..., 4, None] / 2)
    x = boxes[..., 0, None] + dx * c - dy * s
    y = boxes[..., 1, None] + dx * s + dy * c
    return np.stack([x, y], axis=-1)


def corners_overlap(a: NDArray, b: NDArray) -> NDArray[np.bool_]:
    """Whether the rectangles of corner sets (..., 4, 2) ``a`` and ``b`` (broadcast
    against each other) overlap: a separating-axis test on the unit normals of both
    rectangles' edges; touching counts (within 1e-9 m), as shapely's ``intersects``."""

    def axes(c: NDArray) -> NDArray:
        edges = np.stack([c[..., 0, :] - c[..., 1, :], c[..., 0, :] - c[..., 3, :]], axis=-2)
        return edges / np.maximum(np.linalg.norm(edges, axis=-1, keepdims=True), 1e-12)

    ax = np.concatenate(np.broadcast_arrays(axes(a), axes(b)), axis=-2)  # (..., 4, 2)
    pa = np.einsum("...kd,...ad->...ak", a, ax)
    pb = np.einsum("...kd,...ad->...ak", b, ax)
    apart = (pa.max(-1) < pb.min(-1) - 1e-9) | (pb.max(-1) < pa.min(-1) - 1e-9)
    return ~apart.any(-1)
