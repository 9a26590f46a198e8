"""What ``nova-data score`` is asked: :class:`ScoreConfig`, each setting declared once
(:mod:`nova_data.config.settings`: score's options are made from it); the episodes, town
seed, time cap and workers are ``ablate``'s (AblationConfig), the answers' template is
``export``'s (ExportConfig). Torch-free, so the command line offers the options without
importing the model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, like, setting
from nova_data.drive.scoring.ablation_config import AblationConfig
from nova_data.export.config import ExportConfig

__all__ = ["ScoreConfig"]


@dataclass(frozen=True)
class ScoreConfig:
    """Closed loop in the town (``town``, the default) or open loop on shards (``data``)."""

    runs: tuple[Path, ...] = setting(
        (),
        "Training run folder (config.json + checkpoint.pt); repeat it to score several in "
        "the same episodes, each row named by its folder. Without it only the reference rows.",
        cli=CliForm(flag="--checkpoint", path="dir", multiple=True),
    )
    town: bool = setting(False, "Closed loop in held-out synthetic-town episodes (the default).")
    data: Path | None = setting(
        None,
        "Open loop on these shards instead: the checkpoint's and / or the answers' errors, "
        "L2 / collision at 1, 2, 3 s in the ST-P3 and UniAD conventions, NAVSIM's EPDMS / "
        "PDMS where the shards hold the vector map, WOD-E2E's RFS where they hold ratings "
        "(docs/scoring.md).",
        cli=CliForm(path="dir"),
    )
    episodes: int = like(AblationConfig, "episodes", help="Closed loop: episodes to drive.")
    seed: int = like(AblationConfig, "seed", help="Town seed.")
    first_episode: int = setting(
        0,
        "Closed loop: number of the first episode; a later range is held out in the same town.",
        low=0,
    )
    out: Path = setting(
        Path("score_out"), "Folder for the tables and figures.", cli=CliForm(path="folder")
    )
    baselines: bool = setting(
        True,
        "Also score the expert, constant velocity and goal-ignoring lane following "
        "(open loop: the logged future and constant velocity).",
        cli=CliForm(flag="--baselines/--no-baselines"),
    )
    plots: bool = setting(
        True,
        "Closed loop: write spl_hist.png and episodes.png (paths over the map).",
        cli=CliForm(flag="--plots/--no-plots"),
    )
    mcap: bool = setting(False, "Closed loop: also write episodes.mcap for Foxglove.")
    max_episode_s: float | None = like(
        AblationConfig,
        "max_episode_s",
        help="Cap every episode's time limit (smoke runs; SR then means reached within the cap).",
    )
    safety_override: bool = setting(
        False, "Closed loop: also score the model with the safety monitor's brake override on."
    )
    light_hold: bool = setting(
        False,
        "Closed loop: also score the model with the red-light hold (speed 0 while it is "
        "below 1 m/s and its light head names red or yellow; a run trained with --light-loss).",
    )
    hold_only: bool = setting(
        False,
        "With --light-hold: score the runs that have a light head with the hold alone, "
        "not also without it (their plain row is their driving weights', "
        "e.g. models/reader320's is models/tiny320's).",
    )
    predictions: Path | None = setting(
        None,
        'Open loop (--data): also score text answers, JSON lines {"id": record_id, '
        '"answer": text}, e.g. a VLM fine-tuned on `nova-data export` (docs/export.md).',
        cli=CliForm(path="file"),
    )
    template: Path | None = like(ExportConfig, "template")
    exclude_logged_collisions: bool = setting(
        True,
        "Open loop: a plan's collision at a step where the logged future itself collides "
        "counts as none (ST-P3 / UniAD); --count-logged-collisions counts every collision "
        "(the expert row then shows the floor).",
        cli=CliForm(flag="--exclude-logged-collisions/--count-logged-collisions"),
    )
    workers: int = like(AblationConfig, "workers")

    def __post_init__(self) -> None:
        check_declared(self)
