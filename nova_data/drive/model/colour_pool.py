"""ColourPool: a small conv stem on the camera, max-pooled over a coarse grid of the image,
added to the ``<act>`` token (``nova-data train --colour-pool``).

Pixels (B, 3, S, S) float in [0, 1] -> (B, d): the ViT's input (``ViTEncoder.pixels``,
the image shrunk once for both), then two 3x3 convolutions (16 channels, GELU) and a max
over each cell of a 4 x 4 grid of the image: each of the 256
features says how strongly its pattern shows anywhere in its cell. A linear layer, zero at
initialisation (so a model given the pool starts out as the one without it), maps them to
d_model.

Why: the ViT sees a traffic light's lit plate as part of one or two of its 256 patches,
and the action reads ``<act>`` after attention over ~600 tokens; a lamp that decides a
stop from a handful of training frames (docs/experiments/scoring-studies.md: the tiny model never
learnt the colour) is a small, bright, saturated blob, which a max-pooled convolution picks up
wherever in its cell it is. The grid keeps where it is roughly (a light hangs above the
horizon, a red car stands on the road). What it did in the town is a study
(docs/experiments/scoring-studies.md, "A max-pooled colour feature").
"""

from __future__ import annotations

import torch
from torch import nn

from nova_data.drive.model.config import ModelConfig

__all__ = ["ColourPool"]

CHANNELS = 16
GRID = 4


class ColourPool(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, CHANNELS, 3, padding=1),
            nn.GELU(),
            nn.Conv2d(CHANNELS, CHANNELS, 3, padding=1),
            nn.GELU(),
        )
        self.pool = nn.AdaptiveMaxPool2d(GRID)
        self.proj = nn.Linear(CHANNELS * GRID * GRID, cfg.d_model)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.proj(self.pool(self.stem(pixels)).flatten(1))
