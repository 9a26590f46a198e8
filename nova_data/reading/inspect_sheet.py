"""``nova-data inspect``: contact sheets of records, the pictures to check before training.

One row per frame: the camera with the completed depth overlaid (turbo colour map where
``depth_valid``), the depth image, the map layers in colour with the goal waypoint (white
disc) and the future trajectory (magenta), the vector-map elements over it where the
record holds them (one colour per class, lane centrelines with an arrow at their end:
their direction of travel), the occupancy (agents red, LiDAR obstacles
white), and the prompt / rationale / action text.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.contract import load_contract
from nova_data.contract.arrow import decode_columns
from nova_data.errors import ShardError
from nova_data.geometry import SE3
from nova_data.map_elements import MAP_VECTOR_CLASSES
from nova_data.sinks.mcap_vectors import CLASS_COLOURS

__all__ = ["LAYER_COLOURS", "contact_sheet", "records_from_dataset"]

TILE = 256
LAYER_COLOURS = [
    (60, 60, 60),
    (110, 110, 150),
    (240, 240, 240),
    (80, 200, 255),
    (120, 190, 120),
    (40, 40, 255),
    (0, 200, 255),
    (180, 120, 200),
]  # BGR per map bit-plane


def _depth_bgr(depth_png: bytes, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    depth = (
        cv2.imdecode(np.frombuffer(depth_png, np.uint8), cv2.IMREAD_UNCHANGED).astype(np.float32)
        / 256.0
    )
    valid = depth > 0
    scaled = np.clip(255 - depth / 60.0 * 255, 0, 255).astype(np.uint8)
    colour = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    colour[~valid] = 0
    return cv2.resize(colour, size, interpolation=cv2.INTER_NEAREST), cv2.resize(
        valid.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST
    ).astype(bool)


def _map_panel(rec: dict[str, Any]) -> np.ndarray:
    bits = rec["map_bits"]
    n = bits.shape[-1]
    panel = np.zeros((n, n, 3), np.uint8)
    for k in range(bits.shape[0]):
        panel[bits[k]] = LAYER_COLOURS[k % len(LAYER_COLOURS)]
    res = float(rec["map_resolution_m"])
    R = res * n / 2

    def px(x: float, y: float) -> tuple[int, int]:  # ego x forward, y left -> (col, row)
        return round((R - y) / res - 1), round((R - x) / res - 1)

    _draw_vectors(panel, rec, px)
    fut = [px(x, y) for (x, y, _), ok in zip(rec["future_xyyaw"], rec["future_valid"]) if ok]
    if fut:
        cv2.polylines(panel, [np.array([px(0, 0), *fut], np.int32)], False, (255, 0, 255), 2)
    pose = SE3.from_quaternion(rec["ego_pose"][3:], rec["ego_pose"][:3])
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    e, nn = float(rec["goal_east_m"]), float(rec["goal_north_m"])
    cv2.circle(panel, px(c * e + s * nn, -s * e + c * nn), 4, (255, 255, 255), -1)
    cv2.circle(panel, px(0, 0), 3, (0, 255, 0), -1)
    return cv2.resize(panel, (TILE, TILE), interpolation=cv2.INTER_NEAREST)


def _draw_vectors(panel: np.ndarray, rec: dict[str, Any], px) -> None:
    """The record's vector-map rows in their class colours (none when it has none)."""
    if rec.get("map_vec_points") is None:
        return
    valid = np.asarray(rec["map_vec_valid"], bool)
    for k in np.flatnonzero(valid):
        name = MAP_VECTOR_CLASSES[int(rec["map_vec_class"][k])]
        r, g, b, _ = CLASS_COLOURS[name]
        bgr = (int(255 * b), int(255 * g), int(255 * r))
        pts = np.array([px(float(x), float(y)) for x, y in rec["map_vec_points"][k]], np.int32)
        if name == "stop_sign":
            cv2.circle(panel, tuple(int(v) for v in pts[0]), 3, bgr, -1)
            continue
        cv2.polylines(panel, [pts], False, bgr, 1, cv2.LINE_AA)
        if name == "lane_centerline" and len(pts) >= 2:
            a, b_ = (tuple(int(v) for v in p) for p in pts[-2:])
            cv2.arrowedLine(panel, a, b_, bgr, 1, cv2.LINE_AA, tipLength=0.6)


def contact_sheet(rec: dict[str, Any]) -> np.ndarray:
    """(H, W, 3) uint8 BGR sheet of one decoded record (all columns)."""
    cam = cv2.imdecode(np.frombuffer(rec["camera_jpeg"], np.uint8), cv2.IMREAD_COLOR)
    cam = cv2.resize(cam, (455, TILE), interpolation=cv2.INTER_LINEAR)  # back to 16:9
    depth, valid = _depth_bgr(rec["depth_u16"], (455, TILE))
    overlay = cam.copy()
    overlay[valid] = (0.45 * cam[valid] + 0.55 * depth[valid]).astype(np.uint8)
    occ = np.zeros((*rec["occupancy_bits"].shape[1:], 3), np.uint8)
    occ[rec["occupancy_bits"][1]] = (255, 255, 255)
    occ[rec["occupancy_bits"][0]] = (0, 0, 255)
    occ = cv2.resize(occ, (TILE, TILE), interpolation=cv2.INTER_NEAREST)
    row = np.concatenate([overlay, depth, _map_panel(rec), occ], axis=1)
    text = np.zeros((64, row.shape[1], 3), np.uint8)
    action = f"steer {float(rec['steer_rad']):+.3f} rad   speed {float(rec['speed_mps']):.2f} m/s"
    lines = [
        f"{rec['record_id']}   {action}",
        rec["goal_prompt"].replace("°", " deg"),
        f"rationale: {rec['rationale']}",
    ]
    for i, line in enumerate(lines):
        cv2.putText(
            text,
            line,
            (8, 18 + 20 * i),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (230, 230, 230),
            1,
            cv2.LINE_AA,
        )
    return np.concatenate([row, text], axis=0)


def records_from_dataset(
    root: Path, *, record_id: str | None = None, episode_id: str | None = None
) -> list[dict]:
    """Decoded records of one record or one episode, read from the shards of ``root``."""
    from nova_data.reading.dataset import read_manifest

    manifest = read_manifest(Path(root))
    contract = load_contract(manifest.schema_version)
    found = []
    for shard in manifest.shards:
        if shard.format != "parquet":
            continue  # the MCAP mirror of --format both holds the same records
        path = Path(root) / shard.path
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise ShardError(f"{path}: unreadable Parquet ({exc})") from None
        ids = table.column("record_id").to_pylist()
        eps = table.column("episode_id").to_pylist()
        rows = [i for i, (r, e) in enumerate(zip(ids, eps)) if r == record_id or e == episode_id]
        if rows:
            cols = decode_columns(table.take(rows), contract, dict(manifest.dims))
            found += [{k: v[i] for k, v in cols.items()} for i in range(len(rows))]
    if not found:
        raise ShardError(
            f"{root}: no record {record_id!r}"
            if record_id
            else f"{root}: no episode {episode_id!r}"
        )
    return found
