"""Steering-balanced weights for the action loss (``nova-data train --balance-steer P``).

Driving logs are mostly straight: in the town 72 % of the training frames steer less than
0.03 rad and 6 % more than 0.15 rad. Weighting each frame by the inverse frequency of its
steering magnitude, raised to the power P (0 = off, 0.5 = square root, 1 = every magnitude
bin counts the same), moves the fit towards the rare sharp frames. Measured on the town it
adds nothing: the tiny model's under-fit bends came from a constant learning rate, which
``--lr-schedule cosine`` fixes (docs/benchmarks.md). It is here for logs that are even
more dominated by straight driving.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["SteerBalance"]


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
