"""What ``nova-data ablate`` runs: :class:`AblationConfig`, each setting declared once
(:mod:`nova_data.config.settings`: the ``ablate`` options are made from it). Torch-free, so the
command line can offer the options without importing training."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, name_list, setting
from nova_data.drive.model.config import PRESETS, VARIANTS
from nova_data.drive.scoring.closed_loop import MODEL_TOWN
from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig

__all__ = ["GOAL_MODE_VARIANTS", "KNOWN_VARIANTS", "AblationConfig"]

# Variant -> the goal mode it trains and drives with (not in the default --variants).
GOAL_MODE_VARIANTS = {
    "goal-command": "command",
    "goal-intent": "intent",
    "goal-route-text": "route_text",
}
KNOWN_VARIANTS = (*VARIANTS, *GOAL_MODE_VARIANTS)


@dataclass(frozen=True)
class AblationConfig:
    """Every variant is trained on ``data`` into ``out/<variant>`` with the same preset,
    steps, batch size, learning rate and seed, then driven in the same ``episodes`` of
    ``town``."""

    data: Path = setting(
        help="Shards to train every variant on (build-shards output).",
        cli=CliForm(path="dir", required=True),
    )
    out: Path = setting(help="Folder for runs.", cli=CliForm(path="folder", required=True))
    variants: tuple[str, ...] = setting(
        VARIANTS,
        "Comma-separated variants; full (no ablation) is the reference row. Also "
        "goal-command, goal-intent, goal-route-text: the full model trained and driven with "
        "the goal in that mode (docs/goal-prompt.md).",
        cli=CliForm(default=",".join(VARIANTS), parse=name_list),
    )
    preset: str = setting("tiny", "", choices=tuple(sorted(PRESETS)))
    steps: int = setting(100, "", low=1)
    batch_size: int = setting(16, "", low=1)
    lr: float = setting(1e-3, "")
    episodes: int = setting(10, "", low=1)
    seed: int = setting(0, "Training and town seed.")
    town: TownConfig = field(default=MODEL_TOWN)
    max_episode_s: float | None = setting(
        None, "Cap every episode's time limit (smoke runs).", low=1.0
    )
    workers: int = setting(
        1,
        "Closed loop: drive the episodes in this many processes (the same results as 1).",
        low=1,
    )

    def __post_init__(self) -> None:
        check_declared(self)
        unknown = [v for v in self.variants if v not in KNOWN_VARIANTS]
        if unknown:
            raise ConfigError(f"ablate: unknown variant(s) {unknown}; known {list(KNOWN_VARIANTS)}")
        if "full" not in self.variants:
            raise ConfigError("ablate: the variants must include full (the reference row)")
