"""``nova-data train``: train the reference NovaDrive model on shards."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from nova_data_cli.params import DatasetLocation, FiniteFloat, FiniteFloatRange, NonEmptyPath

from nova_data.drive.model.config import (
    ABLATIONS,
    LIGHT_SOURCES,
    LR_SCHEDULES,
    PRESETS,
    SPEED_SPACES,
    SPEED_TARGETS,
)
from nova_data.errors import NovaDataError
from nova_data.features.goals import GOAL_MODES


@click.command("train")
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
@click.option("--preset", type=click.Choice(sorted(PRESETS)), default="tiny", show_default=True)
@click.option(
    "--epochs",
    type=click.IntRange(min=1),
    default=None,
    help="Epochs [default: 10 unless --steps].",
)
@click.option(
    "--steps", type=click.IntRange(min=1), default=None, help="Optimiser steps (instead of epochs)."
)
@click.option("--batch-size", type=click.IntRange(min=1), default=32, show_default=True)
@click.option("--lr", type=FiniteFloat, default=2e-4, show_default=True)
@click.option("--ablation", type=click.Choice(ABLATIONS), default=None, help="A Table II ablation.")
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda, cuda:1, ...")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last checkpoint.")
@click.option(
    "--init",
    type=NonEmptyPath(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help="Start from this checkpoint's weights (e.g. fine-tune the top layers).",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--val-every", type=click.IntRange(min=1), default=100, show_default=True)
@click.option(
    "--lr-schedule",
    type=click.Choice(LR_SCHEDULES),
    default="constant",
    show_default=True,
    help="cosine: from --lr down to --lr / 20 at the last step.",
)
@click.option(
    "--balance-steer",
    type=FiniteFloatRange(min=0.0, max=1.0),
    default=0.0,
    show_default=True,
    help="Weight frames by inverse frequency of |steer| to this power (0 off, 1 balanced).",
)
@click.option(
    "--balance-start",
    type=FiniteFloatRange(min=0.0, max=1.0),
    default=0.0,
    show_default=True,
    help="With --ego-history: weight pulling away against waiting at each stop length to "
    "this power (0 off, 1 balanced; docs/model.md).",
)
@click.option(
    "--speed-loss",
    type=click.Choice(SPEED_SPACES),
    default="linear",
    show_default=True,
    help="sqrt: compare speeds as sqrt(v + c), weighing errors near a stop more (docs/model.md).",
)
@click.option(
    "--ego-history",
    is_flag=True,
    help="Give the model how long it has stood still, from past_speed_mps (docs/model.md).",
)
@click.option(
    "--ego-min-stop-steps",
    type=click.IntRange(1, None),
    default=1,
    show_default=True,
    help="With --ego-history: past steps (0.5 s each) a stop lasts before the token shows it.",
)
@click.option(
    "--speed-target",
    type=click.Choice(SPEED_TARGETS),
    default="now",
    show_default=True,
    help="next: train the speed on the expert's mean speed over the next 0.5 s (docs/model.md).",
)
@click.option(
    "--goal-skip",
    is_flag=True,
    help="Add an MLP of the goal waypoint's values to the action head's output (docs/model.md).",
)
@click.option(
    "--future-loss",
    type=FiniteFloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="Weight of an auxiliary loss on a head that predicts the expert's future path "
    "(the records' future steps; 0: no such head; docs/model.md).",
)
@click.option(
    "--colour-pool",
    is_flag=True,
    help="Add max-pooled conv features of the camera to the action token (docs/model.md).",
)
@click.option(
    "--light-loss",
    type=FiniteFloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="Weight of an auxiliary loss on a head that names the light ahead (none, green, "
    "yellow, red), labelled from the town's light schedule; synthetic-town shards only "
    "(0: no such head; docs/model.md).",
)
@click.option(
    "--light-from",
    type=click.Choice(LIGHT_SOURCES),
    default="act",
    show_default=True,
    help="What the light head reads: the action token, or the camera alone (a reader apart "
    "from the policy; docs/model.md).",
)
@click.option(
    "--goal-mode",
    type=click.Choice(GOAL_MODES),
    default=None,
    help="The goal prompt's form to train on: waypoint, command, intent or route_text, "
    "written from the records' goal columns [default: the mode the shards were built in] "
    "(docs/goal-prompt.md).",
)
@click.option(
    "--log-every",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Without a terminal (a log file, CI): print the loss every this many steps (and "
    "at the last); on a terminal a progress bar shows every step.",
)
@click.option(
    "--train-added-only",
    is_flag=True,
    help="With --init: train only the parts this run adds (a head, the pool); the init "
    "run's weights, and so its driving, stay as they were.",
)
def train_cmd(data, out, recipe, log_every, **options) -> None:
    """Train NovaDrive; writes checkpoint.pt, metrics.jsonl, loss.png and summary.json.

    Options not given on the command line take the recipe's value (--recipe), else their
    default."""
    from click.core import ParameterSource

    from nova_data.drive.model.recipe import load_recipe
    from nova_data.drive.model.train import TrainConfig

    ctx = click.get_current_context()
    try:  # a bad combination of options is the user's to fix: a message, not a traceback
        settings = load_recipe(recipe) if recipe is not None else {}
        for name, value in options.items():
            if name not in settings or ctx.get_parameter_source(name) != ParameterSource.DEFAULT:
                settings[name] = value
        cfg = TrainConfig(data=data[0] if len(data) == 1 else tuple(data), out=out, **settings)
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    try:
        summary = _train_with_progress(cfg, log_every)
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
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
