"""Training losses: action MSE + smoothness + collision penalty + rationale cross-entropy.

Paper weights by default: MSE(steer, speed_norm) + 0.1 x smoothness (squared change of the
predicted action between consecutive frames) + 0.05 x collision (occupancy under the 1 s
rolled-out footprint); the rationale cross-entropy (our addition: the paper decodes a
rationale but gives no weight) defaults to 0.01, small enough not to crowd out the action.

``action_scale`` (2,) standardises the action MSE per dimension (training divides by the
training set's standard deviations): raw speed_norm varies ~3x more than steering in
radians, so an unscaled MSE is ~90 % speed and a model can halve it while ignoring the
steering (docs/model.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from nova_data.model.safety import collision_penalty

__all__ = ["LossWeights", "smoothness_loss", "total_loss"]


@dataclass(frozen=True)
class LossWeights:
    action: float = 1.0
    smoothness: float = 0.1
    collision: float = 0.05
    rationale: float = 0.01


def smoothness_loss(action: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """Mean squared change between consecutive frames' predicted actions (B, 2)."""
    return ((action - prev_action) ** 2).sum(1).mean()


def total_loss(
    out: dict,
    batch: dict,
    weights: LossWeights,
    *,
    prev_out: dict | None,
    v_max_mps: float,
    wheelbase_m: float,
    action_scale: torch.Tensor | None = None,
    sample_weight: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The weighted sum and its parts (floats, for logging); ``action`` is the MSE of the
    actions divided by ``action_scale`` (steer rad, speed_norm) when given, each frame's
    error times its ``sample_weight`` (B,) when given (model/balance.py)."""
    action = out["action"]
    pred, target = action, batch["action"]
    if action_scale is not None:
        scale = action_scale.to(action.device, action.dtype)
        pred, target = pred / scale, target / scale
    err = ((pred - target) ** 2).mean(1)
    if sample_weight is not None:
        err = err * sample_weight.to(err.device, err.dtype)
    parts = {"action": err.mean()}
    if weights.smoothness and prev_out is not None:
        parts["smoothness"] = smoothness_loss(action, prev_out["action"])
    if weights.collision:
        parts["collision"] = collision_penalty(
            action, batch["occupancy"], v_max_mps, wheelbase_m
        ).mean()
    if weights.rationale:
        logits = out["rationale_logits"]
        parts["rationale"] = F.cross_entropy(
            logits.flatten(0, 1), batch["rationale_ids"].flatten(), ignore_index=0
        )
    total = sum(getattr(weights, k) * v for k, v in parts.items())
    return total, {k: float(v.detach()) for k, v in parts.items()}
