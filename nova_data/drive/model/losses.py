"""Training losses: action MSE + smoothness + collision penalty + rationale cross-entropy.

Paper weights by default: MSE(steer, speed_norm) + 0.1 x smoothness (squared change of the
predicted action between consecutive frames) + 0.05 x collision (occupancy under the 1 s
rolled-out footprint); the rationale cross-entropy (our addition: the paper decodes a
rationale but gives no weight) defaults to 0.01, small enough not to crowd out the action.

Each auxiliary head (heads.py: the expert's future path, the light ahead) adds its own
loss, weighted by its training setting (0 by default: no head, no loss).

``action_scale`` (2,) standardises the action MSE per dimension (training divides by the
training set's standard deviations): raw speed_norm varies ~3x more than steering in
radians, so an unscaled MSE is ~90 % speed and a model can halve it while ignoring the
steering (docs/model.md).

``speed_space="sqrt"`` compares speeds as ``sqrt(v + c) - sqrt(c)`` (:func:`speed_code`)
instead of ``v`` (speed_norm). The rules that end closed-loop episodes are decided near
0 m/s (a stop sign needs < 0.3 m/s, 0.02 in speed_norm), where a linear MSE barely weighs
an error, and where a memoryless policy's frames mix waiting (0) with pulling away: the
best constant under the sqrt code is lower than the plain mean of such a mix.

``speed_target="next"`` (:func:`target_actions`) trains the speed on the expert's mean
speed over the next future step (0.5 s) instead of its speed at the frame: the speed a
controller should hold from now, the way waypoint policies derive their target speed from
the first predicted waypoint. At a standstill the two differ most: the frame at which the
expert is about to pull away has a speed of ~0 but a next-step speed of ~0.5-1 m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from nova_data.drive.model.config import SPEED_SPACES, SPEED_TARGETS
from nova_data.drive.model.heads import AUX_HEADS
from nova_data.drive.model.safety import collision_penalty

__all__ = [
    "LossWeights",
    "coded_actions",
    "smoothness_loss",
    "speed_code",
    "target_actions",
    "total_loss",
]

# c of the sqrt code, in speed_norm (0.005 x 15 m/s = 0.075 m/s): it bounds the code's slope
# at 0 to 1 / (2 sqrt c) ~ 7, ~10x its slope at cruise (speed_norm 0.5).
SQRT_SPEED_OFFSET = 0.005


@dataclass(frozen=True)
class LossWeights:
    action: float = 1.0
    smoothness: float = 0.1
    collision: float = 0.05
    rationale: float = 0.01
    # One weight per auxiliary head (heads.AUX_HEADS), named as the head.
    future: float = 0.0
    light: float = 0.0


def smoothness_loss(action: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """Mean squared change between consecutive frames' predicted actions (B, 2)."""
    return ((action - prev_action) ** 2).sum(1).mean()


def speed_code(speed_norm: torch.Tensor, space: str) -> torch.Tensor:
    """The speed the action loss compares, from speed_norm (any shape): ``v`` (linear) or
    ``sqrt(v + c) - sqrt(c)`` (sqrt), continued below 0 by its tangent so that a negative
    prediction still has a gradient (its speed is clamped to 0 when driving)."""
    if space == "linear":
        return speed_norm
    if space != "sqrt":
        raise ValueError(f"speed space {space!r} is not one of {SPEED_SPACES}")
    root_c = math.sqrt(SQRT_SPEED_OFFSET)
    positive = torch.sqrt(speed_norm.clamp_min(0.0) + SQRT_SPEED_OFFSET) - root_c
    return positive + speed_norm.clamp_max(0.0) / (2.0 * root_c)


def coded_actions(action: torch.Tensor, space: str) -> torch.Tensor:
    """(B, 2) steer rad, speed_norm -> steer rad, :func:`speed_code` of the speed."""
    return torch.stack([action[:, 0], speed_code(action[:, 1], space)], 1)


def target_actions(
    action: torch.Tensor,
    future: torch.Tensor,
    future_valid: torch.Tensor,
    target: str,
    *,
    step_s: float,
    v_max_mps: float,
) -> torch.Tensor:
    """(B, 2) steer rad, speed_norm the action loss trains towards.

    ``now``: the record's action. ``next``: the speed replaced by the mean speed over the
    first future step, |future[:, 0, :2]| / ``step_s`` (m/s) / ``v_max_mps``, clipped to
    [0, 1]; frames whose first future step is outside the log keep their own speed.
    ``action`` (B, 2); ``future`` (B, T, 3) m in the ego frame; ``future_valid`` (B, T).
    """
    if target == "now":
        return action
    if target != "next":
        raise ValueError(f"speed target {target!r} is not one of {SPEED_TARGETS}")
    ahead = torch.linalg.vector_norm(future[:, 0, :2].float(), dim=1) / step_s / v_max_mps
    speed = torch.where(future_valid[:, 0], ahead.clamp(0.0, 1.0), action[:, 1])
    return torch.stack([action[:, 0], speed.to(action.dtype)], 1)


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
    speed_space: str = "linear",
    head_inputs: dict[str, Any] | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The weighted sum and its parts (floats, for logging); ``action`` is the MSE of the
    actions (steer rad, :func:`speed_code` of speed_norm in ``speed_space``) divided by
    ``action_scale`` when given (the scale is then of the coded actions), each frame's
    error times its ``sample_weight`` (B,) when given (model/balance.py). Each auxiliary
    head with a weight and an output adds its loss (heads.AUX_HEADS; the batch has the
    keys it ``needs``), given ``head_inputs[name]`` (the light classes' weights) when set."""
    action = out["action"]
    pred = coded_actions(action, speed_space)
    target = coded_actions(batch["action"], speed_space)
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
    for head in AUX_HEADS.values():
        if getattr(weights, head.name) and head.output in out:
            missing = [k for k in head.needs if k not in batch]
            if missing:
                raise KeyError(f"the {head.name} head's loss needs the batch's {missing}")
            fixed = (head_inputs or {}).get(head.name)
            parts[head.name] = head.loss(out[head.output], batch, fixed)
    total = sum(getattr(weights, k) * v for k, v in parts.items())
    return total, {k: float(v.detach()) for k, v in parts.items()}
