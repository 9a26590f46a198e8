"""What ``nova-data export --to wod-e2e-submission`` submits: :class:`SubmissionInputs`,
each setting declared once (:mod:`nova_data.config.settings`); torch-free, so the command
line offers the options without importing the model."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, like, setting
from nova_data.drive.scoring.score_config import ScoreConfig

__all__ = ["PLAN_BASELINES", "SubmissionInputs"]

PLAN_BASELINES = ("constant-velocity", "logged-future")


@dataclass(frozen=True)
class SubmissionInputs:
    """The plans submitted (exactly one of ``checkpoint``, ``predictions``,
    ``plan_baseline``), the frames and the submission's metadata."""

    checkpoint: Path | None = setting(
        None,
        "wod-e2e-submission: the training run whose plans are submitted.",
        cli=CliForm(path="dir"),
    )
    predictions: Path | None = like(
        ScoreConfig,
        "predictions",
        help="wod-e2e-submission: text answers (JSON lines, as score --predictions reads) "
        "whose waypoints are submitted.",
    )
    plan_baseline: str | None = setting(
        None,
        "wod-e2e-submission: submit a reference row's plans instead (a format check).",
        choices=PLAN_BASELINES,
    )
    frames: Path | None = setting(
        None,
        "wod-e2e-submission: the frames to submit (test_sequence_frames_for_submission.json) "
        "[default: every record with a source frame name].",
        cli=CliForm(path="file"),
    )
    submission_meta: Path | None = setting(
        None,
        "wod-e2e-submission: TOML of the submission's metadata (account_name, "
        "unique_method_name, uses_public_model_pretraining, num_model_parameters; authors, "
        "affiliation, description, method_link, public_model_names).",
        cli=CliForm(path="file"),
    )

    def __post_init__(self) -> None:
        check_declared(self)

    def given(self) -> list[str]:
        """The options given, as flags (``--checkpoint``, ...)."""
        return ["--" + f.name.replace("_", "-") for f in fields(self) if getattr(self, f.name)]
