"""Our Rater Feedback Score against Waymo's published one on random frames.

    python tools/compare_rfs_official.py --official PATH/rater_feedback_utils.py \\
        --frames 20000 --seed 0

``--official`` is waymo-open-dataset's src/waymo_open_dataset/metrics/python/
rater_feedback_utils.py (numpy only; read from where it is, never copied into this
project). Each frame draws 1-4 rated trajectories of 1-25 points (steps of about 1.5 m,
15 % of them standing still), scores 0-10, a speed of 0-20 m/s and a prediction near one
rated trajectory (noise of 0.2, 1 or 3 m; 2 % exact copies, which sit on a region's
edge), then scores it with :func:`nova_data.features.rater_feedback.frame_rfs` and with
``get_rater_feedback_score`` and counts the frames whose scores differ at all.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import numpy as np

from nova_data.features.rater_feedback import frame_rfs, normalize_rated


def _official(path: Path):
    spec = importlib.util.spec_from_file_location("rater_feedback_utils", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_rater_feedback_score


def _frame(rng: np.random.Generator):
    trajectories, scores = [], []
    for _ in range(int(rng.integers(1, 5))):
        n = int(rng.integers(1, 26))
        steps = rng.normal([1.5, 0.0], [1.0, 0.5], (n, 2))
        steps[rng.random(n) < 0.15] = 0.0
        trajectories.append(np.cumsum(steps, axis=0))
        scores.append(float(rng.integers(0, 11)))
    rated, rated_scores, _ = normalize_rated(trajectories, scores)
    base = rated[int(rng.integers(len(rated)))]
    pred = base + rng.normal(0.0, rng.choice([0.2, 1.0, 3.0]), base.shape)
    if rng.random() < 0.02:
        pred = base.copy()
    return trajectories, scores, rated, rated_scores, pred, float(rng.uniform(0.0, 20.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--official", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    official = _official(args.official)
    rng = np.random.default_rng(args.seed)
    differ, largest = 0, 0.0
    for _ in range(args.frames):
        trajectories, scores, rated, rated_scores, pred, speed = _frame(rng)
        ours, _ = frame_rfs(pred, rated, rated_scores, speed)
        out = official(
            pred[None, None], np.ones((1, 1)), [trajectories], [np.array(scores)], np.array([speed])
        )
        theirs = float(np.asarray(out["rater_feedback_score"]).ravel()[0])
        if ours != theirs:
            differ += 1
            largest = max(largest, abs(ours - theirs))
    print(f"{args.frames} frames: {differ} scores differ (largest difference {largest:.3g})")


if __name__ == "__main__":
    main()
