"""nuScenes CAN bus expansion files of a synthetic drive (can_bus/scene-NNNN_<msg>.json).

Every message type of the real expansion (see shared/reference/nuscenes-format.md and the
devkit's CAN bus README): ms_imu, steeranglefeedback and zoe_veh_info at 100 Hz, pose at
50 Hz, vehicle_monitor at 2 Hz, zoesensors at 800 Hz, plus the derived route and meta.

Clock: ``utime`` is on the tables' microsecond clock (``start_us + round(t_s * 1e6)``, as
sample_data and ego_pose timestamps), and every rate's grid passes through the LiDAR key
frames, so at a key frame the nearest CAN pose is the ego_pose itself.

Steering is the steering-wheel angle, the road-wheel angle times ``STEERING_RATIO``
(nuScenes publishes no ratio; this one is the town's own, see docs/synthetic-town.md),
positive to the left. Wheel speeds, pedals and torques are derived from the same ego
state (speed, acceleration, yaw rate, road-wheel angle) so that they agree with each other.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.geometry import quaternion_from_yaw
from nova_data.town.world.drive import DriveLog

__all__ = ["CAN_RATES_HZ", "STEERING_RATIO", "can_messages"]

STEERING_RATIO = 15.6
# Message rates of the real expansion (zoesensors runs at 794-973 Hz there).
CAN_RATES_HZ = {
    "ms_imu": 100.0,
    "pose": 50.0,
    "steeranglefeedback": 100.0,
    "vehicle_monitor": 2.0,
    "zoesensors": 800.0,
    "zoe_veh_info": 100.0,
}
# Renault Zoe: 195/55 R16 tyres (0.632 m diameter), 1.51 m track, 1,500 kg, 9.32:1 gear.
WHEEL_RADIUS_M = 0.316
TRACK_M = 1.51
MASS_KG = 1500.0
GEAR_RATIO = 9.32
STEER_OFFSET_DEG = -12.6  # zoe_veh_info.steer_offset_can ("typically -12.6")
ODOM_MODULO_CM = 124.0  # zoe_veh_info.odom: distance modulo the range the README gives
G_MPS2 = 9.81
# The steering-wheel range of steeranglefeedback, rad (README: [-7.7, 6.3]).
WHEEL_RANGE_RAD = (-7.7, 6.3)


def _grid(t0_s: float, t1_s: float, anchor_s: float, hz: float) -> NDArray[np.float64]:
    """Times in [t0_s, t1_s] at ``hz`` whose grid passes through ``anchor_s``."""
    dt = 1.0 / hz
    k0 = math.ceil((t0_s - anchor_s) / dt - 1e-9)
    k1 = math.floor((t1_s - anchor_s) / dt + 1e-9)
    return anchor_s + dt * np.arange(k0, k1 + 1)


def _states(log: DriveLog, t: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """The ego state at times ``t`` (s), linearly interpolated as ``DriveLog.ego_state``."""
    cols = ("x", "y", "yaw", "v", "delta", "a", "r")
    return {name: np.interp(t, log.t_s, log.ego[:, i]) for i, name in enumerate(cols)}


def _pedals(a: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(brake, throttle) fractions in [0, 1] from the longitudinal acceleration (m/s^2):
    the brake above 0.3 m/s^2 of deceleration (below it the motor's regeneration), the
    throttle for any positive acceleration."""
    brake = np.clip((-a - 0.3) / 6.0, 0.0, 1.0)
    throttle = np.clip(a / 3.0, 0.0, 1.0)
    return brake, throttle


def _wheel_rpm(s: dict[str, NDArray[np.float64]]) -> dict[str, NDArray[np.float64]]:
    """Wheel speeds (rpm) of a car rolling without slip: the rear wheels at the rear-axle
    speed plus / minus half the track times the yaw rate, the front wheels faster by
    1 / cos(road-wheel angle)."""
    v, r = s["v"], s["r"]
    per_mps = 60.0 / (2.0 * math.pi * WHEEL_RADIUS_M)
    front = 1.0 / np.maximum(np.cos(s["delta"]), 0.5)
    rl, rr = v - r * TRACK_M / 2, v + r * TRACK_M / 2
    return {
        "FL_wheel_speed": np.abs(rl * front) * per_mps,
        "FR_wheel_speed": np.abs(rr * front) * per_mps,
        "RL_wheel_speed": np.abs(rl) * per_mps,
        "RR_wheel_speed": np.abs(rr) * per_mps,
    }


def _steering_wheel_rad(s: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    return s["delta"] * STEERING_RATIO


def _steering_speed_dps(log: DriveLog, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """d(steering-wheel angle)/dt in deg/s at ``t``, by a 10 ms central difference."""
    h = 0.005
    ahead = np.interp(t + h, log.t_s, log.ego[:, 4])
    behind = np.interp(t - h, log.t_s, log.ego[:, 4])
    return np.degrees((ahead - behind) * STEERING_RATIO / (2 * h))


def _utimes(start_us: int, t: NDArray[np.float64]) -> list[int]:
    # np.rint rounds half to even, as Python's round() in the tables' timestamps.
    return [int(u) for u in start_us + np.rint(t * 1e6).astype(np.int64)]


def _quats(yaw: NDArray[np.float64]) -> list[list[float]]:
    return [[float(q) for q in quaternion_from_yaw(float(y))] for y in yaw]


def _pose(log: DriveLog, t, start_us: int) -> list[dict[str, Any]]:
    s = _states(log, t)
    quats = _quats(s["yaw"])
    return [
        {
            "utime": u,
            "pos": [float(s["x"][i]), float(s["y"][i]), 0.0],
            "orientation": quats[i],
            "vel": [float(s["v"][i]), 0.0, 0.0],
            "accel": [float(s["a"][i]), float(s["v"][i] * s["r"][i]), G_MPS2],
            "rotation_rate": [0.0, 0.0, float(s["r"][i])],
        }
        for i, u in enumerate(_utimes(start_us, t))
    ]


def _ms_imu(log: DriveLog, t, start_us: int) -> list[dict[str, Any]]:
    s = _states(log, t)
    quats = _quats(s["yaw"])
    return [
        {
            "utime": u,
            "linear_accel": [float(s["a"][i]), float(s["v"][i] * s["r"][i]), G_MPS2],
            "q": quats[i],
            "rotation_rate": [0.0, 0.0, float(s["r"][i])],
        }
        for i, u in enumerate(_utimes(start_us, t))
    ]


def _steeranglefeedback(log: DriveLog, t, start_us: int) -> list[dict[str, Any]]:
    wheel = _steering_wheel_rad(_states(log, t))
    return [{"utime": u, "value": float(wheel[i])} for i, u in enumerate(_utimes(start_us, t))]


def _vehicle_monitor(log: DriveLog, t, start_us: int) -> list[dict[str, Any]]:
    s = _states(log, t)
    brake, throttle = _pedals(s["a"])
    rpm = _wheel_rpm(s)
    wheel_deg = np.degrees(_steering_wheel_rad(s))
    speed_dps = _steering_speed_dps(log, t)
    return [
        {
            "utime": u,
            "steering": round(float(wheel_deg[i]), 1),
            "steering_speed": round(float(speed_dps[i]), 1),
            "vehicle_speed": round(float(s["v"][i] * 3.6), 2),
            "yaw_rate": round(math.degrees(float(s["r"][i])), 1),
            "brake": round(float(brake[i] * 126)),
            "brake_switch": 2 if brake[i] > 0 else 1,
            "throttle": round(float(throttle[i] * 1000)),
            "gear_position": 7,
            "left_signal": 0,
            "right_signal": 0,
            "rear_left_rpm": float(rpm["RL_wheel_speed"][i]),
            "rear_right_rpm": float(rpm["RR_wheel_speed"][i]),
            "battery_level": 80.0,
            "available_distance": 150.0,
        }
        for i, u in enumerate(_utimes(start_us, t))
    ]


def _zoe_veh_info(log: DriveLog, t, start_us: int) -> list[dict[str, Any]]:
    s = _states(log, t)
    brake, throttle = _pedals(s["a"])
    rpm = {k: np.round(v / 0.0417) * 0.0417 for k, v in _wheel_rpm(s).items()}
    # Distance along the path, by the trapezoid rule on the speed at the message times.
    dist_m = np.concatenate([[0.0], np.cumsum(np.diff(t) * (s["v"][1:] + s["v"][:-1]) / 2)])
    torque = MASS_KG * s["a"] * WHEEL_RADIUS_M / GEAR_RATIO
    regen = np.clip(-s["a"] / 0.3, 0.0, 1.0) * (brake == 0)
    steer_deg = np.degrees(_steering_wheel_rad(s))
    out = []
    for i, u in enumerate(_utimes(start_us, t)):
        corrected = round(float(steer_deg[i]), 1)
        out.append(
            {
                "utime": u,
                **{k: float(v[i]) for k, v in rpm.items()},
                "left_solar": 60,
                "longitudinal_accel": round(float(s["a"][i]) / 0.05) * 0.05,
                "meanEffTorque": round(float(torque[i]) * 2) / 2,
                "odom": round(float(dist_m[i] * 100.0) % ODOM_MODULO_CM),
                "odom_speed": float(s["v"][i] * 3.6),
                "pedal_cc": round(float(throttle[i] * 1000)),
                "regen": round(float(regen[i] * 100)),
                "requestedTorqueAfterProc": round(float(torque[i]) * 2) / 2,
                "right_solar": 60,
                "steer_corrected": corrected,
                "steer_offset_can": STEER_OFFSET_DEG,
                "steer_raw": round(corrected - STEER_OFFSET_DEG, 1),
                "transversal_accel": round(float(s["v"][i] * s["r"][i] / G_MPS2) / 0.004) * 0.004,
            }
        )
    return out


def _zoesensors(log: DriveLog, t, start_us: int) -> list[dict[str, Any]]:
    s = _states(log, t)
    brake, throttle = _pedals(s["a"])
    lo, hi = WHEEL_RANGE_RAD
    steer = np.clip((_steering_wheel_rad(s) - lo) / (hi - lo), 0.0, 1.0)
    b = 0.166 + brake * (0.631 - 0.166)
    st = 0.176 + steer * (0.252 - 0.176)
    th = 0.105 + throttle * (0.411 - 0.105)
    return [
        {
            "utime": u,
            "brake_sensor": float(b[i]),
            "steering_sensor": float(st[i]),
            "throttle_sensor": float(th[i]),
        }
        for i, u in enumerate(_utimes(start_us, t))
    ]


_WRITERS = {
    "ms_imu": _ms_imu,
    "pose": _pose,
    "steeranglefeedback": _steeranglefeedback,
    "vehicle_monitor": _vehicle_monitor,
    "zoesensors": _zoesensors,
    "zoe_veh_info": _zoe_veh_info,
}


def _var_stats(messages: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per field: max / mean / min / std of the values and of consecutive differences
    (vectors pooled over their components), as the real meta files give them."""
    out = {}
    for key in messages[0]:
        if key == "utime":
            continue
        values = np.array([m[key] for m in messages], np.float64).reshape(len(messages), -1)
        diffs = np.diff(values, axis=0) if len(values) > 1 else np.zeros((1, values.shape[1]))
        stats = {}
        for suffix, arr in (("", values), ("_diff", diffs)):
            stats.update(
                {
                    f"max{suffix}": float(arr.max()),
                    f"mean{suffix}": float(arr.mean()),
                    f"min{suffix}": float(arr.min()),
                    f"std{suffix}": float(arr.std()),
                }
            )
        out[key] = dict(sorted(stats.items()))
    return out


def _meta(messages: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    meta = {}
    for name, msgs in messages.items():
        span = (msgs[-1]["utime"] - msgs[0]["utime"]) / 1e6
        meta[name] = {
            "message_count": len(msgs),
            "message_freq": (len(msgs) - 1) / span if span > 0 else 0.0,
            "timespan": span,
            "var_stats": _var_stats(msgs),
        }
    return meta


def can_messages(
    log: DriveLog, start_us: int, t0_s: float, t1_s: float, anchor_s: float
) -> dict[str, Any]:
    """message name -> JSON-ready content for the scene spanning [t0_s, t1_s] of ``log``.

    ``start_us``: the tables' timestamp of scene time 0; ``anchor_s``: a LiDAR key-frame
    time, which every message grid passes through.
    """
    messages = {
        name: writer(log, _grid(t0_s, t1_s, anchor_s, CAN_RATES_HZ[name]), start_us)
        for name, writer in _WRITERS.items()
    }
    # The baseline route: the planned route at about 1 m spacing (the real one is ~50 Hz
    # of the drive, starting ~50 m before the scene).
    route = [[float(x), float(y)] for x, y in log.route_xy[::10]]
    return {**messages, "route": route, "meta": _meta(messages)}
