"""WOD-E2E's Rater Feedback Score (RFS) of one planned trajectory, as published.

The definition (waymo-open-dataset rater_feedback_utils.py, April 2025; summarised in
shared/reference/wod-e2e-format.md section 8), for 20 waypoints at 4 Hz (0.25-5 s) in the
frame's ego frame (x forward, y left, m):

1. The rated trajectories are made exactly 3 (cut, or the last repeated with its score)
   and each exactly 20 points (cut, or its last point repeated): :func:`normalize_rated`.
2. Along each rated trajectory, step k's longitudinal direction is its displacement from
   the point before (the origin before the first); a zero step keeps the previous
   direction (+x at the first); lateral is that direction turned 90 degrees left.
3. At 3 s and 5 s (waypoints 12 and 20) the prediction minus the rated point splits into
   |longitudinal| and |lateral| distances, divided by the trust region's half sizes:
   lateral 1.0 m and 1.8 m, longitudinal four times those, all scaled by
   ``clip(0.5 + 0.5 (v0 - 1.4) / 9.6, 0.5, 1)`` with v0 the speed at the frame (m/s).
4. d = the larger of the two; the pair scores ``rater score * 0.1 ** max(d - 1, 0)``.
5. At each checkpoint the best rated trajectory counts; the frame's score is the mean of
   the two checkpoints, raised to at least 4.0 when no single rated trajectory holds the
   prediction inside its region at both checkpoints.

Placeholders (score -1, no points) are not ratings: the caller drops them first.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CHECKPOINT_STEPS",
    "RATED_COUNT",
    "RATED_STEPS",
    "frame_rfs",
    "normalize_rated",
    "trust_scale",
]

RATED_COUNT = 3
RATED_STEPS = 20  # 5 s at 4 Hz
CHECKPOINT_STEPS = (11, 19)  # array indices of the 3 s and 5 s waypoints
LATERAL_HALF_M = (1.0, 1.8)
LONGITUDINAL_FACTOR = 4.0
DECAY = 0.1
FLOOR_OUTSIDE = 4.0


def normalize_rated(
    trajectories: list[NDArray], scores: list[float]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """(3, 20, 2) trajectories, (3,) scores and (3,) original point counts (0 for a copy
    made to reach three) from 1-3+ valid rated trajectories, each (n, 2) with n >= 1."""
    if not trajectories or len(trajectories) != len(scores):
        raise ValueError("normalize_rated needs one score per trajectory, at least one")
    kept = [np.asarray(t, np.float64).reshape(-1, 2) for t in trajectories[:RATED_COUNT]]
    kept_scores = [float(s) for s in scores[:RATED_COUNT]]
    points = [len(t) for t in kept]
    while len(kept) < RATED_COUNT:
        kept.append(kept[-1])
        kept_scores.append(kept_scores[-1])
        points.append(0)
    out = np.zeros((RATED_COUNT, RATED_STEPS, 2))
    for k, t in enumerate(kept):
        if len(t) == 0:
            raise ValueError("a rated trajectory without points")
        t = t[:RATED_STEPS]
        out[k, : len(t)] = t
        out[k, len(t) :] = t[-1]
    return out, np.array(kept_scores), np.array(points, np.int64)


def trust_scale(speed_mps: float) -> float:
    """The trust region's size factor at the frame's speed (0.5 below 1.4 m/s, 1 above 11)."""
    return float(np.clip(0.5 + 0.5 * (speed_mps - 1.4) / (11.0 - 1.4), 0.5, 1.0))


def _directions(rated: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(K, 20, 2) unit longitudinal and lateral directions of each step of each rated
    trajectory. The arithmetic is the published code's, operation for operation (a zero
    step carries the previous displacement, +x at the first; each direction divided by its
    ``np.linalg.norm``), so the scores agree with it to the last bit."""
    steps = np.diff(np.concatenate([np.zeros((len(rated), 1, 2)), rated], axis=1), axis=1)
    still = np.linalg.norm(steps, axis=-1) == 0
    lng = steps.copy()
    lng[:, 0] = np.where(still[:, :1], [1.0, 0.0], lng[:, 0])
    for j in range(1, lng.shape[1]):
        lng[:, j] = np.where(still[:, j : j + 1], lng[:, j - 1], lng[:, j])
    lat = np.stack([lng[..., 1] * -1, lng[..., 0]], axis=-1)
    lng = lng / np.linalg.norm(lng, axis=-1, keepdims=True)
    lat = lat / np.linalg.norm(lat, axis=-1, keepdims=True)
    return lng, lat


def frame_rfs(
    prediction_xy: NDArray,
    rated_xy: NDArray,
    rated_scores: NDArray,
    speed_mps: float,
) -> tuple[float, bool]:
    """(score 0-10, whether one rated trajectory holds the prediction inside its trust
    region at both checkpoints) of one (20, 2) prediction against (3, 20, 2) rated
    trajectories (already normalized) and their (3,) scores, at speed ``speed_mps``."""
    pred = np.asarray(prediction_xy, np.float64)
    rated = np.asarray(rated_xy, np.float64)
    scores = np.asarray(rated_scores, np.float64)
    if pred.shape != (RATED_STEPS, 2):
        raise ValueError(f"prediction: expected ({RATED_STEPS}, 2) waypoints, got {pred.shape}")
    lng_dir, lat_dir = _directions(rated)
    scale = trust_scale(speed_mps)
    normalized = np.zeros((len(rated), len(CHECKPOINT_STEPS)))
    for c, (step, lat_half) in enumerate(zip(CHECKPOINT_STEPS, LATERAL_HALF_M)):
        delta = pred[step] - rated[:, step]
        lng = np.abs(np.sum(lng_dir[:, step] * delta, axis=-1))
        lat = np.abs(np.sum(lat_dir[:, step] * delta, axis=-1))
        lat_m = scale * (lat_half * 1.0)  # the published order: scale times the base
        lng_m = scale * (lat_half * LONGITUDINAL_FACTOR)
        normalized[:, c] = np.maximum(lng / lng_m, lat / lat_m)
    inside = bool(np.any(np.all(normalized <= 1.0, axis=1)))
    pair = scores[:, None] * DECAY ** np.maximum(normalized - 1.0, 0.0)
    score = float(pair.max(axis=0).mean())
    if not inside:
        score = max(score, FLOOR_OUTSIDE)
    return score, inside
