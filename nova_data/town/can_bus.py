"""nuScenes CAN bus expansion files of a synthetic drive (can_bus/scene-NNNN_<msg>.json).

Messages and units as in nuScenes: pose 50 Hz, steeranglefeedback and ms_imu 100 Hz,
vehicle_monitor 2 Hz, plus route and meta. Steering is the steering-wheel angle, the
road-wheel angle times ``STEERING_RATIO`` (nuScenes publishes no ratio; this one is the
town's own and is written in the meta file), positive to the left.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nova_data.geometry import quaternion_from_yaw
from nova_data.town.drive import DriveLog

__all__ = ["STEERING_RATIO", "can_messages"]

STEERING_RATIO = 15.6


def _times(t0_s: float, t1_s: float, hz: float) -> np.ndarray:
    return np.arange(t0_s, t1_s + 1e-9, 1.0 / hz)


def can_messages(log: DriveLog, start_us: int, t0_s: float, t1_s: float) -> dict[str, Any]:
    """message name -> JSON-ready content for the scene spanning [t0_s, t1_s] of ``log``."""

    def utime(t: float) -> int:
        return start_us + round((t - t0_s) * 1e6)

    pose, steer, imu, monitor = [], [], [], []
    for t in _times(t0_s, t1_s, 50.0):
        x, y, yaw, v, _, a, r = log.ego_state(float(t))
        pose.append(
            {
                "utime": utime(t),
                "pos": [float(x), float(y), 0.0],
                "orientation": [float(q) for q in quaternion_from_yaw(float(yaw))],
                "vel": [float(v), 0.0, 0.0],
                "accel": [float(a), float(v * r), 9.81],
                "rotation_rate": [0.0, 0.0, float(r)],
            }
        )
    for t in _times(t0_s, t1_s, 100.0):
        _, _, yaw, v, delta, a, r = log.ego_state(float(t))
        steer.append({"utime": utime(t), "value": float(delta * STEERING_RATIO)})
        imu.append(
            {
                "utime": utime(t),
                "linear_accel": [float(a), float(v * r), 9.81],
                "q": [float(q) for q in quaternion_from_yaw(float(yaw))],
                "rotation_rate": [0.0, 0.0, float(r)],
            }
        )
    for t in _times(t0_s, t1_s, 2.0):
        _, _, _, v, delta, a, r = log.ego_state(float(t))
        monitor.append(
            {
                "utime": utime(t),
                "steering": math.degrees(delta * STEERING_RATIO),
                "steering_speed": 0.0,
                "vehicle_speed": float(v * 3.6),
                "yaw_rate": math.degrees(float(r)),
                "brake": float(max(-a, 0.0) * 10),
                "brake_switch": int(a < -0.3) + 1,
                "throttle": float(max(a, 0.0) * 100),
                "gear_position": 7,
                "left_signal": 0,
                "right_signal": 0,
                "rear_left_rpm": 0.0,
                "rear_right_rpm": 0.0,
                "battery_level": 80.0,
                "available_distance": 150.0,
            }
        )
    route = [[float(x), float(y)] for x, y in log.route_xy[::10]]
    msgs = {"pose": pose, "steeranglefeedback": steer, "ms_imu": imu, "vehicle_monitor": monitor}
    meta = {
        name: {"message_count": len(m), "frequency": hz, "timespan": t1_s - t0_s}
        for (name, m), hz in zip(msgs.items(), (50.0, 100.0, 100.0, 2.0))
    }
    meta["steering_ratio"] = STEERING_RATIO
    return {**msgs, "route": route, "meta": meta}
