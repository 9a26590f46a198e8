"""``nova-data ablate``: train and score every Table II variant with the same seeds and budget.

Each variant is trained into ``<out>/<variant>`` with the same data, preset, steps, batch
size, learning rate and seed (``full`` is the unablated model), then driven in the same
closed-loop episodes. Table II reports each variant's SR and SPL and its SR difference
from ``full`` with a paired bootstrap interval over episodes
(:func:`nova_data.drive.scoring.report.paired_delta`). A rerun resumes: finished trainings are
not repeated (their checkpoints are at the step budget).

Besides Table II's ablations, ``goal-command``, ``goal-intent`` and ``goal-route-text``
train the full model on the same shards with the goal stated in that mode
(:class:`nova_data.goal_view.GoalView`) and drive it with the same mode's prompts, so the
goal modes are compared with the same paired intervals (``full`` is the shards' mode).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from nova_data.drive.model.config import VARIANTS
from nova_data.drive.model.train import TrainConfig, train
from nova_data.drive.scoring.closed_loop import MODEL_TOWN, score_run
from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig

__all__ = ["GOAL_MODE_VARIANTS", "VARIANTS", "AblationConfig", "run_ablations"]

# Variant -> the goal mode it trains and drives with (not in the default --variants).
GOAL_MODE_VARIANTS = {
    "goal-command": "command",
    "goal-intent": "intent",
    "goal-route-text": "route_text",
}
_KNOWN = (*VARIANTS, *GOAL_MODE_VARIANTS)


@dataclass(frozen=True)
class AblationConfig:
    data: Path
    out: Path
    variants: tuple[str, ...] = VARIANTS
    preset: str = "tiny"
    steps: int = 100
    batch_size: int = 16
    lr: float = 1e-3
    episodes: int = 10
    seed: int = 0
    town: TownConfig = MODEL_TOWN
    max_episode_s: float | None = None  # caps episode time limits (smoke runs)
    workers: int = 1  # processes driving the closed-loop episodes (same results as 1)

    def __post_init__(self) -> None:
        unknown = [v for v in self.variants if v not in _KNOWN]
        if unknown:
            raise ConfigError(f"ablate: unknown variant(s) {unknown}; known {list(_KNOWN)}")
        if "full" not in self.variants:
            raise ConfigError("ablate: the variants must include full (the reference row)")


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
    return [v for v in _KNOWN if v in variants]
