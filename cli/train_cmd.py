"""``nova-data train``: train the reference NovaDrive model on shards."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from nova_data_cli.declared import SectionedCommand, option_for
from nova_data_cli.params import DatasetLocation, NonEmptyPath

from nova_data.drive.model.train_config import setting_fields


def setting_options(command):
    """One option per training setting (train_config.py), named, typed, defaulted and
    explained by its declaration there: ``lr`` becomes ``--lr``, a bool a flag; ``--help``
    lists them by recipe section."""
    for name, (section, field, hint) in reversed(setting_fields().items()):
        command = option_for(name, field, hint, section)(command)
    return command


@click.command("train", cls=SectionedCommand)
@click.option(
    "--data",
    type=DatasetLocation(),
    required=True,
    multiple=True,
    help="Dataset folder from build-shards, or its URI (s3://bucket/prefix, gs://, fsspec; "
    "shards are cached under $XDG_CACHE_HOME/nova-data/shards); give it more than once "
    "to train on several built with the same record settings.",
)
@click.option("--out", type=NonEmptyPath(path_type=Path), required=True, help="Run folder.")
@click.option(
    "--recipe",
    type=NonEmptyPath(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help="A training recipe (TOML: [run], [optim], [loss], [model], [init]; the packed "
    "models' are in recipes/); options given on the command line override it.",
)
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last checkpoint.")
@setting_options
@click.option(
    "--log-every",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Without a terminal (a log file, CI): print the loss every this many steps (and "
    "at the last); on a terminal a progress bar shows every step.",
)
def train_cmd(data, out, recipe, log_every, **options) -> None:
    """Train NovaDrive; writes checkpoint.pt, metrics.jsonl, loss.png and summary.json.

    Options not given on the command line take the recipe's value (--recipe), else their
    default."""
    from click.core import ParameterSource

    from nova_data.drive.model.recipe import load_recipe
    from nova_data.drive.model.train_config import TrainConfig

    ctx = click.get_current_context()
    # a bad combination of options is the user's to fix: a message, not a traceback
    settings = load_recipe(recipe) if recipe is not None else {}
    for name, value in options.items():
        if name not in settings or ctx.get_parameter_source(name) != ParameterSource.DEFAULT:
            settings[name] = value
    cfg = TrainConfig.of(data[0] if len(data) == 1 else tuple(data), out, **settings)
    summary = _train_with_progress(cfg, log_every)
    click.echo(
        f"steps {summary['steps']}; val action MSE {summary['model_val_action_mse']:.5f} "
        f"vs constant baseline {summary['constant_baseline_val_action_mse']:.5f} (validated on the "
        f"{summary['validated_on']}); run in {out}"
    )


def _train_with_progress(cfg, log_every: int) -> dict:
    """``train(cfg)`` with its progress on stderr: a bar on a terminal, else one line every
    ``log_every`` steps and at the last."""
    from nova_data.drive.model.train import train

    def line(row: dict) -> str:
        return f"train loss {row['loss']:.4f} ({row['samples_per_s']:.1f} samples/s)"

    if not sys.stderr.isatty():

        def every(row: dict) -> None:
            if row["step"] % log_every == 0 or row["step"] == row["total_steps"]:
                click.echo(f"step {row['step']}/{row['total_steps']}: {line(row)}", err=True)

        return train(cfg, every)
    with click.progressbar(length=1, label="train", file=sys.stderr, show_eta=True) as bar:

        def progress(row: dict) -> None:
            bar.length = row["total_steps"]
            bar.label = line(row)
            bar.update(1)

        return train(cfg, progress)
