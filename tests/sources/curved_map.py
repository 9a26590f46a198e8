"""A nuScenes map expansion the town did not write: lanes of curved arcline paths of every
shape, for the vector-map tests to read with nova-data and with the official devkit.

The lanes are laid around given poses (a scene's ego path, so its records meet them): each
lane is one to three arcline paths of random shape (the six of nuScenes: LSL, LSR, RSL,
RSR, LRL, RLR), radius and segment lengths, chained end to start; lanes link in a chain
(``connectivity``) with a branch or two, and one lane connector. Lane polygons are the
centrelines (integrated here in 1 cm steps, independently of the code under test)
buffered 1.75 m; a crossing, a divider and a stop line give the other layers an element.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import shapely

SHAPES = ("LSL", "LSR", "RSL", "RSR", "LRL", "RLR")
# Segment signs of each shape (+1 left, -1 right, 0 straight), as the devkit reads them.
SIGNS = {
    "LSL": (1, 0, 1),
    "LSR": (1, 0, -1),
    "RSL": (-1, 0, 1),
    "RSR": (-1, 0, -1),
    "LRL": (1, -1, 1),
    "RLR": (-1, 1, -1),
}
EMPTY_LAYERS = (
    "drivable_area",
    "road_segment",
    "road_block",
    "walkway",
    "carpark_area",
    "road_divider",
    "traffic_light",
)


def _token(*parts: object) -> str:
    return hashlib.md5("/".join(map(str, ("curved", *parts))).encode()).hexdigest()


def _integrate(pose, shape: str, radius: float, lengths) -> tuple[np.ndarray, tuple]:
    """(N, 2) points of one path every ~1 cm and its end pose (x, y, yaw)."""
    x, y, yaw = pose
    pts = [(x, y)]
    for sign, length in zip(SIGNS[shape], lengths):
        steps = max(int(length / 0.01), 1)
        ds = length / steps
        k = sign / radius
        for _ in range(steps):
            mid = yaw + 0.5 * k * ds  # midpoint rule: second-order exact on arcs
            x, y, yaw = x + ds * math.cos(mid), y + ds * math.sin(mid), yaw + k * ds
            pts.append((x, y))
    return np.array(pts), (x, y, yaw)


def _lane_paths(rng, pose) -> tuple[list[dict], np.ndarray, tuple]:
    paths, parts = [], []
    for _ in range(int(rng.integers(1, 4))):
        shape = SHAPES[int(rng.integers(len(SHAPES)))]
        radius = float(rng.uniform(6.0, 40.0))
        lengths = [float(rng.choice([0.0, rng.uniform(0.5, 8.0)])) for _ in range(3)]
        lengths[1] = float(rng.uniform(1.0, 12.0))
        pts, end = _integrate(pose, shape, radius, lengths)
        paths.append(
            {
                "start_pose": [pose[0], pose[1], pose[2]],
                "end_pose": [end[0], end[1], end[2]],
                "shape": shape,
                "radius": radius,
                "segment_length": lengths,
            }
        )
        parts.append(pts)
        pose = end
    return paths, np.concatenate(parts), pose


class _Doc:
    """The map expansion document being written: nodes, lines and polygons by token."""

    def __init__(self) -> None:
        self.doc: dict = {"version": "1.3", "canvas_edge": [3000.0, 3000.0]}
        for layer in ("node", "line", "polygon", "lane", "lane_connector", "ped_crossing"):
            self.doc[layer] = []
        for layer in (*EMPTY_LAYERS, "stop_line", "lane_divider"):
            self.doc[layer] = []

    def _nodes(self, coords, key: str) -> list[str]:
        tokens = []
        for i, (x, y) in enumerate(np.asarray(coords)[:, :2]):
            token = _token("node", key, i)
            self.doc["node"].append({"token": token, "x": float(x), "y": float(y)})
            tokens.append(token)
        return tokens

    def polygon(self, poly: shapely.Polygon, key: str) -> str:
        token = _token("polygon", key)
        nodes = self._nodes(np.asarray(poly.exterior.coords)[:-1], key)
        self.doc["polygon"].append({"token": token, "exterior_node_tokens": nodes, "holes": []})
        return token

    def line(self, coords, key: str) -> str:
        token = _token("line", key)
        self.doc["line"].append({"token": token, "node_tokens": self._nodes(coords, key)})
        return token


def _lane_record(doc: _Doc, token: str, centre: np.ndarray) -> dict:
    poly = shapely.LineString(centre).buffer(1.75, cap_style="flat").simplify(0.05)
    if poly.geom_type != "Polygon":  # a lane that curls onto itself: its largest part
        poly = max(poly.geoms, key=lambda p: p.area)
    return {
        "token": token,
        "polygon_token": doc.polygon(poly, token),
        "lane_type": "CAR",
        "from_edge_line_token": None,
        "to_edge_line_token": None,
        "left_lane_divider_segments": [],
        "right_lane_divider_segments": [],
    }


def curved_map(poses: np.ndarray, seed: int = 0) -> dict:
    """The expansion document: one chain of lanes starting at each (x, y, yaw) of
    ``poses``, 3 lanes per chain, the second lane of each chain branching into a lane
    connector too."""
    rng = np.random.default_rng(seed)
    doc = _Doc()
    arclines, connectivity = {}, {}
    for c, start in enumerate(poses):
        pose, chain = tuple(float(v) for v in start), []
        for k in range(3):
            token = _token("lane", c, k)
            paths, centre, pose = _lane_paths(rng, pose)
            arclines[token] = paths
            doc.doc["lane"].append(_lane_record(doc, token, centre))
            chain.append((token, pose))
        branch = _token("connector", c)
        paths, centre, _ = _lane_paths(rng, chain[1][1])
        arclines[branch] = paths
        doc.doc["lane_connector"].append(_lane_record(doc, branch, centre))
        links = {t: {"incoming": [], "outgoing": []} for t, _ in chain}
        links[branch] = {"incoming": [chain[1][0]], "outgoing": []}
        for (a, _), (b, _) in zip(chain[:-1], chain[1:]):
            links[a]["outgoing"].append(b)
            links[b]["incoming"].append(a)
        links[chain[1][0]]["outgoing"].append(branch)
        connectivity.update(links)
        x, y, yaw = (float(v) for v in start)
        n = np.array([-math.sin(yaw), math.cos(yaw)])
        crossing = shapely.Point(x + 6 * n[0], y + 6 * n[1]).buffer(2.0, quad_segs=2)
        doc.doc["ped_crossing"].append(
            {"token": _token("crossing", c), "polygon_token": doc.polygon(crossing, f"pc{c}")}
        )
        side = np.array([x, y]) - 3 * n  # 3 m to the right, 20 m along the start heading
        divider = [side, side + 20 * np.array([n[1], -n[0]])]
        doc.doc["lane_divider"].append(
            {
                "token": _token("divider", c),
                "line_token": doc.line(divider, f"ld{c}"),
                "lane_divider_segments": [],
            }
        )
    doc.doc["arcline_path_3"] = arclines
    doc.doc["connectivity"] = connectivity
    return doc.doc


def write_curved_map(root: Path, location: str, poses: np.ndarray, seed: int = 0) -> Path:
    """``root``/maps/expansion/``location``.json holding :func:`curved_map`."""
    path = Path(root) / "maps" / "expansion" / f"{location}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(curved_map(poses, seed)))
    return path
