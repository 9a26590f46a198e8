"""``nova-data synth``: write synthetic-town drives as a nuScenes or Waymo dataset."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click
from nova_data_cli.declared import config_values, declared_options
from nova_data_cli.params import FiniteFloatRange, NonEmptyPath

from nova_data.errors import NovaDataError
from nova_data.town.config import TownConfig
from nova_data.town.export.synth import FORMATS, synthesize


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise click.BadParameter(f"{text!r}: expected WIDTHxHEIGHT, e.g. 1600x900") from exc
    return w, h


@click.command()
@click.option(
    "--format",
    "fmt",
    type=click.Choice(FORMATS),
    default="nuscenes",
    show_default=True,
    help="On-disk layout to write.",
)
@click.option(
    "--out",
    type=NonEmptyPath(path_type=Path),
    required=True,
    help="Output folder (must not exist or be empty).",
)
@click.option(
    "--scenes",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Scenes (nuScenes) or segments (Waymo) to drive.",
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Town and traffic seed: same seed and options, same bytes.",
)
@declared_options(TownConfig)
@click.option(
    "--image-size",
    default=None,
    help="Camera WIDTHxHEIGHT [default: 1600x900 nuScenes, 1920x1280 Waymo].",
)
@click.option(
    "--e2e-split",
    type=click.Choice(["training", "validation", "testing"]),
    default="validation",
    show_default=True,
    help="waymo-e2e: the split written (validation carries rated trajectories, testing no future).",
)
@click.option(
    "--e2e-scale",
    type=FiniteFloatRange(min=0.02, max=1.0),
    default=0.25,
    show_default=True,
    help="waymo-e2e: the cameras' size as a share of the release's (972x1079, 972x587, 972x551).",
)
@click.option(
    "--e2e-traps/--no-e2e-traps",
    default=True,
    show_default=True,
    help="waymo-e2e: reproduce the release's known problems (shuffled shards, zero "
    "timestamps, calibrations out of order and changing, indices past 0, short and "
    "missing ratings, differing lengths: docs/sources-waymo-e2e.md).",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=os.cpu_count() or 1,
    show_default="CPU count",
    help="Scenes rendered in parallel.",
)
def synth(
    fmt, out, scenes, seed, image_size, e2e_split, e2e_scale, e2e_traps, workers, **town
) -> None:
    """Drive the synthetic town and write the logs in a real dataset format."""
    kwargs = {}
    if image_size:
        kwargs["waymo_image_size" if fmt == "waymo" else "image_size"] = _size(image_size)
    try:
        # The town's settings synth offers are TownConfig's declared ones (town/config.py).
        config = TownConfig(**config_values(TownConfig, town), **kwargs)
        with click.progressbar(length=scenes, label=f"synth {fmt}", file=sys.stderr) as bar:
            last = [0]

            def progress(done: int) -> None:
                bar.update(done - last[0])
                last[0] = done

            path = synthesize(
                fmt,
                out,
                config,
                seed=seed,
                scenes=scenes,
                workers=workers,
                progress=progress,
                split=e2e_split,
                traps=e2e_traps,
                image_scale=e2e_scale,
            )
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"wrote {scenes} {fmt} scene(s) to {path}")
