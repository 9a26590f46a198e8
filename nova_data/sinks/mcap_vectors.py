"""The vector-map columns of a record as a Foxglove ``SceneUpdate`` (the MCAP mirror's
``/map/vectors`` topic, written only for shards that hold them): one entity per class in
the ego frame, each element a line strip (an outline ends on its first point), a stop
sign a small sphere; the entity ids repeat frame to frame, so each frame replaces the
last."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from nova_data.map_elements import MAP_VECTOR_CLASSES

__all__ = ["VECTOR_TOPIC", "has_vectors", "vector_scene"]

VECTOR_TOPIC = "/map/vectors"
# RGBA 0-1 per class, in MAP_VECTOR_CLASSES order (the inspect sheet's colours).
CLASS_COLOURS = {
    "lane_centerline": (0.25, 0.55, 1.0, 1.0),
    "lane_divider": (1.0, 1.0, 1.0, 1.0),
    "road_divider": (1.0, 0.8, 0.1, 1.0),
    "road_boundary": (1.0, 0.3, 0.2, 1.0),
    "ped_crossing": (0.3, 1.0, 0.4, 1.0),
    "stop_line": (1.0, 0.1, 0.6, 1.0),
    "stop_sign": (1.0, 0.0, 0.0, 1.0),
}
_IDENTITY = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}


def has_vectors(dims: Mapping[str, int]) -> bool:
    """Whether shards of these dims hold the vector-map columns."""
    return "map_vec_elements" in dims


def _colour(name: str) -> dict[str, float]:
    return dict(zip("rgba", CLASS_COLOURS[name]))


def _entity(name: str, stamp: dict, lines: list, spheres: list) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "frame_id": "ego",
        "id": f"map_vec/{name}",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": True,
        "metadata": [],
        "arrows": [],
        "cubes": [],
        "spheres": spheres,
        "cylinders": [],
        "lines": lines,
        "triangles": [],
        "texts": [],
        "models": [],
    }


def vector_scene(rec: Mapping[str, Any], stamp: dict) -> dict[str, Any]:
    """The SceneUpdate of one record's ``map_vec_*`` columns (no entity when null)."""
    if rec.get("map_vec_points") is None:
        return {"deletions": [], "entities": []}
    points = np.asarray(rec["map_vec_points"], np.float64)
    valid = np.asarray(rec["map_vec_valid"], bool)
    classes = np.asarray(rec["map_vec_class"])
    entities = []
    for c, name in enumerate(MAP_VECTOR_CLASSES):
        rows = np.flatnonzero(valid & (classes == c))
        lines, spheres = [], []
        for k in rows:
            xyz = [{"x": float(x), "y": float(y), "z": 0.0} for x, y in points[k]]
            if name == "stop_sign":
                pose = {**_IDENTITY, "position": xyz[0]}
                spheres.append(
                    {"pose": pose, "size": {"x": 0.6, "y": 0.6, "z": 0.6}, "color": _colour(name)}
                )
                continue
            lines.append(
                {
                    "type": 0,
                    "pose": _IDENTITY,
                    "thickness": 0.15,
                    "scale_invariant": False,
                    "points": xyz,
                    "color": _colour(name),
                    "colors": [],
                    "indices": [],
                }
            )
        entities.append(_entity(name, stamp, lines, spheres))
    return {"deletions": [], "entities": entities}
