"""``nova-data ablate``: the paper's Table II on your shards and the synthetic town."""

from __future__ import annotations

import click
from nova_data_cli.declared import config_values, declared_options

from nova_data.drive.scoring.ablation_config import AblationConfig


@click.command("ablate")
@declared_options(AblationConfig)
def ablate_cmd(**options) -> None:
    """Train and score every Table II variant with the same seeds and budget."""
    from nova_data.drive.scoring.ablate import run_ablations
    from nova_data.drive.scoring.report import write_figures, write_table2

    cfg = AblationConfig(**config_values(AblationConfig, options))
    rows = run_ablations(cfg, lambda v, stage: click.echo(f"{v}: {stage}", err=True))
    click.echo(write_table2(rows, cfg.out))
    click.echo(f"Table II: {cfg.out / 'table2.md'} (and table2.json)")
    for line in write_figures(rows, cfg.out, seed=cfg.seed):
        click.echo(line)
