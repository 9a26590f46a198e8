"""NovaDrive's auxiliary heads, as a registry: what each builds, reads, outputs and learns.

An auxiliary head is an output beyond the action and the rationale, trained by a loss of
its own whose weight is a training setting; with the weight 0 (the default) the model has
no such head. Each :class:`AuxHead` in :data:`AUX_HEADS` named ``N`` is, by that name:

* turned on by ``ModelConfig.N_head`` (set by training when the weight is above 0) and
  built as the module ``NovaDrive.N_head`` (so its weights are ``N_head.*`` in a
  checkpoint, and a run started ``--init`` from one without it trains it fresh:
  run_files.ADDABLE_PARTS);
* trained with the weight ``LossSettings.N_loss`` (``nova-data train --N-loss W``,
  ``LossWeights.N``), its loss a part of the total (``losses.total_loss``, logged as
  ``N`` and ``val_N``);
* read from the model's ``forward()`` output under its ``output`` key.

``future``: the expert's path over the record's future steps (4 s in the town's
records), predicted from the <act> token as (B, T, 2) m, x and y in the ego frame. The
action is one speed 0.5 s ahead, and at 25 m from a light it is nearly the same whether
the light is red or green; the path 4 s ahead is not (it stops at the line, or crosses
the junction), so this loss rewards the encoders for what decides the stop well before
the next step's speed shows it (its effect in the town:
docs/experiments/scoring-studies.md, "The expert's 4 s path as a second target").

``light``: the state of the light ahead (none, green, yellow, red: LIGHT_CLASSES) as
(B, 4) logits, from <act> (a linear layer, so that what it tells apart is in <act>
itself, for the action head to use) or with ``ModelConfig.light_from == "camera"`` from
the camera alone (light_reader.py, apart from the policy). Its labels are the records'
``light_ahead`` (light_labels.py). Every other target leaves the colour for the model to
discover from the few frames in which it decides the speed; this one names it in every
frame near a light.

A new head is an entry here, a ``ModelConfig`` flag ``N_head``, a ``LossSettings``
weight ``N_loss`` and a ``LossWeights`` field ``N``; ``tests/drive/test_heads.py`` checks
that every entry has all three.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from nova_data.drive.model.config import FUTURE_UNIT_M, LIGHT_CLASSES, ModelConfig
from nova_data.drive.model.light_reader import LightReader

__all__ = ["AUX_HEADS", "AuxHead", "future_loss", "light_loss"]


@dataclass(frozen=True)
class AuxHead:
    """One auxiliary head (the module docstring gives the names that follow from ``name``).

    Attributes:
        name: ``future``, ``light``, ...
        output: its key in ``NovaDrive.forward()``'s output.
        build: the head's module for a model config.
        run: ``run(module, cfg, act, batch)``: its output from the <act> token ``act``
            (B, d) and the batch.
        loss: ``loss(output, batch, fixed)``: its loss, a scalar tensor; ``fixed`` is what
            training computed once for it (the light classes' weights), None otherwise.
        needs: the batch keys its loss reads (besides the model's inputs).
    """

    name: str
    output: str
    build: Callable[[ModelConfig], nn.Module]
    run: Callable[[nn.Module, ModelConfig, torch.Tensor, dict], torch.Tensor]
    loss: Callable[[torch.Tensor, dict, Any], torch.Tensor]
    needs: tuple[str, ...]


def future_loss(
    pred: torch.Tensor, future: torch.Tensor, future_valid: torch.Tensor
) -> torch.Tensor:
    """Smooth-L1 (quadratic below 1 m) between the predicted path ``pred`` (B, T, 2) m and
    the expert's ``future`` (B, T, 3) m / rad (x, y used), ego frame, in units of
    FUTURE_UNIT_M, averaged over the steps with ``future_valid`` (B, T) (steps past the end
    of the log carry no target); 0 when a batch has none."""
    target = future[..., :2].to(pred.dtype) / FUTURE_UNIT_M
    err = F.smooth_l1_loss(pred / FUTURE_UNIT_M, target, reduction="none", beta=1.0 / FUTURE_UNIT_M)
    mask = future_valid.to(pred.dtype)[..., None]
    return (err * mask).sum() / (2.0 * mask.sum()).clamp_min(1.0)


def light_loss(
    logits: torch.Tensor, labels: torch.Tensor, class_weight: torch.Tensor | None = None
) -> torch.Tensor:
    """Cross-entropy of the light head's ``logits`` (B, C) against ``labels`` (B,) int64
    (indices into LIGHT_CLASSES), each class weighted by ``class_weight`` (C,) when given
    (training passes the inverse square root of the classes' frequencies: most frames have
    no light ahead)."""
    weight = None if class_weight is None else class_weight.to(logits.device, logits.dtype)
    return F.cross_entropy(logits.float(), labels.to(logits.device), weight=weight)


def _future_module(cfg: ModelConfig) -> nn.Module:
    d = cfg.d_model
    return nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, 2 * cfg.future_steps))


def _future_run(module: nn.Module, cfg: ModelConfig, act: torch.Tensor, batch: dict):
    return module(act).view(act.shape[0], cfg.future_steps, 2) * FUTURE_UNIT_M


def _light_module(cfg: ModelConfig) -> nn.Module:
    return (
        LightReader() if cfg.light_from == "camera" else nn.Linear(cfg.d_model, len(LIGHT_CLASSES))
    )


def _light_run(module: nn.Module, cfg: ModelConfig, act: torch.Tensor, batch: dict):
    return module(batch["image"] if cfg.light_from == "camera" else act)


# In the order the model builds them (which fixes their initial weights for a seed) and
# the total loss adds them.
AUX_HEADS: dict[str, AuxHead] = {
    head.name: head
    for head in (
        AuxHead(
            "future",
            "future",
            _future_module,
            _future_run,
            lambda pred, batch, _: future_loss(pred, batch["future"], batch["future_valid"]),
            ("future", "future_valid"),
        ),
        AuxHead(
            "light",
            "light_logits",
            _light_module,
            _light_run,
            lambda logits, batch, class_weight: light_loss(logits, batch["light"], class_weight),
            ("light",),
        ),
    )
}
