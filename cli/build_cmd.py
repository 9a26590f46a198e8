"""``nova-data build-shards`` (its options are BuildConfig's declared settings),
``nova-data validate`` and ``nova-data inspect``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click
from nova_data_cli.declared import config_values, declared_options
from nova_data_cli.params import NonEmptyPath

from nova_data.build import BuildConfig, build_shards
from nova_data.check_dataset import validate_dataset
from nova_data.errors import NovaDataError


@click.command("build-shards")
@declared_options(BuildConfig)
def build_shards_cmd(**options) -> None:
    """Convert driving logs into validated Parquet shards plus a manifest (resumable)."""
    try:
        cfg = BuildConfig(**config_values(BuildConfig, options))
        result, took = _build_with_progress(cfg)
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    _report(result, took)


def _build_with_progress(cfg: BuildConfig) -> tuple:
    """``build_shards(cfg)`` with a progress bar of scenes and frames/s on stderr; returns
    its result and the seconds it took."""
    start = time.perf_counter()
    with click.progressbar(
        length=1, label="scenes", file=sys.stderr, show_pos=True, show_eta=True
    ) as bar:
        tasks_started = [start]

        def progress(done: int, records: int, total: int) -> None:
            bar.length = total  # known once the scenes are listed; gives the ETA
            if done == 0:  # conversion starts now: frames/s excludes town synthesis
                tasks_started[0] = time.perf_counter()
                return
            rate = records / max(time.perf_counter() - tasks_started[0], 1e-6)
            bar.label = f"scenes ({records} records, {rate:.1f} frames/s)"
            bar.update(1)

        result = build_shards(cfg, progress)
    return result, time.perf_counter() - start


def _report(result, took: float) -> None:
    """The build's summary on stdout, each failed scene on stderr; exit 1 if it failed."""
    click.echo(
        f"built {result.records} records in {result.shards} shard(s), {result.bytes / 1e6:.1f} MB, "
        f"{len(result.errors)} failed scene(s), {result.skipped_done} already done, {took:.1f} s"
    )
    if result.peak_worker_rss_mb:
        click.echo(f"peak worker memory: {result.peak_worker_rss_mb:.0f} MB RSS")
    click.echo(f"manifest: {result.manifest_path}")
    for err in result.errors:
        click.echo(f"  failed {err['scene']}: {err['reason']}", err=True)
    if result.failed:
        raise SystemExit(1)


@click.command("validate")
@click.argument("root")
@click.option("--no-records", is_flag=True, help="Check files and checksums only (fast).")
def validate_cmd(root: str, no_records: bool) -> None:
    """Check every shard against the manifest and every record against the contract.

    ROOT is a dataset folder or a filesystem URI (as build-shards' --out).
    """
    try:
        problems = validate_dataset(root, records=not no_records)
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    for p in problems:
        click.echo(p)
    if problems:
        click.echo(f"{len(problems)} problem(s) in {root}", err=True)
        raise SystemExit(1)
    click.echo(f"{root}: OK")


@click.command("inspect")
@click.argument("root", type=NonEmptyPath(path_type=Path, exists=True, file_okay=False))
@click.option("--record", "record_id", default=None, help="One record id.")
@click.option("--episode", "episode_id", default=None, help="Every frame of one episode.")
@click.option(
    "--out", type=NonEmptyPath(path_type=Path, dir_okay=False), required=True, help="PNG to write."
)
def inspect_cmd(root: Path, record_id: str | None, episode_id: str | None, out: Path) -> None:
    """Draw a contact sheet (one row per frame) of a record or an episode."""
    import cv2
    import numpy as np

    from nova_data.inspect_sheet import contact_sheet, records_from_dataset

    if bool(record_id) == bool(episode_id):
        raise click.UsageError("give exactly one of --record or --episode")
    try:
        records = records_from_dataset(root, record_id=record_id, episode_id=episode_id)
    except NovaDataError as exc:
        raise click.ClickException(str(exc)) from exc
    sheet = np.concatenate([contact_sheet(r) for r in records], axis=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), sheet):
        raise click.ClickException(f"{out}: could not write the PNG")
    click.echo(f"wrote {len(records)} frame(s) to {out}")
