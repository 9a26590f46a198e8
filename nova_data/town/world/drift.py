"""Recovery drift: sideways pushes of the expert ego, so recorded drives hold off-centre
states together with the expert's correction back to its lane (DART-style recovery data).

Imitation data from an expert that never leaves the lane centre has no example of coming
back to it, so a policy trained on it drifts off the road in closed loop once its own small
errors add up. Each push slides the ego sideways by ``D`` metres over ``T`` seconds without
turning it (lateral velocity D * pi / (2 T) * sin(pi t / T)), and the expert steers back.
The recorded steering comes from the yaw rate (features.motion), which the push does not
touch, so the labels stay the expert's own corrections. Pushes only start above
``MIN_SPEED_MPS``: a car at a standstill cannot steer back.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["EgoDrift"]

MIN_SPEED_MPS = 2.0
DURATION_S = (1.0, 2.0)  # how long one push lasts
GAP_S = (2.0, 6.0)  # calm time before the next push may start


class EgoDrift:
    """Push schedule of one scene: ``lateral_speed(t, speed)`` -> m/s, left positive.

    ``peak_m``: the largest push (each push draws D from [0.4, 1] x peak_m, either side).
    Draws come from their own generator, so turning drift on leaves the start, goal and
    traffic draws unchanged (the traffic still reacts to where the pushed ego is).
    """

    def __init__(self, rng: np.random.Generator, peak_m: float) -> None:
        self.rng, self.peak_m = rng, peak_m
        self.calm_until = float(rng.uniform(*GAP_S))
        self.push: tuple[float, float, float] | None = None  # (start s, duration s, D m)

    def lateral_speed(self, t_s: float, speed_mps: float) -> float:
        if self.push is not None and t_s >= self.push[0] + self.push[1]:
            self.calm_until = t_s + float(self.rng.uniform(*GAP_S))
            self.push = None
        if self.push is None:
            if t_s < self.calm_until or speed_mps < MIN_SPEED_MPS:
                return 0.0
            side = 1.0 if self.rng.random() < 0.5 else -1.0
            size = float(self.rng.uniform(0.4, 1.0)) * self.peak_m
            self.push = (t_s, float(self.rng.uniform(*DURATION_S)), side * size)
        start, duration, size = self.push
        return size * math.pi / (2 * duration) * math.sin(math.pi * (t_s - start) / duration)
