"""Encoders: ViT for the camera, a Swin-style map encoder, depth-token MLP, goal embedding.

Shapes (B = batch, d = d_model): image (B, 3, S, S) uint8 -> (B, 256, d) on the 16x16
patch grid; map (B, L, M, M) bool -> (B, 64, d) on an 8x8 grid; depth tokens and coverage
(B, 16, 16) -> (B, 256, d); goal ids (B, k) -> (B, k, d) (and, with the goal skip, -> (B, 2)).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from nova_data.drive.model.config import EGO_STOPPED_MPS, ModelConfig
from nova_data.errors import ConfigError
from nova_data.features.goals import GoalTokenizer

__all__ = [
    "DepthTokens",
    "EgoHistory",
    "GoalEmbedding",
    "GoalSkip",
    "SwinMapEncoder",
    "ViTEncoder",
    "goal_value_code",
    "shrink_image",
    "shrink_map",
    "standing",
]


def _layer(d: int, heads: int) -> nn.TransformerEncoderLayer:
    return nn.TransformerEncoderLayer(
        d, heads, 4 * d, dropout=0.0, batch_first=True, norm_first=True
    )


def shrink_image(x: torch.Tensor, size: int, *, area: bool) -> torch.Tensor:
    """(B, 3, H, W) float -> (B, 3, size, size), bilinear; ``area`` antialiases (each output
    pixel averages its footprint), so that a traffic light of a few pixels at 224 px is
    still there at 64 px instead of being hit or missed by the sampling grid."""
    if x.shape[-2:] == (size, size):
        return x
    return F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=area)


def shrink_map(x: torch.Tensor, size: int, *, area: bool) -> torch.Tensor:
    """(B, L, M, M) float bit-planes -> (B, L, size, size). ``area`` and M > size: each
    output pixel is the share of its block that the layer covers, so a 0.4 m line (2 px at
    256) shows at 64 px as 0.5 in every block it crosses; nearest sampling (``area`` False,
    or enlarging) keeps a block only where the sampled pixel hits the line (~40 % of them
    for the town's dividers and stop lines)."""
    if x.shape[-1] > size and area:
        return F.adaptive_avg_pool2d(x, size)
    if x.shape[-1] != size:
        return F.interpolate(x, size=(size, size), mode="nearest")
    return x


class ViTEncoder(nn.Module):
    """Patch embedding to a 16x16 grid (patch = image_size / 16), then transformer layers."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        patch = cfg.image_size // 16
        self.size, self.antialias = cfg.image_size, cfg.area_resample
        self.embed = nn.Conv2d(3, cfg.d_model, patch, stride=patch)
        self.pos = nn.Parameter(torch.zeros(1, 256, cfg.d_model))
        self.layers = nn.ModuleList(_layer(cfg.d_model, cfg.heads) for _ in range(cfg.vit_layers))

    def pixels(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) uint8 -> (B, 3, S, S) float in [0, 1]: the encoder's input (S =
        image_size), shared with the colour pool so that the image is shrunk once."""
        return shrink_image(image.float() / 255.0, self.size, area=self.antialias)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.encode(self.pixels(image))

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) float from :meth:`pixels` -> (B, 256, d)."""
        x = self.embed(pixels).flatten(2).transpose(1, 2) + self.pos
        for layer in self.layers:
            x = layer(x)
        return x


class _WindowBlock(nn.Module):
    """Self-attention inside (shifted) windows, padded to a multiple of the window."""

    def __init__(self, dim: int, heads: int, window: int, shift: bool) -> None:
        super().__init__()
        self.window, self.shift = window, shift
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(), nn.Linear(4 * dim, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, H, W, C)
        B, H, W, C = x.shape
        w = self.window
        h = self.norm1(x)
        if self.shift:
            h = torch.roll(h, (-(w // 2), -(w // 2)), dims=(1, 2))
        ph, pw = (-H) % w, (-W) % w
        h = F.pad(h, (0, 0, 0, pw, 0, ph))
        Hp, Wp = H + ph, W + pw
        win = h.view(B, Hp // w, w, Wp // w, w, C).permute(0, 1, 3, 2, 4, 5).reshape(-1, w * w, C)
        win, _ = self.attn(win, win, win, need_weights=False)
        h = (
            win.view(B, Hp // w, Wp // w, w, w, C)
            .permute(0, 1, 3, 2, 4, 5)
            .reshape(B, Hp, Wp, C)[:, :H, :W]
        )
        if self.shift:
            h = torch.roll(h, (w // 2, w // 2), dims=(1, 2))
        x = x + h
        return x + self.mlp(self.norm2(x))


class SwinMapEncoder(nn.Module):
    """Patch-4 embedding, stages of (shifted-)window blocks with patch merging, then an
    adaptive pool to ``map_grid`` x ``map_grid`` tokens projected to d_model."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.size, self.coarse, self.area = cfg.map_size, cfg.coarse_map, cfg.area_resample
        self.embed = nn.Conv2d(cfg.map_layers, cfg.swin_dims[0], 4, stride=4)
        self.stages = nn.ModuleList()
        self.merges = nn.ModuleList()
        for s, (dim, depth) in enumerate(zip(cfg.swin_dims, cfg.swin_depths)):
            heads = max(1, dim // 32)
            self.stages.append(
                nn.ModuleList(
                    _WindowBlock(dim, heads, cfg.swin_window, k % 2 == 1) for k in range(depth)
                )
            )
            if s + 1 < len(cfg.swin_dims):
                self.merges.append(nn.Linear(4 * dim, cfg.swin_dims[s + 1]))
        self.grid = cfg.map_grid
        self.proj = nn.Linear(cfg.swin_dims[-1], cfg.d_model)

    def forward(self, bits: torch.Tensor) -> torch.Tensor:
        x = bits.float()
        if self.coarse:  # the paper's coarse ablation: 0.4 m/px (125 px), upsampled nearest
            x = F.interpolate(
                F.interpolate(x, size=(125, 125), mode="nearest"), size=x.shape[-2:], mode="nearest"
            )
        x = self.embed(shrink_map(x, self.size, area=self.area)).permute(0, 2, 3, 1)  # (B, H, W, C)
        for s, blocks in enumerate(self.stages):
            for block in blocks:
                x = block(x)
            if s < len(self.merges):
                _, H, W, _ = x.shape
                x = x[:, : H // 2 * 2, : W // 2 * 2]
                x = torch.cat(
                    [x[:, 0::2, 0::2], x[:, 1::2, 0::2], x[:, 0::2, 1::2], x[:, 1::2, 1::2]], -1
                )
                x = self.merges[s](x)
        x = F.adaptive_avg_pool2d(x.permute(0, 3, 1, 2), self.grid).flatten(2).transpose(1, 2)
        return self.proj(x)


class DepthTokens(nn.Module):
    """Per-patch (mean depth / 80 m, coverage) through a small MLP to d_model."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(2, cfg.d_model), nn.GELU(), nn.Linear(cfg.d_model, cfg.d_model)
        )
        self.pos = nn.Parameter(torch.zeros(1, cfg.depth_grid**2, cfg.d_model))

    def forward(self, tokens: torch.Tensor, coverage: torch.Tensor) -> torch.Tensor:
        x = torch.stack([tokens.flatten(1) / 80.0, coverage.flatten(1)], -1)
        return self.mlp(x) + self.pos


def standing(past_speed: torch.Tensor) -> torch.Tensor:
    """(B, P) m/s past speeds (step 0 the most recent) -> (B, P) float 0/1: input k is 1
    when each of the past steps 0..k was below EGO_STOPPED_MPS (the ego has stood still
    for at least k + 1 steps). The ego-history token's input, and what the start-balanced
    loss weights bin by (balance.stopped_steps)."""
    return torch.cumprod((past_speed < EGO_STOPPED_MPS).float(), dim=1)


class EgoHistory(nn.Module):
    """past_speed (B, P) m/s -> one token (B, 1, d): for how long the ego has been standing
    still, through a small MLP. Input k (0-based) is 1 when each of the past steps 0..k
    (0.5, 1.0, ... (k + 1) x 0.5 s back) was below EGO_STOPPED_MPS, so while the ego moves
    the token is the same whatever its speed and history.

    Why so little: a policy shown its own recent motion learns to repeat it (the copycat or
    inertia failure of behaviour cloning; the study with the full stopped / moving pattern
    is in docs/experiments/scoring-studies.md). What the rules need and the scene cannot
    show is how long a stop has lasted.

    ``cfg.ego_min_stop_steps`` = m > 1 blanks inputs 0..m-2: the token shows a stop only
    once it has lasted m past steps, so the arrival and the first seconds of a wait share
    the token of the approach, and the frames that teach a stop at the line are not told
    apart from those of driving to it (docs/model.md).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.hidden = cfg.ego_min_stop_steps - 1
        self.mlp = nn.Sequential(
            nn.Linear(cfg.past_steps, cfg.d_model), nn.GELU(), nn.Linear(cfg.d_model, cfg.d_model)
        )

    def forward(self, past_speed: torch.Tensor) -> torch.Tensor:
        stood = standing(past_speed)
        if self.hidden:
            stood = torch.cat(
                [torch.zeros_like(stood[:, : self.hidden]), stood[:, self.hidden :]], 1
            )
        return self.mlp(stood)[:, None]


class GoalEmbedding(nn.Module):
    """Goal ids (B, k) -> (B, k, d): a learned embedding per id plus, for the built-in
    tokenizer's value bins, a linear map of a smooth code of the bin's value.

    A bare embedding learns every bin on its own: the yaw bin of a sharp bend is seen a few
    times in a small dataset and keeps its random start, so the bearing to the waypoint (which
    alone explains ~75 % of the steering's variance in the town) is lost. The value code
    (field one-hot; u = value / range; sin and cos of pi u, 2 pi u, 3 pi u, 4 pi u) makes
    neighbouring bins alike; yaw's sin(pi u) is the sine of the bearing.
    """

    CODE_FREQUENCIES = 4

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        code = (
            goal_value_code(cfg.goal_vocab, self.CODE_FREQUENCIES) if cfg.goal_value_code else None
        )
        self.embed = nn.Embedding(cfg.goal_vocab, cfg.d_model, padding_idx=0)
        self.pos = nn.Parameter(torch.zeros(1, cfg.goal_k, cfg.d_model))
        self.value = None
        if code is not None:
            nn.init.normal_(self.embed.weight, std=0.02)  # the code carries the value
            with torch.no_grad():
                self.embed.weight[0].zero_()
            self.register_buffer("code", code, persistent=False)  # rebuilt from the vocab
            self.value = nn.Linear(code.shape[1], cfg.d_model)

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        x = self.embed(ids) + self.pos
        if self.value is not None:
            x = x + self.value(self.code[ids])
        return x


class GoalSkip(nn.Module):
    """Goal ids (B, k) -> (B, 2) added to the action head's (steer rad, speed_norm): a small
    MLP of the goal tokens' value codes, a direct path from the waypoint to the action.

    In the town the steering is close to a pure-pursuit function of the bearing to the
    next waypoint, which the backbone has to carry from the goal tokens to ``<act>`` through
    attention; in bends the tiny model under-fits it (docs/experiments/scoring-studies.md). Its
    last layer starts at zero, so at initialisation the model's output is the same as without it.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        code = goal_value_code(cfg.goal_vocab, GoalEmbedding.CODE_FREQUENCIES)
        if code is None:
            raise ConfigError(
                f"goal_skip: needs the built-in goal tokenizer's values (vocab "
                f"{GoalTokenizer().vocab_size}); this model's goal vocab is {cfg.goal_vocab}"
            )
        self.register_buffer("code", code, persistent=False)  # rebuilt from the vocab
        self.mlp = nn.Sequential(
            nn.Linear(cfg.goal_k * code.shape[1], cfg.d_model), nn.GELU(), nn.Linear(cfg.d_model, 2)
        )
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.code[ids].flatten(1))


def goal_value_code(vocab: int, frequencies: int) -> torch.Tensor | None:
    """(vocab, 4 + 2 * frequencies) float32 code of the built-in goal vocabulary (zeros for
    the special ids), or None when ``vocab`` is not the built-in tokenizer's size (a custom
    tokenizer's ids carry no known values)."""
    tok = GoalTokenizer()
    if vocab != tok.vocab_size:
        return None
    code = torch.zeros(vocab, 4 + 2 * frequencies)
    for field, name in enumerate(("east", "north", "yaw")):
        b = tok.bins[name]
        n = round((b["max"] - b["min"]) / b["step"]) + 1
        value = b["min"] + b["step"] * torch.arange(n, dtype=torch.float64)
        u = value / max(abs(b["min"]), abs(b["max"]))
        k = torch.arange(1, frequencies + 1, dtype=torch.float64)
        rows = slice(tok.offsets[name], tok.offsets[name] + n)
        code[rows, field] = 1.0
        code[rows, 3] = u.float()
        code[rows, 4 : 4 + frequencies] = torch.sin(torch.pi * u[:, None] * k).float()
        code[rows, 4 + frequencies :] = torch.cos(torch.pi * u[:, None] * k).float()
    return code
