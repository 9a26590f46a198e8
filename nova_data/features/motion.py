"""Expert actions and the future trajectory from the ego path, the same for every source.

Speed and yaw rate come from central differences of the full-rate ego track (positions
and unwrapped yaw), smoothed over ``smooth_s``; road-wheel steering is
``atan(wheelbase * yaw_rate / max(speed, min_speed))`` (geometry.steering_from_yaw_rate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.config.settings import setting
from nova_data.geometry import steering_from_yaw_rate, wrap_angle
from nova_data.log_objects import PoseTrack

__all__ = [
    "MotionConfig",
    "TrackKinematics",
    "future_trajectory",
    "past_speeds",
    "track_kinematics",
]


@dataclass(frozen=True)
class MotionConfig:
    """How actions, the future and the past speeds are derived from the ego path."""

    smooth_s: float = setting(0.3, "Smoothing window of the path, s.", low=0.0, cli=None)
    min_speed_mps: float = setting(
        1.0, "Below this speed steering is held, m/s.", low=0.0, cli=None
    )
    v_max_mps: float = setting(15.0, "speed_norm's 1.0, m/s.", low=1e-3, cli=None)
    future_steps: int = setting(8, "Future trajectory steps.", low=1, cli=None)
    future_dt_s: float = setting(0.5, "Future trajectory step, s.", low=1e-3, cli=None)
    past_steps: int = setting(10, "Past speed steps.", low=1, cli=None)
    past_dt_s: float = setting(0.5, "Past speed step, s.", low=1e-3, cli=None)


@dataclass(frozen=True)
class TrackKinematics:
    """Per track sample: t_s (T,) seconds from the first, speed (T,) m/s, yaw_rate (T,)
    rad/s, steer (T,) rad road-wheel; xy (T, 2) m and yaw (T,) rad unwrapped."""

    t_s: NDArray[np.float64]
    xy: NDArray[np.float64]
    yaw: NDArray[np.float64]
    speed: NDArray[np.float64]
    yaw_rate: NDArray[np.float64]
    steer: NDArray[np.float64]
    t0_us: int

    def at(self, timestamp_us: int) -> tuple[float, float]:
        """(steer rad, speed m/s) interpolated at ``timestamp_us``."""
        t = (timestamp_us - self.t0_us) / 1e6
        return float(np.interp(t, self.t_s, self.steer)), float(np.interp(t, self.t_s, self.speed))


def _smooth(values: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    if window <= 1 or len(values) < window:
        return values
    pad = window // 2
    padded = np.pad(values, pad, mode="edge")
    return np.convolve(padded, np.ones(window) / window, mode="valid")[: len(values)]


def track_kinematics(track: PoseTrack, wheelbase_m: float, cfg: MotionConfig) -> TrackKinematics:
    t = (track.timestamps_us - track.timestamps_us[0]) / 1e6
    xy = track.xyz_m[:, :2]
    yaw = np.unwrap(track.yaw_rad)
    if len(t) < 3:
        zeros = np.zeros(len(t))
        return TrackKinematics(t, xy, yaw, zeros, zeros, zeros, int(track.timestamps_us[0]))
    vel = np.gradient(xy, t, axis=0)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    speed = np.maximum(np.einsum("ij,ij->i", vel, heading), 0.0)  # forward speed
    yaw_rate = np.gradient(yaw, t)
    window = max(1, round(cfg.smooth_s / max(np.median(np.diff(t)), 1e-3)))
    speed, yaw_rate = _smooth(speed, window), _smooth(yaw_rate, window)
    steer = steering_from_yaw_rate(yaw_rate, speed, wheelbase_m, min_speed_mps=cfg.min_speed_mps)
    return TrackKinematics(
        t, xy, yaw, speed, yaw_rate, np.asarray(steer), int(track.timestamps_us[0])
    )


def future_trajectory(
    kin: TrackKinematics, timestamp_us: int, cfg: MotionConfig
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """(steps, 3) x, y, yaw of the ego at t + k * dt (k = 1..steps) in the ego frame at t,
    and (steps,) validity (inside the track); invalid steps are zeros."""
    t = (timestamp_us - kin.t0_us) / 1e6
    x0, y0 = np.interp(t, kin.t_s, kin.xy[:, 0]), np.interp(t, kin.t_s, kin.xy[:, 1])
    yaw0 = np.interp(t, kin.t_s, kin.yaw)
    times = t + cfg.future_dt_s * np.arange(1, cfg.future_steps + 1)
    valid = times <= kin.t_s[-1] + 1e-6
    fx, fy = (
        np.interp(times, kin.t_s, kin.xy[:, 0]) - x0,
        np.interp(times, kin.t_s, kin.xy[:, 1]) - y0,
    )
    c, s = np.cos(yaw0), np.sin(yaw0)
    out = np.stack(
        [c * fx + s * fy, -s * fx + c * fy, wrap_angle(np.interp(times, kin.t_s, kin.yaw) - yaw0)],
        1,
    )
    out[~valid] = 0.0
    return out.astype(np.float32), valid


def past_speeds(
    t_s: NDArray[np.float64], speed_mps: NDArray[np.float64], now_s: float, cfg: MotionConfig
) -> NDArray[np.float32]:
    """(past_steps,) float32 m/s: the speed at ``now_s - k * past_dt_s``, k = 1..past_steps,
    linearly interpolated in the samples ``t_s`` (s, increasing) / ``speed_mps``; times
    before the first sample take its speed.

    One definition for both sides: build-shards passes the smoothed ego track
    (:class:`TrackKinematics`), the closed loop the speeds it has driven so far, so a model
    sees the same ego history in training and when it drives.
    """
    times = now_s - cfg.past_dt_s * np.arange(1, cfg.past_steps + 1)
    return np.interp(times, t_s, speed_mps).astype(np.float32)
