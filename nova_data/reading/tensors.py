"""The tensors the datasets give by default: a decoded record as a dict of tensors, and a
batch of them (:func:`to_tensors`, :func:`collate`).

The names are the reading side's contract with any model (the reference NovaDrive reads
them): ``image``, ``depth_tokens``, ``depth_coverage``, ``map``, ``goal_ids``,
``action``, ``future``, ``future_valid``, ``occupancy``, ``rationale_ids``,
``past_speed``, and the ``map_vec_*`` columns where the shards hold them (their own
names). :data:`TENSOR_COLUMNS` are the record columns they are made from, the
default column projection of a dataset whose transform is :func:`to_tensors`.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import torch

__all__ = [
    "MAP_VECTOR_COLUMNS",
    "TENSOR_COLUMNS",
    "TENSOR_KEYS",
    "collate",
    "tensor_columns",
    "to_tensors",
]

# The vector-map columns (contract v5), given as tensors under their own names.
MAP_VECTOR_COLUMNS = (
    "map_vec_points",
    "map_vec_valid",
    "map_vec_class",
    "map_vec_id",
    "map_vec_successors",
    "map_vec_predecessors",
    "map_vec_left",
    "map_vec_right",
    "map_vec_junction",
    "map_vec_dropped",
)

TENSOR_COLUMNS = (
    "record_id",
    "prev_record_id",
    "camera_jpeg",
    "depth_tokens",
    "depth_coverage",
    "map_bits",
    "occupancy_bits",
    "future_xyyaw",
    "future_valid",
    "goal_token_ids",
    "rationale_token_ids",
    "steer_rad",
    "speed_norm",
    "past_speed_mps",  # contract v2; left out of the projection on v1 shards
    *MAP_VECTOR_COLUMNS,  # contract v5, where the build wrote vectors
)
TENSOR_KEYS = (
    "image",
    "depth_tokens",
    "depth_coverage",
    "map",
    "goal_ids",
    "action",
    "future",
    "future_valid",
    "occupancy",
    "rationale_ids",
    "past_speed",
)


def tensor_columns(available) -> list[str]:
    """TENSOR_COLUMNS that the shards' contract has (v1 shards have no past_speed_mps)."""
    names = set(available)
    return [c for c in TENSOR_COLUMNS if c in names]


def to_tensors(record: dict[str, Any]) -> dict[str, Any]:
    """Model-ready tensors of one decoded record (missing columns are left out).

    image (3, H, W) uint8 RGB (a channels-first view, not contiguous); depth_tokens /
    depth_coverage (G, G) float32; map (L, N, N) and occupancy (2, N, N) bool; goal_ids /
    rationale_ids (k,) int64; action (2,) float32 = (steer_rad, speed_norm); future (T, 3)
    float32 and future_valid (T,) bool; past_speed (P,) float32 m/s (past_speed_mps).
    Where the record holds vectors (contract v5), the ``map_vec_*`` columns under their
    own names, padded with their masks: map_vec_points (E, P, 2) float32 m in the ego
    frame, map_vec_valid (E,) bool, map_vec_class (E,) int8, map_vec_id (E,) int64, the
    lane graph (E, 4) / (E,) int16 rows (-1 none), map_vec_junction (E,) bool,
    map_vec_dropped (C,) int16.
    """
    out: dict[str, Any] = {"record_id": record.get("record_id")}
    if "camera_rgb" in record:  # decoded already (nova_data.reading.augment)
        out["image"] = torch.from_numpy(np.ascontiguousarray(record["camera_rgb"])).permute(2, 0, 1)
    elif "camera_jpeg" in record:
        rgb = cv2.imdecode(np.frombuffer(record["camera_jpeg"], np.uint8), cv2.IMREAD_COLOR_RGB)
        # A (3, H, W) view of the decoded (H, W, 3) pixels: no copy here (collate's stack
        # makes the batch contiguous); decoding to RGB directly saves the channel flip.
        out["image"] = torch.from_numpy(rgb).permute(2, 0, 1)
    pairs = {
        "depth_tokens": "depth_tokens",
        "depth_coverage": "depth_coverage",
        "map_bits": "map",
        "occupancy_bits": "occupancy",
        "future_xyyaw": "future",
        "future_valid": "future_valid",
        "past_speed_mps": "past_speed",
    }
    pairs.update({name: name for name in MAP_VECTOR_COLUMNS})
    for src, dst in pairs.items():
        if record.get(src) is not None:
            value = record[src]
            # Writable arrays (the unpacked bit-planes) are shared read-only with no copy;
            # read-only views into Arrow buffers are copied.
            value = value if value.flags.writeable else np.array(value)
            out[dst] = torch.from_numpy(value)
    for src, dst in (("goal_token_ids", "goal_ids"), ("rationale_token_ids", "rationale_ids")):
        if src in record:
            out[dst] = torch.from_numpy(np.asarray(record[src], np.int64))
    if "steer_rad" in record and "speed_norm" in record:
        out["action"] = torch.tensor([float(record["steer_rad"]), float(record["speed_norm"])])
    return out


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack tensors; strings and other values become lists. Pairs collate element-wise."""
    if isinstance(samples[0], tuple):
        return tuple(collate(list(group)) for group in zip(*samples))
    out: dict[str, Any] = {}
    for key in samples[0]:
        values = [s[key] for s in samples]
        out[key] = torch.stack(values) if isinstance(values[0], torch.Tensor) else values
    return out
