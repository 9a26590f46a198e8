"""One world frame for a WOD-E2E sequence, rebuilt from its frames' own trajectories.

WOD-E2E gives no pose: each frame states the ego's past (-3.75..0 s) and future
(0.25..5 s) positions at 4 Hz in its own ego frame (x forward, y left, rear axle). Frame
k + 1 is 0.1 s per index after frame k, so its trajectory, shifted by that time, is frame
k's trajectory seen from another pose: the 2-D rigid transform between them is the
least-squares fit (Kabsch) of frame k + 1's points to frame k's, interpolated at the same
times. Chaining the fits places every frame in the first frame's ego frame (the sequence's
world frame). A fit whose residual is large (the frames do not describe one drive) is an
error naming both frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.errors import SourceError

__all__ = ["FRAME_DT_S", "STATE_DT_S", "Samples", "chain_poses", "relative_pose", "samples_of"]

FRAME_DT_S = 0.1  # frame index step (10 Hz camera sequence)
STATE_DT_S = 0.25  # past / future states (4 Hz)
MAX_GAP_S = 2.0  # frames further apart share too little trajectory to align
MAX_RMS_M = 2.0  # a fit worse than this: the frames are not one drive


@dataclass(frozen=True)
class Samples:
    """A frame's trajectory: ``t_s`` (M,) float64 s from the frame, increasing, and ``xy``
    (M, 2) float64 m in its ego frame; the origin at t = 0 is always one of them."""

    t_s: NDArray[np.float64]
    xy: NDArray[np.float64]


def samples_of(past_xy: NDArray | None, future_xy: NDArray | None) -> Samples:
    """Past states (oldest first, the last at t = 0) and future states (0.25 s on), each
    (N, 2) or None, as one time-ordered :class:`Samples`."""
    times, points = [np.zeros(1)], [np.zeros((1, 2))]
    if past_xy is not None and len(past_xy) > 1:
        n = len(past_xy)
        times.insert(0, -STATE_DT_S * np.arange(n - 1, 0, -1))
        points.insert(0, np.asarray(past_xy[:-1], np.float64))
    if future_xy is not None and len(future_xy):
        times.append(STATE_DT_S * np.arange(1, len(future_xy) + 1))
        points.append(np.asarray(future_xy, np.float64))
    return Samples(np.concatenate(times), np.concatenate(points))


def relative_pose(prev: Samples, nxt: Samples, dt_s: float) -> tuple[NDArray, float]:
    """(3,) x, y, yaw of the later frame in the earlier frame's ego frame (m, rad), and the
    fit's RMS residual (m): ``nxt`` is ``dt_s`` later than ``prev``."""
    t = nxt.t_s + dt_s
    inside = (t >= prev.t_s[0]) & (t <= prev.t_s[-1])
    if inside.sum() < 2:
        raise ValueError("the frames share under two trajectory times")
    q = nxt.xy[inside]
    p = _hermite(prev.t_s, prev.xy, t[inside])
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    dp, dq = p - pc, q - qc
    spread = float(np.sqrt((dq**2).sum(axis=1).mean()))
    if spread < 0.05:  # standing still: the heading cannot be fitted and does not change
        theta = 0.0
    else:
        cross = float((dq[:, 0] * dp[:, 1] - dq[:, 1] * dp[:, 0]).sum())
        dot = float((dq * dp).sum())
        theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    shift = pc - R @ qc
    rms = float(np.sqrt((((q @ R.T) + shift - p) ** 2).sum(axis=1).mean()))
    return np.array([shift[0], shift[1], theta]), rms


def _hermite(t: NDArray, xy: NDArray, at: NDArray) -> NDArray[np.float64]:
    """(len(at), 2) cubic Hermite interpolation of (M, 2) ``xy`` sampled at ``t`` with
    finite-difference slopes: the states are 0.25 s apart and the frames 0.1 s, so a
    straight line between states would bend every accelerating or turning path."""
    slope = np.gradient(xy, t, axis=0)
    k = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 2)
    h = t[k + 1] - t[k]
    u = ((at - t[k]) / h)[:, None]
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return (
        h00 * xy[k]
        + h10 * h[:, None] * slope[k]
        + h01 * xy[k + 1]
        + h11 * h[:, None] * slope[k + 1]
    )


def chain_poses(
    samples: list[Samples], frame_indices: list[int], sequence: str
) -> NDArray[np.float64]:
    """(K, 3) x, y, yaw (m, rad, unwrapped) of each frame in the first frame's ego frame."""
    poses = np.zeros((len(samples), 3))
    for k in range(1, len(samples)):
        a, b = frame_indices[k - 1], frame_indices[k]
        dt = (b - a) * FRAME_DT_S
        if dt > MAX_GAP_S:
            raise SourceError(
                f"sequence {sequence}: frames {a} and {b} are {dt:.1f} s apart "
                f"(more than {MAX_GAP_S:g} s): their trajectories cannot be aligned"
            )
        try:
            rel, rms = relative_pose(samples[k - 1], samples[k], dt)
        except ValueError as exc:
            raise SourceError(f"sequence {sequence}: frames {a} and {b}: {exc}") from None
        if rms > MAX_RMS_M:
            raise SourceError(
                f"sequence {sequence}: the trajectories of frames {a} and {b} do not line up "
                f"(RMS {rms:.2f} m after the best fit): not one drive"
            )
        x, y, yaw = poses[k - 1]
        c, s = math.cos(yaw), math.sin(yaw)
        poses[k] = (x + c * rel[0] - s * rel[1], y + s * rel[0] + c * rel[1], yaw + rel[2])
    return poses


def to_world(pose: NDArray, xy: NDArray) -> NDArray[np.float64]:
    """(N, 2) ego-frame points of a frame at ``pose`` (x, y, yaw) in the world frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return np.stack(
        [pose[0] + c * xy[:, 0] - s * xy[:, 1], pose[1] + s * xy[:, 0] + c * xy[:, 1]], 1
    )
