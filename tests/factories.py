"""Seeded builders of valid test objects (records, poses) for the unit tests."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from nova_data.contract import Contract


def make_record(
    contract: Contract, seed: int = 0, dims: dict[str, int] | None = None
) -> dict[str, Any]:
    """A record that conforms to ``contract`` at ``dims``, filled with seeded values."""
    rng = np.random.default_rng(seed)
    d = contract.resolve_dims(dims)
    image = rng.integers(0, 255, (d["image_height"], d["image_width"], 3), dtype=np.uint8)
    depth = (rng.uniform(1, 80, (d["depth_height"], d["depth_width"])) * 256).astype(np.uint16)
    ok_jpeg, jpeg = cv2.imencode(".jpg", image)
    ok_png, png = cv2.imencode(".png", depth)
    assert ok_jpeg and ok_png
    g = d["depth_grid"]
    return {
        "record_id": f"synthetic/log-{seed}/ep-0/{seed:06d}",
        "dataset": "synthetic",
        "split": "train",
        "log_id": f"log-{seed}",
        "scene_id": "scene-0001",
        "episode_id": "ep-0",
        "frame_index": seed,
        "timestamp_us": 1_533_151_603_547_590 + seed,
        "source_file": "samples/CAM_FRONT/x.jpg",
        "converter_version": "0.1.0",
        "config_hash": "0123456789abcdef",
        "ego_pose": np.array([1.0, 2.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        "ego_dimensions_m": np.array([4.084, 1.73, 0.657], np.float32),
        "camera_jpeg": jpeg.tobytes(),
        "camera_intrinsics": np.eye(3, dtype=np.float32).ravel(),
        "camera_size_original": np.array([1600, 900], dtype=np.int32),
        "camera_timestamp_us": 1_533_151_603_512_404,
        "camera_from_ego": np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
        "depth_u16": png.tobytes(),
        "depth_intrinsics": np.eye(3, dtype=np.float32).ravel(),
        "depth_valid": rng.random((d["depth_height"], d["depth_width"])) > 0.5,
        "depth_tokens": rng.uniform(0, 50, (g, g)).astype(np.float32),
        "depth_coverage": rng.uniform(0, 1, (g, g)).astype(np.float32),
        "map_bits": rng.random((d["map_layers"], d["map_size"], d["map_size"])) > 0.7,
        "map_resolution_m": np.float32(50.0 / d["map_size"]),
        "map_available": True,
        "depth_available": True,
        "goal_east_m": np.float32(3.5),
        "goal_north_m": np.float32(-10.25),
        "goal_yaw_deg": np.float32(-12.0),
        "goal_prompt": "<goal> east=3.5m, north=-10.2m, yaw=-12° </goal>",
        "goal_token_ids": np.arange(d["goal_k"], dtype=np.int32),
        "goal_command": np.int8(2),
        "goal_intent": np.int8(1),
        "goal_route_turn": np.int8(1),
        "goal_route_distance_m": np.float32(42.5),
        "steer_rad": np.float32(0.01),
        "steer_can_rad": None,
        "speed_mps": np.float32(5.0),
        "speed_norm": np.float32(0.25),
        "past_speed_mps": np.full(d["past_steps"], 3.75, dtype=np.float32),
        "future_xyyaw": rng.normal(size=(d["future_steps"], 3)).astype(np.float32),
        "future_valid": np.ones(d["future_steps"], dtype=bool),
        "agents": [
            {
                "track_id": "a1",
                "category": "vehicle.car",
                "x_m": 10.0,
                "y_m": 1.5,
                "z_m": 0.75,
                "length_m": 4.5,
                "width_m": 1.875,
                "height_m": 1.625,
                "yaw_rad": 0.125,
                "vx_mps": 3.0,
                "vy_mps": 0.0,
            }
        ],
        "agents_available": True,
        "light_ahead": None,
        "occupancy_bits": rng.random((d["occupancy_layers"], d["map_size"], d["map_size"])) > 0.9,
        "episode_goal_pose": np.array([100.0, 200.0, 0.5]),
        "route_length_m": np.float32(120.0),
        "is_first": seed == 0,
        "is_last": False,
        "prev_record_id": None if seed == 0 else f"synthetic/log-{seed}/ep-0/{seed - 1:06d}",
        "rationale": "keeping speed: road clear",
        "rationale_templated": True,
        "rationale_token_ids": np.zeros(d["rationale_k"], dtype=np.int32),
        # The end-to-end planning labels: null outside WOD-E2E.
        "source_frame_name": None,
        "source_future_xy": None,
        "rated_xy": None,
        "rated_scores": None,
        "rated_points": None,
        "rated_entries": None,
        "source_speed_mps": None,
        "scenario_cluster": None,
    }
