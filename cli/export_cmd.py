"""``nova-data export`` (its options are ExportRequest's, ExportConfig's and, for a
submission, SubmissionInputs' declared settings): shards -> LLaVA, ShareGPT (LLaMA-Factory)
or Hugging Face datasets, or a method's plans -> a WOD-E2E challenge submission."""

from __future__ import annotations

import json
from pathlib import Path

import click
from nova_data_cli.declared import config_values, declared_options, declared_params
from nova_data_cli.params import NonEmptyPath

from nova_data.config.check import check_setting
from nova_data.drive.scoring.submission_config import SubmissionInputs
from nova_data.errors import ConfigError
from nova_data.export.config import SUBMISSION, ExportConfig, ExportRequest


def _split(options: dict, cls: type) -> dict:
    """The options that are settings of ``cls``."""
    return {k: v for k, v in options.items() if k in _DESTS[cls]}


@click.command("export")
@click.argument("shards", type=NonEmptyPath(path_type=Path, exists=True, file_okay=False))
@declared_options(ExportRequest)
@declared_options(ExportConfig)
@declared_options(SubmissionInputs)
def export_cmd(shards, **options) -> None:
    """Write the records of SHARDS as conversations for vision-language trainers
    (resumable), or a method's plans on SHARDS as a WOD-E2E challenge submission."""
    from nova_data.export.run import export

    request = ExportRequest(**config_values(ExportRequest, _split(options, ExportRequest)))
    values = config_values(ExportConfig, _split(options, ExportConfig))
    inputs = SubmissionInputs(**config_values(SubmissionInputs, _split(options, SubmissionInputs)))
    if request.to == SUBMISSION:  # its splits are checked as the export's are
        check_setting(ExportConfig, "splits", values.get("splits", ()))
        _submission(shards, values["out"], values.get("splits", ()), values.get("template"), inputs)
        return
    if inputs.given():
        raise click.UsageError(f"{', '.join(inputs.given())}: only for --to {SUBMISSION}")
    cfg = ExportConfig(shards=shards, to=request.to, **values)
    result = export(cfg)
    counts = ", ".join(f"{split} {n}" for split, n in result.records.items())
    click.echo(
        f"exported {counts} records to {result.out} ({result.parts_done} part(s) written, "
        f"{result.parts_reused} reused)"
    )
    if request.report:
        click.echo(_report_table(result.token_report))
        click.echo(json.dumps(result.token_report["counters"], indent=1))


# Each config's option dests.
_DESTS = {
    cls: {p.name for p in declared_params(cls)}
    for cls in (ExportRequest, ExportConfig, SubmissionInputs)
}


def _submission(shards, out, splits, template, inputs: SubmissionInputs) -> None:
    """The plans of one method on SHARDS' WOD-E2E frames as a challenge submission."""
    checkpoint, predictions, plan_baseline = (
        inputs.checkpoint,
        inputs.predictions,
        inputs.plan_baseline,
    )
    frames, meta_path = inputs.frames, inputs.submission_meta
    import tomllib

    from nova_data.drive.scoring import wod_e2e_submission as sub
    from nova_data.drive.scoring.open_loop import future_step_s, score_open_loop, score_text_answers
    from nova_data.drive.scoring.rater_feedback import rfs_reference_plans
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
        raw = tomllib.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{meta_path}: not readable TOML ({exc})") from None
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
    click.echo(f"wrote {len(chosen)} frame predictions to {archive} (read back and checked)")


def _report_table(report: dict) -> str:
    lines = ["| turn | counter | min | median | max |", "| --- | --- | ---: | ---: | ---: |"]
    for turn, per in report["turns"].items():
        for name, s in per.items():
            lines.append(f"| {turn} | {name} | {s['min']} | {s['median']:g} | {s['max']} |")
    return "\n".join(lines)
