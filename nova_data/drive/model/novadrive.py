"""NovaDrive: goal-conditioned two-stage cross-attention fusion over camera, depth, map.

forward(batch) -> {"action": (B, 2) steer rad / speed_norm, "rationale_logits":
(B, k_r, V_r)}, and the output of each auxiliary head the config turns on (heads.py:
with ``cfg.future_head`` "future": (B, T, 2) m, the predicted path; with
``cfg.light_head`` "light_logits": (B, 4), the light ahead). Tokens: goal (k),
vision (256), depth (256), map (64), [ego], <act>, <reason>; the ego-history token
(past_speed (B, P) m/s) only with ``cfg.ego_history``;
with ``cfg.goal_skip`` an MLP of the goal values is added to the action (GoalSkip);
with ``cfg.colour_pool`` max-pooled conv features of the camera are added to <act>.
Stage 1: goal queries attend over [vision; map]; stage 2: the refined goals attend over
[vision; depth]. The backbone runs over [goal; vision; depth; map; <act>; <reason>].
"""

from __future__ import annotations

import torch
from torch import nn

from nova_data.drive.model.colour_pool import ColourPool
from nova_data.drive.model.config import ModelConfig
from nova_data.drive.model.encoders import (
    DepthTokens,
    EgoHistory,
    GoalEmbedding,
    GoalSkip,
    SwinMapEncoder,
    ViTEncoder,
    _layer,
)
from nova_data.drive.model.heads import AUX_HEADS

__all__ = ["NovaDrive"]


class NovaDrive(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.vision = ViTEncoder(cfg)
        self.map = SwinMapEncoder(cfg)
        self.depth = DepthTokens(cfg)
        self.goal = GoalEmbedding(cfg)
        self.goal_constant = nn.Parameter(torch.zeros(1, cfg.goal_k, d))  # no-goal-tokens queries
        self.stage1 = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.stage2 = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.special = nn.Parameter(torch.zeros(1, 2, d))  # <act>, <reason>
        self.ego = EgoHistory(cfg) if cfg.ego_history else None
        # Token types: goal, vision, depth, map, <act>, <reason>, then ego (only with the
        # ego token, so that runs without it keep their parameter shapes).
        self.type_embed = nn.Embedding(7 if cfg.ego_history else 6, d)
        self.backbone = nn.ModuleList(_layer(d, cfg.heads) for _ in range(cfg.backbone_layers))
        self.action_head = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, 2))
        # Off with the no-goal-tokens ablation: that variant's output must not see the goal.
        self.goal_skip = GoalSkip(cfg) if cfg.goal_skip and cfg.use_goal else None
        self.rationale_head = nn.Linear(d, cfg.rationale_k * cfg.rationale_vocab)
        self.colour_pool = ColourPool(cfg) if cfg.colour_pool else None
        # The auxiliary heads (heads.py) whose ModelConfig flag is on, as <name>_head.
        for head in AUX_HEADS.values():
            on = getattr(cfg, f"{head.name}_head")
            setattr(self, f"{head.name}_head", head.build(cfg) if on else None)
        self.freeze_lower_layers()

    def freeze_lower_layers(self) -> None:
        """Only the top ``trainable_top`` backbone layers train (the paper freezes the rest)."""
        frozen = self.cfg.backbone_layers - self.cfg.trainable_top
        for i, layer in enumerate(self.backbone):
            for p in layer.parameters():
                p.requires_grad_(i >= frozen)

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        pixels = self.vision.pixels(batch["image"])
        v = self.vision.encode(pixels)
        dep = self.depth(batch["depth_tokens"], batch["depth_coverage"])
        B = v.shape[0]
        m = self.map(batch["map"]) if cfg.use_map else v.new_zeros(B, 0, cfg.d_model)
        g = self.goal(batch["goal_ids"]) if cfg.use_goal else self.goal_constant.expand(B, -1, -1)
        if cfg.fusion == "cross":
            kv = torch.cat([v, m], 1)
            g = self.norm1(g + self.stage1(g, kv, kv, need_weights=False)[0])
            fine = torch.cat([v, dep], 1)
            g = self.norm2(g + self.stage2(g, fine, fine, need_weights=False)[0])
        parts, types = [g, v, dep, m], [0, 1, 2, 3]
        if self.ego is not None:
            if "past_speed" not in batch:
                raise KeyError(
                    "past_speed: this model reads the ego history (past_speed_mps), which "
                    "shards of record contract v1 do not have; rebuild them"
                )
            parts.append(self.ego(batch["past_speed"].float()))
            types.append(6)
        special = self.special.expand(B, -1, -1)
        if self.colour_pool is not None:
            act_in = special[:, :1] + self.colour_pool(pixels)[:, None]
            special = torch.cat([act_in, special[:, 1:]], 1)
        parts.append(special)
        types.append(4)
        x = torch.cat(parts, 1)
        type_ids = torch.cat(
            [
                torch.full((p.shape[1],), t, dtype=torch.long, device=x.device)
                for p, t in zip(parts, types)
            ]
        )
        type_ids[-1] = 5
        x = x + self.type_embed(type_ids)[None]
        for layer in self.backbone:
            x = layer(x)
        act, reason = x[:, -2], x[:, -1]
        logits = self.rationale_head(reason).view(B, cfg.rationale_k, cfg.rationale_vocab)
        action = self.action_head(act)
        if self.goal_skip is not None:
            action = action + self.goal_skip(batch["goal_ids"])
        out = {"action": action, "rationale_logits": logits}
        for head in AUX_HEADS.values():
            module = getattr(self, f"{head.name}_head")
            if module is not None:
                out[head.output] = head.run(module, cfg, act, batch)
        return out
