"""``nova-data build-shards`` and ``nova-data validate``."""

from __future__ import annotations

import os
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import click
from nova_data_cli.params import FiniteFloatRange, NonEmptyPath, NonEmptyText

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from nova_data.build import (
    ON_ERROR,
    OUTPUT_FORMATS,
    SOURCES,
    SPLIT_BY,
    BuildConfig,
    build_shards,
)
from nova_data.check_dataset import validate_dataset
from nova_data.engine import ENGINES, EngineConfig
from nova_data.errors import ConfigError, NovaDataError
from nova_data.records import RecordConfig
from nova_data.sources.nuscenes.table_index import FINGERPRINTS

_SECTIONS = ("depth", "map", "goal", "motion")


def record_config_from_toml(path: Path) -> RecordConfig:
    """[record] keys, and [depth] / [map] / [goal] / [motion] tables, over the defaults."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    base = RecordConfig()
    top = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.get("record", {}).items()}
    for section in _SECTIONS:
        if section in data:
            current = getattr(base, section)
            known = {f.name for f in fields(current)}
            unknown = set(data[section]) - known
            if unknown:
                raise ConfigError(
                    f"{path}: [{section}] has unknown keys {sorted(unknown)}; known {sorted(known)}"
                )
            if not isinstance(data[section], dict):
                raise ConfigError(f"{path}: {section} must be a table ([{section}])")
            values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data[section].items()}
            try:
                top[section] = replace(current, **values)
            except (ConfigError, TypeError, ValueError) as exc:
                raise ConfigError(f"{path}: [{section}]: {exc}") from None
    unknown = set(data) - {"record", *_SECTIONS}
    if unknown:
        raise ConfigError(f"{path}: unknown tables {sorted(unknown)}")
    try:
        # RecordConfig checks every value's type and range (nova_data.config_check).
        return replace(base, **top)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except TypeError as exc:  # e.g. a key given as a table
        raise ConfigError(f"{path}: {exc}") from None


@click.command("build-shards")
@click.option(
    "--source",
    type=click.Choice(SOURCES),
    default=None,
    help="Input kind: nuscenes, waymo (perception v2 / v1), waymo-e2e (end-to-end driving "
    "TFRecords) or town [default: nuscenes with --root, else the synthetic town].",
)
@click.option(
    "--root",
    type=NonEmptyPath(path_type=Path, exists=True, file_okay=False),
    default=None,
    help="Dataset root: nuScenes dataroot (version folder, maps/, can_bus/) or Waymo v2 root.",
)
@click.option(
    "--out",
    type=NonEmptyText,
    required=True,
    help="Dataset folder to build, or a filesystem URI (s3://, gs://, hdfs://, fsspec URIs).",
)
@click.option(
    "--version",
    "version",
    default=None,
    help="nuScenes version folder [default: v1.0-mini; the synthetic town: v1.0-mini up to "
    "10 scenes, v1.0-trainval above].",
)
@click.option(
    "--scenes", default=None, help="Scene names (comma-separated) or a file with one per line."
)
@click.option(
    "--workers", type=click.IntRange(min=1), default=os.cpu_count() or 1, show_default="CPU count"
)
@click.option(
    "--config",
    "config_file",
    type=NonEmptyPath(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help="TOML with [record], [depth], [map], [goal], [motion] settings.",
)
@click.option(
    "--split-file",
    type=NonEmptyPath(path_type=Path, exists=True, dir_okay=False),
    default=None,
    help='JSON {"train": [...], "val": [...], "test": [...]} of log or scene names.',
)
@click.option(
    "--split-by",
    type=click.Choice(SPLIT_BY),
    default="official",
    show_default=True,
    help="Splits of scenes no --split-file names: nuScenes' official scene lists for the "
    "version (mini_train / mini_val, train / val / test) and Waymo's split folders, the log "
    "hash for scenes none names; or the log hash for every scene.",
)
@click.option(
    "--val-fraction",
    type=FiniteFloatRange(0.0, 1.0),
    default=0.2,
    show_default=True,
    help="Share of logs put in val by the log hash.",
)
@click.option(
    "--format",
    "format",
    type=click.Choice(OUTPUT_FORMATS),
    default="parquet",
    show_default=True,
    help="Shard files: Parquet, the MCAP mirror (opens in Foxglove), or both.",
)
@click.option(
    "--camera",
    default=None,
    help="Camera the records use [default: the front one, CAM_FRONT / Waymo FRONT]: a "
    "nuScenes channel (CAM_BACK, ...) or a Waymo camera (FRONT_LEFT, SIDE_LEFT, ...).",
)
@click.option(
    "--sweeps",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Preceding LiDAR sweeps accumulated (motion-compensated) into each key frame.",
)
@click.option(
    "--allow-empty-map",
    is_flag=True,
    help="Waymo: build segments that have no TFRecord map (records say map_available=false).",
)
@click.option(
    "--index-cache",
    type=NonEmptyPath(path_type=Path, file_okay=False),
    default=None,
    help="nuScenes: folder of the cached table index and parsed maps, shared by every "
    "build of a dataroot (waymo-e2e: of the shard index) "
    "[default: $XDG_CACHE_HOME/nova-data, else ~/.cache/nova-data].",
)
@click.option(
    "--index-fingerprint",
    type=click.Choice(FINGERPRINTS),
    default="quick",
    show_default=True,
    help="nuScenes: how the cache recognises unchanged tables: size, mtime and a hash of "
    "each table's first and last MiB (quick), or a hash of every byte (full).",
)
@click.option(
    "--max-speed-mps",
    type=FiniteFloatRange(min=0.1, max=1000.0),
    default=70.0,
    show_default=True,
    help="Fastest ego step between two poses a source accepts; a faster one is a pose "
    "glitch and fails its scene, naming the poses.",
)
@click.option(
    "--max-shard-mb",
    type=FiniteFloatRange(min=0.001),
    default=512.0,
    show_default=True,
    help="Shard size: a new shard starts once the current one holds this many MB.",
)
@click.option("--on-error", type=click.Choice(ON_ERROR), default="skip", show_default=True)
@click.option(
    "--max-error-rate",
    type=FiniteFloatRange(0.0, 1.0),
    default=0.1,
    show_default=True,
    help="With --on-error skip: fail the run when more scenes than this share fail.",
)
@click.option(
    "--town-scenes",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Synthetic default: scenes to drive.",
)
@click.option(
    "--town-duration",
    "town_duration_s",
    type=FiniteFloatRange(min=2.0),
    default=20.0,
    show_default=True,
    help="Synthetic default: seconds per scene.",
)
@click.option(
    "--town-drift",
    "town_drift_m",
    type=FiniteFloatRange(0.0, 2.0),
    default=0.0,
    show_default=True,
    help="Synthetic default: largest sideways push of the ego, m (recovery data; 0 = none).",
)
@click.option(
    "--town-grid",
    type=click.IntRange(min=2),
    nargs=2,
    default=(3, 3),
    show_default=True,
    help="Synthetic default: junctions along x and y (4-way ones get traffic lights, "
    "3-way ones stop signs); traffic scales with the road count.",
)
@click.option(
    "--town-three-way",
    type=click.Choice(["stop-sign", "traffic-light"]),
    default="stop-sign",
    show_default=True,
    help="Synthetic default: what controls 3-way junctions (traffic-light: most routes "
    "then meet a light).",
)
@click.option(
    "--seed",
    "town_seed",
    type=int,
    default=0,
    show_default=True,
    help="Synthetic default: town seed.",
)
@click.option(
    "--engine",
    type=click.Choice(sorted(ENGINES)),
    default="local",
    show_default=True,
    help="Run scene tasks in local worker processes or as Ray tasks (nova-data[ray]).",
)
@click.option(
    "--address",
    default=None,
    help="Ray cluster to join (auto, HOST:PORT, ray://HOST:10001) [default: a private "
    "local Ray instance with --workers CPUs].",
)
@click.option(
    "--task-memory-mb",
    type=FiniteFloatRange(min=1),
    default=1536.0,
    show_default=True,
    help="Ray: memory reserved per scene task.",
)
@click.option(
    "--max-retries",
    type=click.IntRange(min=0),
    default=3,
    show_default=True,
    help="Ray: reruns of a scene task whose worker died.",
)
def build_shards_cmd(
    scenes,
    config_file,
    town_grid,
    town_three_way,
    engine,
    address,
    task_memory_mb,
    max_retries,
    **options,
) -> None:
    """Convert driving logs into validated Parquet shards plus a manifest (resumable)."""
    # The options that are BuildConfig fields of the same name go over as they are.
    options["source"] = options["source"] or ("nuscenes" if options["root"] else "town")
    if scenes and Path(scenes).is_file():
        scene_list = tuple(ln.strip() for ln in Path(scenes).read_text().splitlines() if ln.strip())
    else:
        scene_list = tuple(s for s in (scenes or "").split(",") if s) or None
    try:
        cfg = BuildConfig(
            **options,
            scenes=scene_list,
            record=record_config_from_toml(config_file) if config_file else RecordConfig(),
            town_grid=tuple(town_grid),
            town_three_way=town_three_way.replace("-", "_"),
            engine=EngineConfig(
                kind=engine, address=address, memory_mb=task_memory_mb, max_retries=max_retries
            ),
        )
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
