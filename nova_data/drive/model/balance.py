"""Per-frame weights for the action loss: steering-balanced (``nova-data train
--balance-steer P``) and start-balanced (``--balance-start P``).

Driving logs are mostly straight, so an unweighted loss fits the rare sharp frames least.
``--balance-steer P`` weights each frame by the inverse frequency of its steering
magnitude, raised to the power P (0 = off, 0.5 = square root, 1 = every magnitude bin
counts the same). What it did on the town is in docs/experiments/scoring-studies.md.

Pulling away after a stop is rarer still: most frames at which the ego-history token shows
a stop of a given length wait on (at a red light, behind a queue), so a model can learn
"once stopped, stay stopped" from the token alone. ``StartBalance`` weights, within each
stop length the token can show, the rarer of pulling away and waiting up to the commoner,
so that the scene (the light's colour, the empty junction) has to decide.
"""

from __future__ import annotations

import numpy as np
import torch

from nova_data.drive.model.encoders import standing

__all__ = ["START_MPS", "StartBalance", "SteerBalance", "stopped_steps"]

START_MPS = 0.5  # a trained-for speed above this, from a stop, is pulling away


class SteerBalance:
    """Per-frame weights from the training set's |steer| histogram.

    ``steer_rad`` (N,): the training frames' steering, rad. Bins of ``bin_rad`` on |steer|
    (the last one open-ended at ``top_rad``); a bin's weight is (its share of the frames)
    ^ -power, capped at ``max_weight`` times the smallest, then scaled so that the mean
    weight over the training frames is 1 (the loss keeps its size).
    """

    def __init__(
        self,
        steer_rad: np.ndarray,
        power: float,
        *,
        bin_rad: float = 0.02,
        top_rad: float = 0.3,
        max_weight: float = 20.0,
    ) -> None:
        if power < 0:
            raise ValueError(f"balance power: must be >= 0, got {power}")
        self.bin_rad = bin_rad
        self.n_bins = round(top_rad / bin_rad) + 1
        bins = self._bins(np.abs(np.asarray(steer_rad, np.float64)))
        counts = np.bincount(bins, minlength=self.n_bins).astype(np.float64)
        share = np.maximum(counts, 1.0) / max(len(bins), 1)
        w = share**-power
        w = np.minimum(w, w.min() * max_weight)
        mean = float((w[bins]).mean()) if len(bins) else 1.0
        self.table = torch.tensor(w / mean, dtype=torch.float32)

    def _bins(self, magnitude):
        return np.minimum((magnitude / self.bin_rad).astype(np.int64), self.n_bins - 1)

    def __call__(self, steer_rad: torch.Tensor) -> torch.Tensor:
        """(B,) float32 weights for a batch's (B,) expert steering, rad."""
        idx = (steer_rad.detach().abs() / self.bin_rad).long().clamp(0, self.n_bins - 1)
        return self.table.to(steer_rad.device)[idx]


def stopped_steps(past_speed: torch.Tensor, min_stop_steps: int = 1) -> torch.Tensor:
    """(B, P) m/s past speeds (most recent first) -> (B,) int64: for how many past steps the
    ego has stood still (below EGO_STOPPED_MPS at each of steps 0..n-1), as the ego-history
    token sees it: 0 while the stop is shorter than ``min_stop_steps`` steps."""
    n = standing(past_speed).sum(1).long()
    return torch.where(n >= min_stop_steps, n, torch.zeros_like(n))


class StartBalance:
    """Per-frame weights that balance pulling away against waiting at each stop length.

    ``past_speed`` (N, P) m/s and ``target_speed_mps`` (N,) (the speed the loss trains
    towards) of the training frames. A frame's bin is its :func:`stopped_steps` n (0 =
    moving, or a stop the token does not show yet) and whether it pulls away (target >
    START_MPS). Moving frames weigh 1. In a stopped bin n the rarer of the two classes
    weighs (commoner count / rarer count) ^ power, capped at ``max_weight``, and the commoner
    1; then every weight is scaled so that the mean over the training frames is 1.
    """

    def __init__(
        self,
        past_speed: np.ndarray,
        target_speed_mps: np.ndarray,
        power: float,
        *,
        min_stop_steps: int = 1,
        max_weight: float = 20.0,
    ) -> None:
        if power < 0:
            raise ValueError(f"balance power: must be >= 0, got {power}")
        past = torch.as_tensor(np.asarray(past_speed, np.float32))
        self.min_stop_steps = min_stop_steps
        n = stopped_steps(past, min_stop_steps).numpy()
        go = np.asarray(target_speed_mps, np.float64) > START_MPS
        table = np.ones((past.shape[1] + 1, 2))
        for k in range(1, past.shape[1] + 1):
            counts = np.array([np.sum((n == k) & ~go), np.sum((n == k) & go)], np.float64)
            if counts.min() > 0:
                rare = int(np.argmin(counts))
                table[k, rare] = min((counts.max() / counts.min()) ** power, max_weight)
        mean = float(table[n, go.astype(np.int64)].mean()) if len(n) else 1.0
        self.table = torch.tensor(table / mean, dtype=torch.float32)

    def __call__(self, past_speed: torch.Tensor, target_speed_mps: torch.Tensor) -> torch.Tensor:
        """(B,) float32 weights for a batch's (B, P) past speeds and (B,) targets, m/s."""
        n = stopped_steps(past_speed.detach(), self.min_stop_steps)
        go = (target_speed_mps.detach() > START_MPS).long()
        return self.table.to(past_speed.device)[n, go]
