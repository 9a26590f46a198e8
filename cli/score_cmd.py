"""``nova-data score``: closed loop in the synthetic town (Table I) or open loop on shards."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.command("score")
@click.option(
    "--checkpoint",
    "run",
    type=click.Path(path_type=Path, exists=True, file_okay=False),
    default=None,
    help="Training run folder (config.json + checkpoint.pt). Without it only the reference rows.",
)
@click.option(
    "--town", is_flag=True, help="Closed loop in held-out synthetic-town episodes (the default)."
)
@click.option(
    "--data",
    type=click.Path(path_type=Path, exists=True, file_okay=False),
    default=None,
    help="Open loop on these shards instead.",
)
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Town seed.")
@click.option(
    "--out", type=click.Path(path_type=Path), default=Path("score_out"), show_default=True
)
@click.option(
    "--baselines/--no-baselines",
    default=True,
    show_default=True,
    help="Also score the expert, constant velocity and goal-ignoring lane following.",
)
def score_cmd(run, town, data, episodes, seed, out, baselines) -> None:
    """Score a model: SR / SPL / collisions in the town, or open-loop errors on shards."""
    from nova_data.model.inference import Policy

    policy = Policy.load(run) if run else None
    if data is not None:
        if policy is None:
            raise click.UsageError("open-loop scoring (--data) needs --checkpoint")
        from nova_data.scoring.open_loop import score_open_loop

        result = score_open_loop(policy, data)
        out.mkdir(parents=True, exist_ok=True)
        (out / "open_loop.json").write_text(json.dumps(result, indent=1))
        click.echo(json.dumps(result["all"], indent=1))
        return
    from nova_data.scoring.closed_loop import run_episodes, summarize
    from nova_data.scoring.controllers import ConstantVelocity, Expert, LaneFollower, ModelDriver
    from nova_data.scoring.report import write_report
    from nova_data.town.config import TownConfig

    controllers = [Expert(), ConstantVelocity(), LaneFollower()] if baselines else []
    rows = []
    with click.progressbar(length=len(controllers) + (policy is not None), label="scoring") as bar:
        for controller in controllers:
            rows.append(summarize(run_episodes(controller, episodes, seed=seed)))
            bar.update(1)
        if policy is not None:
            manifest = json.loads(
                (
                    Path(json.loads((run / "config.json").read_text())["train"]["data"])
                    / "manifest.json"
                ).read_text()
            )
            rcfg = _record_config(manifest)
            driver = ModelDriver(policy, rcfg)
            rows.append(
                summarize(
                    run_episodes(
                        driver,
                        episodes,
                        seed=seed,
                        render=True,
                        config=TownConfig(image_size=(400, 225)),
                    )
                )
            )
            bar.update(1)
    click.echo(write_report(rows, out))


def _record_config(manifest: dict):
    """The record config the model was trained on (from the shards' manifest)."""
    from dataclasses import fields

    from nova_data.features.depth import DepthConfig
    from nova_data.features.goals import GoalConfig
    from nova_data.features.map_raster import MapRasterConfig
    from nova_data.features.motion import MotionConfig
    from nova_data.records import RecordConfig

    raw = manifest["config"]["record"]
    parts = {
        "depth": DepthConfig,
        "map": MapRasterConfig,
        "goal": GoalConfig,
        "motion": MotionConfig,
    }
    kwargs = {}
    for f in fields(RecordConfig):
        value = raw.get(f.name)
        if f.name in parts:
            value = parts[f.name](
                **{k: (tuple(v) if isinstance(v, list) else v) for k, v in value.items()}
            )
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    return RecordConfig(**kwargs)
