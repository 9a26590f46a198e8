"""Validation of a NovaDrive run: loss parts, raw action errors against the constant
baseline, and the light head's accuracy per class (``nova-data train --val-every``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

from nova_data.drive.model.config import LIGHT_CLASSES
from nova_data.drive.model.losses import LossWeights, total_loss
from nova_data.drive.model.novadrive import NovaDrive

__all__ = ["evaluate", "to_device"]


def to_device(batch: dict, device) -> dict:
    """The batch with its tensors on ``device`` (other values as they are)."""
    return {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def evaluate(
    model: NovaDrive,
    loader,
    device,
    weights: LossWeights,
    baseline: torch.Tensor,
    action_scale: torch.Tensor | None = None,
    speed_space: str = "linear",
    retarget: Callable[[dict], dict] | None = None,
    head_inputs: dict[str, Any] | None = None,
) -> dict[str, float]:
    """Validation loss parts, the model's raw action MSE (``action_mse``: steer rad and
    speed_norm, unscaled; also ``steer_mse`` and ``speed_norm_mse``) and the constant
    baseline's (``baseline_action``, ``baseline_steer_mse``, ``baseline_speed_norm_mse``),
    all against the trained target (``retarget`` of the batch: TrainConfig.speed_target,
    and the light labels); ``head_inputs``: as losses.total_loss takes them.
    With a light head and labels: ``light_acc`` over all frames, and the share of each
    class's frames it names right (``light_recall_<class>``; none for a class with none)."""
    model.eval()
    sums: dict[str, float] = {}
    n = 0
    hits = torch.zeros(len(LIGHT_CLASSES))
    frames = torch.zeros(len(LIGHT_CLASSES))
    with torch.no_grad():
        for _prev, cur in loader:
            cur = to_device(cur, device)
            if retarget is not None:
                cur = retarget(cur)
            out = model(cur)
            _, parts = total_loss(
                out,
                cur,
                weights,
                prev_out=None,
                v_max_mps=model.cfg.v_max_mps,
                wheelbase_m=model.cfg.wheelbase_m,
                action_scale=action_scale,
                speed_space=speed_space,
                head_inputs=head_inputs,
            )
            b = cur["action"].shape[0]
            if "light_logits" in out and "light" in cur:
                label = cur["light"].cpu()
                right = (out["light_logits"].argmax(1).cpu() == label).float()
                hits += torch.bincount(label, weights=right, minlength=len(LIGHT_CLASSES))
                frames += torch.bincount(label, minlength=len(LIGHT_CLASSES)).float()
            err = (out["action"] - cur["action"]) ** 2
            base = (cur["action"] - baseline.to(device)) ** 2
            parts["action_mse"] = float(err.mean())
            parts["baseline_action"] = float(base.mean())
            # Per dimension too: the combined MSE is mostly speed (losses.py).
            for j, name in enumerate(("steer", "speed_norm")):
                parts[f"{name}_mse"] = float(err[:, j].mean())
                parts[f"baseline_{name}_mse"] = float(base[:, j].mean())
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v * b
            n += b
    model.train()
    result = {f"val_{k}": v / max(n, 1) for k, v in sums.items()}
    if frames.sum() > 0:
        result["val_light_acc"] = float(hits.sum() / frames.sum())
        for name, h, f in zip(LIGHT_CLASSES, hits, frames):
            if f > 0:  # a class with no validation frames gets no row
                result[f"val_light_recall_{name}"] = float(h / f)
    return result
