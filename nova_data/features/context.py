"""Context of a key frame: agents in the ego frame, BEV occupancy, templated rationale."""

from __future__ import annotations

import json
import math
import re
from importlib import resources

import cv2
import numpy as np
from numpy.typing import NDArray

from nova_data.features.map_raster import MapRasterConfig
from nova_data.geometry import SE3, wrap_angle
from nova_data.log_objects import AgentBox

__all__ = ["RationaleTokenizer", "agents_in_ego", "occupancy", "rationale_text"]

LIDAR_OBSTACLE_Z_M = (0.3, 2.5)  # ego-frame heights that count as obstacles
LEAD_LATERAL_M = 2.0


def agents_in_ego(agents: tuple[AgentBox, ...], world_from_ego: SE3) -> list[dict]:
    """Agent rows (contract 'agents' fields) in the ego frame at the key frame."""
    inv = world_from_ego.inverse()
    yaw0 = world_from_ego.yaw_rad
    rows = []
    for a in agents:
        x, y, z = inv.apply(a.center_world[None])[0]
        vx, vy = inv.rotation[:2, :2] @ a.velocity_world
        rows.append(
            {
                "track_id": a.track_id,
                "category": a.category,
                "x_m": float(x),
                "y_m": float(y),
                "z_m": float(z),
                "length_m": float(a.size_lwh[0]),
                "width_m": float(a.size_lwh[1]),
                "height_m": float(a.size_lwh[2]),
                "yaw_rad": float(wrap_angle(a.yaw_rad - yaw0)),
                "vx_mps": float(vx),
                "vy_mps": float(vy),
            }
        )
    return rows


def occupancy(
    agent_rows: list[dict], points_ego: NDArray[np.float64], cfg: MapRasterConfig
) -> NDArray[np.bool_]:
    """(2, N, N) bool in the map grid: plane 0 agent footprints, plane 1 LiDAR obstacle points."""
    R, res, N = cfg.radius_m, cfg.resolution_m, cfg.size_px
    out = np.zeros((2, N, N), np.uint8)
    for a in agent_rows:
        c, s = math.cos(a["yaw_rad"]), math.sin(a["yaw_rad"])
        half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [
            a["length_m"] / 2,
            a["width_m"] / 2,
        ]
        fwd = a["x_m"] + c * half[:, 0] - s * half[:, 1]
        left = a["y_m"] + s * half[:, 0] + c * half[:, 1]
        px = np.stack([(R - left) / res - 1.0, (R - fwd) / res - 1.0], 1)
        cv2.fillConvexPoly(out[0], np.round(px * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    z = points_ego[:, 2]
    pts = points_ego[(z > LIDAR_OBSTACLE_Z_M[0]) & (z < LIDAR_OBSTACLE_Z_M[1])]
    # Nearest pixel centre in the map grid convention (centre of (r, c) at R - (r + 1) res).
    col = np.round((R - pts[:, 1]) / res - 1.0).astype(int)
    row = np.round((R - pts[:, 0]) / res - 1.0).astype(int)
    ok = (col >= 0) & (col < N) & (row >= 0) & (row < N)
    out[1, row[ok], col[ok]] = 1
    return out.astype(bool)


def rationale_text(
    agent_rows: list[dict], speed_mps: float, accel_mps2: float, steer_rad: float
) -> str:
    """A short templated explanation from log signals, e.g. 'slowing: vehicle ahead 12 m'."""
    ahead = [
        a["x_m"] - a["length_m"] / 2
        for a in agent_rows
        if 0.0 < a["x_m"] < 40.0 and abs(a["y_m"]) < LEAD_LATERAL_M
    ]
    peds = [
        a
        for a in agent_rows
        if a["category"].startswith("human") and 0 < a["x_m"] < 20 and abs(a["y_m"]) < 4
    ]
    if peds:
        reason = "pedestrian ahead"
    elif ahead:
        reason = f"vehicle ahead {max(0, round(min(ahead)))} m"
    else:
        reason = "road clear"
    if speed_mps < 0.5:
        action = "stopped"
    elif accel_mps2 < -0.5:
        action = "slowing"
    elif accel_mps2 > 0.5:
        action = "accelerating"
    else:
        action = "keeping speed"
    text = f"{action}: {reason}"
    if speed_mps >= 0.5 and abs(steer_rad) > 0.05:
        text += f", turning {'left' if steer_rad > 0 else 'right'}"
    return text


class RationaleTokenizer:
    """Word-level ids from ``schemas/rationale_vocab.v1.json``, padded or cut to k."""

    def __init__(self, k: int = 16) -> None:
        spec = json.loads(
            resources.files("nova_data.schemas").joinpath("rationale_vocab.v1.json").read_text()
        )
        self.k = k
        self.words = spec["specials"] + spec["words"]
        self.max_number = spec["max_number"]
        self.index = {w: i for i, w in enumerate(self.words)}
        self.number0 = len(self.words)

    def encode(self, text: str) -> NDArray[np.int32]:
        ids = []
        for piece in re.findall(r"[a-z]+|\d+|[:,]", text.lower()):
            if piece.isdigit():
                ids.append(self.number0 + min(int(piece), self.max_number))
            else:
                ids.append(self.index.get(piece, 1))
        ids = ids[: self.k]
        return np.array(ids + [0] * (self.k - len(ids)), np.int32)

    def decode(self, ids) -> str:
        out = []
        for i in ids:
            i = int(i)
            if i == 0:
                continue
            out.append(str(i - self.number0) if i >= self.number0 else self.words[i])
        return " ".join(out).replace(" :", ":").replace(" ,", ",")
