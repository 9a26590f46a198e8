"""Kinematic bicycle model about the rear axle.

State (x_m, y_m, yaw_rad); inputs road-wheel steering ``steer_rad`` (positive = left)
and speed ``speed_mps``. ``yaw_rate = speed * tan(steer) / wheelbase``. Each step holds
the inputs constant and integrates the resulting arc exactly, so constant steering traces
a circle of radius ``wheelbase / tan(steer)`` with no discretisation drift.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nova_data.errors import GeometryError
from nova_data.geometry._checks import FloatArray, as_float64

__all__ = [
    "bicycle_rollout",
    "curvature_from_steering",
    "steering_from_curvature",
    "steering_from_yaw_rate",
]

# Curvatures below this (1/m) are integrated as straight lines to avoid 0/0.
_STRAIGHT_CURVATURE = 1e-9


def _check_wheelbase(wheelbase_m: float) -> float:
    if not (math.isfinite(wheelbase_m) and wheelbase_m > 0):
        raise GeometryError(f"wheelbase_m: must be a positive finite length, got {wheelbase_m}")
    return float(wheelbase_m)


def steering_from_curvature(curvature_per_m: Any, wheelbase_m: float) -> Any:
    """Road-wheel angle (rad) that follows a path of curvature (1/m): ``atan(L * kappa)``."""
    return np.arctan(_check_wheelbase(wheelbase_m) * np.asarray(curvature_per_m, dtype=np.float64))


def curvature_from_steering(steer_rad: Any, wheelbase_m: float) -> Any:
    """Path curvature (1/m) of a road-wheel angle: ``tan(steer) / L``."""
    return np.tan(np.asarray(steer_rad, dtype=np.float64)) / _check_wheelbase(wheelbase_m)


def steering_from_yaw_rate(
    yaw_rate_rps: Any, speed_mps: Any, wheelbase_m: float, *, min_speed_mps: float = 1.0
) -> Any:
    """Road-wheel angle (rad) from yaw rate (rad/s) and speed (m/s).

    Curvature = yaw_rate / speed is ill-conditioned when nearly stopped, so below
    ``min_speed_mps`` the speed is clamped to ``min_speed_mps`` (the angle shrinks toward
    zero rather than exploding). Arrays broadcast.
    """
    speed = np.maximum(np.abs(np.asarray(speed_mps, dtype=np.float64)), min_speed_mps)
    return steering_from_curvature(np.asarray(yaw_rate_rps, dtype=np.float64) / speed, wheelbase_m)


def bicycle_rollout(
    start_xy_yaw: Any,
    steer_rad: Any,
    speed_mps: Any,
    *,
    wheelbase_m: float,
    dt_s: float,
    steps: int | None = None,
) -> FloatArray:
    """Roll the bicycle model forward.

    Args:
        start_xy_yaw: (3,) start state (x m, y m, yaw rad).
        steer_rad: scalar or (T,) road-wheel angles, held for each step.
        speed_mps: scalar or (T,) speeds, held for each step.
        wheelbase_m: rear-to-front axle distance, metres.
        dt_s: step length, seconds.
        steps: T when both inputs are scalars.

    Returns:
        (T + 1, 3) float64 states, the first being the start.
    """
    start = as_float64("start_xy_yaw", start_xy_yaw, (3,))
    wheelbase = _check_wheelbase(wheelbase_m)
    steer = np.atleast_1d(np.asarray(steer_rad, dtype=np.float64))
    speed = np.atleast_1d(np.asarray(speed_mps, dtype=np.float64))
    n = steps if steps is not None else max(steer.size, speed.size)
    steer = np.broadcast_to(steer, (n,)) if steer.size == 1 else steer
    speed = np.broadcast_to(speed, (n,)) if speed.size == 1 else speed
    if steer.shape != (n,) or speed.shape != (n,):
        raise GeometryError(f"steer/speed: expected scalars or ({n},) arrays")
    if not (np.all(np.isfinite(steer)) and np.all(np.isfinite(speed)) and dt_s > 0):
        raise GeometryError("bicycle_rollout: non-finite input or non-positive dt_s")
    out = np.empty((n + 1, 3), dtype=np.float64)
    out[0] = start
    x, y, yaw = start
    for i in range(n):
        distance = speed[i] * dt_s
        kappa = math.tan(steer[i]) / wheelbase
        if abs(kappa) < _STRAIGHT_CURVATURE:
            x += distance * math.cos(yaw)
            y += distance * math.sin(yaw)
        else:
            new_yaw = yaw + distance * kappa
            x += (math.sin(new_yaw) - math.sin(yaw)) / kappa
            y += (math.cos(yaw) - math.cos(new_yaw)) / kappa
            yaw = new_yaw
        out[i + 1] = (x, y, yaw)
    return out
