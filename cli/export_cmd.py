"""``nova-data export``: shards -> LLaVA, ShareGPT (LLaMA-Factory) or Hugging Face datasets,
or a method's plans -> a WOD-E2E challenge submission."""

from __future__ import annotations

import json
from pathlib import Path

import click
from nova_data_cli.declared import config_values, declared_options, setting_option
from nova_data_cli.params import NonEmptyPath

from nova_data.config.check import check_setting
from nova_data.errors import NovaDataError
from nova_data.export.config import FORMATS, ExportConfig

# Shared with `score --predictions`, which must read answers in the export's format.
template_option = setting_option(ExportConfig, "template")
_SUBMISSION = "wod-e2e-submission"


@click.command("export")
@click.argument("shards", type=NonEmptyPath(path_type=Path, exists=True, file_okay=False))
@click.option(
    "--to",
    "to",
    type=click.Choice([*FORMATS, _SUBMISSION]),
    required=True,
    help="llava: <split>.json + images/; sharegpt: LLaMA-Factory's layout + dataset_info.json; "
    "hf: a Hugging Face datasets folder (Parquet + README.md); wod-e2e-submission: the "
    "WOD-E2E challenge's submission protos of a method's plans (+ .tar.gz).",
)
@declared_options(ExportConfig)
@click.option(
    "--report",
    is_flag=True,
    help="Print the token counts of each turn (min / median / max).",
)
@click.option(
    "--checkpoint",
    type=NonEmptyPath(path_type=Path, exists=True, file_okay=False),
    default=None,
    help="wod-e2e-submission: the training run whose plans are submitted.",
)
@click.option(
    "--predictions",
    type=NonEmptyPath(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help="wod-e2e-submission: text answers (JSON lines, as score --predictions reads) "
    "whose waypoints are submitted.",
)
@click.option(
    "--plan-baseline",
    type=click.Choice(["constant-velocity", "logged-future"]),
    default=None,
    help="wod-e2e-submission: submit a reference row's plans instead (a format check).",
)
@click.option(
    "--frames",
    type=NonEmptyPath(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help="wod-e2e-submission: the frames to submit (test_sequence_frames_for_submission.json) "
    "[default: every record with a source frame name].",
)
@click.option(
    "--submission-meta",
    type=NonEmptyPath(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help="wod-e2e-submission: TOML of the submission's metadata (account_name, "
    "unique_method_name, uses_public_model_pretraining, num_model_parameters; authors, "
    "affiliation, description, method_link, public_model_names).",
)
def export_cmd(
    shards, to, report, checkpoint, predictions, plan_baseline, frames, submission_meta, **options
) -> None:
    """Write the records of SHARDS as conversations for vision-language trainers
    (resumable), or a method's plans on SHARDS as a WOD-E2E challenge submission."""
    from nova_data.export.run import export

    try:
        values = config_values(ExportConfig, options)
        if to == _SUBMISSION:  # its splits are checked as the export's are
            check_setting(ExportConfig, "splits", values.get("splits", ()))
            _submission(
                shards,
                values["out"],
                values.get("splits", ()),
                values.get("template"),
                checkpoint,
                predictions,
                plan_baseline,
                frames,
                submission_meta,
            )
            return
        given = [
            n
            for n, v in (
                ("--checkpoint", checkpoint),
                ("--predictions", predictions),
                ("--plan-baseline", plan_baseline),
                ("--frames", frames),
                ("--submission-meta", submission_meta),
            )
            if v is not None
        ]
        if given:
            raise click.UsageError(f"{', '.join(given)}: only for --to {_SUBMISSION}")
        cfg = ExportConfig(shards=shards, to=to, **values)
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    result = export(cfg)
    counts = ", ".join(f"{split} {n}" for split, n in result.records.items())
    click.echo(
        f"exported {counts} records to {result.out} ({result.parts_done} part(s) written, "
        f"{result.parts_reused} reused)"
    )
    if report:
        click.echo(_report_table(result.token_report))
        click.echo(json.dumps(result.token_report["counters"], indent=1))


def _submission(
    shards, out, splits, template, checkpoint, predictions, plan_baseline, frames, meta_path
) -> None:
    """The plans of one method on SHARDS' WOD-E2E frames as a challenge submission."""
    import tomllib

    from nova_data.drive.scoring import wod_e2e_submission as sub
    from nova_data.drive.scoring.open_loop import future_step_s, score_open_loop, score_text_answers
    from nova_data.drive.scoring.rater_feedback import rfs_reference_plans
    from nova_data.errors import NovaDataError
    from nova_data.reading.dataset import ShardDataset

    sources = [v for v in (checkpoint, predictions, plan_baseline) if v is not None]
    if len(sources) != 1:
        raise click.UsageError(
            "--to wod-e2e-submission needs exactly one of --checkpoint, --predictions, "
            "--plan-baseline"
        )
    if meta_path is None:
        raise click.UsageError("--to wod-e2e-submission needs --submission-meta FILE (TOML)")
    try:
        try:
            raw = tomllib.loads(meta_path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise click.ClickException(f"{meta_path}: not readable TOML ({exc})") from None
        meta = sub.SubmissionMeta.from_mapping(raw, str(meta_path))
        ds = ShardDataset(shards, transform=None, columns=list(sub.SUBMISSION_COLUMNS))
        rows = [ds[i] for i in range(len(ds))]
        step_s = future_step_s(ds)
        plans: dict = {}
        if checkpoint is not None:
            from nova_data.drive.model.inference import Policy

            score_open_loop(Policy.load(checkpoint), shards, plans=plans)
        elif predictions is not None:
            score_text_answers(shards, predictions, template, plans=plans)
        else:
            refs = rfs_reference_plans(rows, step_s)
            key = (
                "constant velocity"
                if plan_baseline == "constant-velocity"
                else "expert (logged future)"
            )
            plans = {k: v for k, v in refs[key].items() if v is not None}
        wanted = None if frames is None else sub.read_frame_list(frames)
        chosen = sub.frame_predictions(rows, plans, step_s, splits=splits, frames=wanted)
        archive = sub.write_submission(out, meta, chosen)
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"wrote {len(chosen)} frame predictions to {archive} (read back and checked)")


def _report_table(report: dict) -> str:
    lines = ["| turn | counter | min | median | max |", "| --- | --- | ---: | ---: | ---: |"]
    for turn, per in report["turns"].items():
        for name, s in per.items():
            lines.append(f"| {turn} | {name} | {s['min']} | {s['median']:g} | {s['max']} |")
    return "\n".join(lines)
