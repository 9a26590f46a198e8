"""``nova-data build-shards`` (its options are BuildConfig's declared settings and those of
the source it reads), ``nova-data validate`` and ``nova-data inspect``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click
from nova_data_cli.declared import (
    SectionedCommand,
    config_values,
    declared_options,
    declared_params,
)
from nova_data_cli.params import NonEmptyPath

from nova_data.build import BuildConfig, build_shards
from nova_data.reading.check import validate_dataset, validate_sources
from nova_data.sources.registry import source_names, source_spec
from nova_data.storage.store import redacted, shown_uri


def _named_source(args: list[str]) -> str:
    """The source a command line reads: its ``--source``, else nuscenes with ``--root``
    and the town without (as BuildConfig resolves it)."""
    for i, arg in enumerate(args):
        if arg == "--source" and i + 1 < len(args):
            return args[i + 1]
        if arg.startswith("--source="):
            return arg.split("=", 1)[1]
    rooted = any(a == "--root" or a.startswith("--root=") for a in args)
    return "nuscenes" if rooted else "town"


class SourceCommand(SectionedCommand):
    """build-shards: the shared options, then the options of the source the command line
    names (``--source NAME``; its module imported only for that source), under their own
    heading."""

    section_title = "Options of --source {}"

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        name = _named_source(args)
        shared = [p for p in self.params if getattr(p, "section", None) is None]
        own = []
        if name in source_names():
            own = declared_params(source_spec(name).options, section=name)
        self.params = shared + own
        ctx.meta["nova_data.source"] = name
        try:
            return super().parse_args(ctx, args)
        except click.NoSuchOption as exc:
            raise _with_its_source(exc, name) from None


def _with_its_source(exc: click.NoSuchOption, name: str) -> click.UsageError:
    """An unknown option's error, naming the source whose option it is, if any."""
    for other in source_names():
        flags = {o for p in declared_params(source_spec(other).options) for o in p.opts}
        if other != name and exc.option_name in flags:
            return click.UsageError(
                f"{exc.option_name} is an option of --source {other}; this build reads {name}",
                exc.ctx,
            )
    return exc


_SOURCES_HELP = (
    "Sources: "
    + ", ".join(source_names())
    + ". `nova-data build-shards --source NAME --help` lists a source's own options."
)


@click.command("build-shards", cls=SourceCommand, epilog=_SOURCES_HELP)
@declared_options(BuildConfig)
@click.pass_context
def build_shards_cmd(ctx: click.Context, **options) -> None:
    """Convert driving logs into validated Parquet shards plus a manifest (resumable)."""
    spec = source_spec(ctx.meta["nova_data.source"])
    shared = {k: v for k, v in options.items() if k in _SHARED}
    own = {k: v for k, v in options.items() if k not in _SHARED}
    values = config_values(BuildConfig, shared)
    values["source_options"] = spec.options(**config_values(spec.options, own))
    cfg = BuildConfig(**values)
    result, took = _build_with_progress(cfg)
    _report(result, took)


# The dests of BuildConfig's own options (the others are the source's).
_SHARED = {p.name for p in build_shards_cmd.params}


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
@click.option(
    "--sources",
    is_flag=True,
    help="Also check the source files the build recorded (size and sha256) are unchanged.",
)
def validate_cmd(root: str, no_records: bool, sources: bool) -> None:
    """Check every shard against the manifest and every record against the contract.

    ROOT is a dataset folder or a filesystem URI (as build-shards' --out).
    """
    problems = validate_dataset(root, records=not no_records)
    if sources:
        problems += validate_sources(root)
    shown = shown_uri(root)
    for p in problems:
        click.echo(redacted(p, root))
    if problems:
        click.echo(f"{len(problems)} problem(s) in {shown}", err=True)
        raise SystemExit(1)
    click.echo(f"{shown}: OK")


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

    from nova_data.reading.inspect_sheet import contact_sheet, records_from_dataset

    if bool(record_id) == bool(episode_id):
        raise click.UsageError("give exactly one of --record or --episode")
    records = records_from_dataset(root, record_id=record_id, episode_id=episode_id)
    sheet = np.concatenate([contact_sheet(r) for r in records], axis=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), sheet):
        raise click.ClickException(f"{out}: could not write the PNG")
    click.echo(f"wrote {len(records)} frame(s) to {out}")
