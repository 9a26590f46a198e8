"""LightReader: a camera-only classifier of the light ahead (``train --light-from camera``).

Image (B, 3, H, W) uint8, the record's camera -> (B, 4) logits over LIGHT_CLASSES (none,
green, yellow, red). The image is shrunk (area-averaged, so a lamp of a few pixels stays)
to 128 x 128, two 3x3 convolutions (16 channels, the second with stride 2, GELU), a max
over each cell of a 4 x 4 grid (a lit lamp is a small bright blob wherever it is in its
cell), then a 256 -> 64 -> 4 MLP.

Why a reader apart from the policy: the head on ``<act>`` (``--light-from act``) sees the
ego-history token too, and in the training drives a car that has stood for a while is
mostly waiting at red, and in closed loop that head went on naming red for a car standing
at the line after the light had turned green, so a hold gated on it never let go
(docs/experiments/scoring-studies.md, "A light reader apart from the policy"). This one sees the
pixels alone, so only what the camera shows can decide its answer; and its loss trains nothing
else, so adding it to a trained run (``--init RUN --train-added-only``) leaves the
driving exactly as it was.
"""

from __future__ import annotations

import torch
from torch import nn

from nova_data.drive.model.config import LIGHT_CLASSES
from nova_data.drive.model.encoders import shrink_image

__all__ = ["LightReader"]

SIZE = 128
CHANNELS = 16
GRID = 4


class LightReader(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, CHANNELS, 3, padding=1),
            nn.GELU(),
            nn.Conv2d(CHANNELS, CHANNELS, 3, padding=1, stride=2),
            nn.GELU(),
        )
        self.pool = nn.AdaptiveMaxPool2d(GRID)
        self.classify = nn.Sequential(
            nn.Linear(CHANNELS * GRID * GRID, 64), nn.GELU(), nn.Linear(64, len(LIGHT_CLASSES))
        )

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = shrink_image(image.float() / 255.0, SIZE, area=True)
        return self.classify(self.pool(self.stem(x)).flatten(1))
