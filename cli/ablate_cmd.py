"""``nova-data ablate``: the paper's Table II on your shards and the synthetic town."""

from __future__ import annotations

from pathlib import Path

import click
from nova_data_cli.params import FiniteFloat, FiniteFloatRange, NonEmptyPath

# Torch-free imports only at module level: every command (and every worker that build-shards
# spawns from the CLI) imports this module.
from nova_data_cli.score_cmd import episode_workers_option

from nova_data.drive.model.config import PRESETS, VARIANTS


@click.command("ablate")
@click.option(
    "--data",
    type=NonEmptyPath(path_type=Path, exists=True, file_okay=False),
    required=True,
    help="Shards to train every variant on (build-shards output).",
)
@click.option("--out", type=NonEmptyPath(path_type=Path), required=True, help="Folder for runs.")
@click.option(
    "--variants",
    default=",".join(VARIANTS),
    show_default=True,
    help="Comma-separated variants; full (no ablation) is the reference row. Also "
    "goal-command, goal-intent, goal-route-text: the full model trained and driven with "
    "the goal in that mode (docs/goal-prompt.md).",
)
@click.option("--preset", type=click.Choice(sorted(PRESETS)), default="tiny", show_default=True)
@click.option("--steps", type=click.IntRange(min=1), default=100, show_default=True)
@click.option("--batch-size", type=click.IntRange(min=1), default=16, show_default=True)
@click.option("--lr", type=FiniteFloat, default=1e-3, show_default=True)
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Training and town seed.")
@click.option(
    "--max-episode-s",
    type=FiniteFloatRange(min=1.0),
    default=None,
    help="Cap every episode's time limit (smoke runs).",
)
@episode_workers_option
def ablate_cmd(
    data, out, variants, preset, steps, batch_size, lr, episodes, seed, max_episode_s, workers
) -> None:
    """Train and score every Table II variant with the same seeds and budget."""
    from nova_data.drive.scoring.ablate import AblationConfig, run_ablations
    from nova_data.drive.scoring.report import write_figures, write_table2
    from nova_data.errors import NovaDataError

    try:
        cfg = AblationConfig(
            data=data,
            out=out,
            variants=tuple(v.strip() for v in variants.split(",") if v.strip()),
            preset=preset,
            steps=steps,
            batch_size=batch_size,
            lr=lr,
            episodes=episodes,
            seed=seed,
            max_episode_s=max_episode_s,
            workers=workers,
        )
        rows = run_ablations(cfg, lambda v, stage: click.echo(f"{v}: {stage}", err=True))
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(write_table2(rows, out))
    click.echo(f"Table II: {out / 'table2.md'} (and table2.json)")
    for line in write_figures(rows, out, seed=seed):
        click.echo(line)
