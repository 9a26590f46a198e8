"""``nova-data synth`` (its options are SynthConfig's and TownConfig's declared settings):
write synthetic-town drives as a nuScenes, Waymo, WOD-E2E or Argoverse 2 dataset."""

from __future__ import annotations

import sys

import click
from nova_data_cli.declared import config_values, declared_options

from nova_data.town.config import TownConfig
from nova_data.town.export.synth import SynthConfig, synthesize

# The dests of SynthConfig's options (the others are the town's).
_SYNTH = {f for f in SynthConfig.__dataclass_fields__}


@click.command()
@declared_options(SynthConfig)
@declared_options(TownConfig)
def synth(**options) -> None:
    """Drive the synthetic town and write the logs in a real dataset format."""
    own = {k: v for k, v in options.items() if k in _SYNTH}
    town = {k: v for k, v in options.items() if k not in _SYNTH}
    cfg = SynthConfig(**config_values(SynthConfig, own))
    config = cfg.town(TownConfig(**config_values(TownConfig, town)))
    with click.progressbar(length=cfg.scenes, label=f"synth {cfg.format}", file=sys.stderr) as bar:
        last = [0]

        def progress(done: int) -> None:
            bar.update(done - last[0])
            last[0] = done

        path = synthesize(
            cfg.format,
            cfg.out,
            config,
            seed=cfg.seed,
            scenes=cfg.scenes,
            workers=cfg.workers,
            progress=progress,
            split=cfg.e2e_split,
            av2_split=cfg.av2_split,
            traps=cfg.e2e_traps,
            image_scale=cfg.e2e_scale,
        )
    click.echo(f"wrote {cfg.scenes} {cfg.format} scene(s) to {path}")
