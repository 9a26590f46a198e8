"""``nova-data ablate``: train and score every Table II variant with the same seeds and budget.

Each variant is trained into ``<out>/<variant>`` with the same data, preset, steps, batch
size, learning rate and seed (``full`` is the unablated model), then driven in the same
closed-loop episodes. Table II reports each variant's SR and SPL and its SR difference
from ``full`` with a paired bootstrap interval over episodes
(:func:`nova_data.drive.scoring.report.paired_delta`). A rerun resumes: finished trainings are
not repeated (their checkpoints are at the step budget).

Besides Table II's ablations, ``goal-command``, ``goal-intent`` and ``goal-route-text``
train the full model on the same shards with the goal stated in that mode
(:class:`nova_data.reading.goal_view.GoalView`) and drive it with the same mode's prompts, so the
goal modes are compared with the same paired intervals (``full`` is the shards' mode).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from nova_data.drive.model.config import VARIANTS
from nova_data.drive.model.train import TrainConfig, train
from nova_data.drive.scoring.ablation_config import (
    GOAL_MODE_VARIANTS,
    KNOWN_VARIANTS,
    AblationConfig,
)
from nova_data.drive.scoring.closed_loop import score_run

__all__ = ["GOAL_MODE_VARIANTS", "VARIANTS", "AblationConfig", "run_ablations"]


def run_ablations(
    cfg: AblationConfig, progress: Callable[[str, str], None] | None = None
) -> list[dict]:
    """Train and score each variant; closed-loop summaries with an ``ablation`` key."""
    rows = []
    for variant in _ordered(cfg.variants):
        run = Path(cfg.out) / variant
        if progress:
            progress(variant, "training")
        train(
            TrainConfig.of(
                Path(cfg.data),
                run,
                preset=cfg.preset,
                steps=cfg.steps,
                batch_size=cfg.batch_size,
                lr=cfg.lr,
                ablation=None if variant == "full" or variant in GOAL_MODE_VARIANTS else variant,
                goal_mode=GOAL_MODE_VARIANTS.get(variant),
                seed=cfg.seed,
                resume=(run / "checkpoint.pt").is_file(),
                val_every=max(cfg.steps, 1),
            )
        )
        if progress:
            progress(variant, "scoring")
        row = score_run(
            run,
            cfg.episodes,
            seed=cfg.seed,
            name=variant,
            town=cfg.town,
            max_episode_s=cfg.max_episode_s,
            workers=cfg.workers,
        )
        rows.append({**row, "ablation": variant})
    return rows


def _ordered(variants: Sequence[str]) -> list[str]:
    """``full`` first, then the rest in Table II order, then the goal modes."""
    return [v for v in KNOWN_VARIANTS if v in variants]
