"""build-shards: scenes -> validated records -> Parquet shards + manifest, resumable.

One task per scene (:mod:`nova_data.build.scene_job`; the local engine spreads them over
worker processes, the Ray engine over a cluster), then the driver packs the scenes' parts
into byte-sized shards by a deterministic plan (:mod:`nova_data.build.packing`) and
writes the manifest last, with no wall-clock content: the same inputs and config give the
same bytes whatever the engine or worker count. ``out`` is a local folder or a filesystem
URI (:mod:`nova_data.storage.store`). Splits are by log (never by frame).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from nova_data.build.config import BuildConfig
from nova_data.build.manifest_content import build_manifest
from nova_data.build.packing import pack, parts_digest
from nova_data.build.results import BuildResult, SceneResult
from nova_data.build.scene_job import scene_job, setup, shard_metadata
from nova_data.contract import load_contract
from nova_data.contract.manifest import Manifest
from nova_data.engine import Jobs, prepare_workers, run_scenes
from nova_data.errors import ConfigError, ShardError
from nova_data.sinks.base import PackSettings
from nova_data.sinks.registry import sinks_for
from nova_data.sources.protocol import Source, SourceRequest
from nova_data.storage.build_lock import build_lock
from nova_data.storage.confine import confined
from nova_data.storage.store import Store

__all__ = ["MANIFEST", "build_shards"]

log = logging.getLogger(__name__)
MANIFEST = "manifest.json"
Progress = Callable[[int, int, int], None]


def build_shards(
    cfg: BuildConfig, progress: Progress | None = None, *, source: Source | None = None
) -> BuildResult:
    """Build (or finish building) the dataset at ``cfg.out``; returns the summary.

    ``source``: a Source object to read instead of opening ``cfg.source``'s registered one
    (with several workers it is pickled to each; ``cfg`` still names it in the manifest).
    ``progress(scenes_done, records_done, scenes_total)`` is called once with 0 done when
    the scene tasks start (after the source is prepared: the town synthesised), then as
    each scene finishes.
    """
    cfg = _absolute_paths(cfg)
    store = Store(cfg.out)
    if store.local is not None:
        if store.local.exists() and not store.local.is_dir():
            raise ConfigError(f"{store.local}: --out is a file, not a folder")
        try:
            store.local.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"{store.local}: cannot create the output ({exc.strerror})") from None
    try:
        with build_lock(store.local):
            return _build(cfg, store, progress, source)
    except OSError as exc:  # a full disk, a read-only folder: nothing half is published
        where = exc.filename or store.path("")
        raise ShardError(f"{where}: cannot write the dataset ({exc.strerror or exc})") from exc


def _prepared_request(cfg: BuildConfig, store: Store, given: Source | None) -> SourceRequest:
    """The request every process opens the source with: the root the source's
    ``prepare`` made (the town synthesised), if it has one."""
    request = cfg.request(output=store.local)
    if given is None and cfg.spec.prepare is not None:
        request = replace(request, root=cfg.spec.prepare(request))
    return request


def _run_scene_jobs(
    cfg: BuildConfig, store: Store, progress: Progress | None, given: Source | None
) -> tuple[list[SceneResult], Source, Path | None]:
    """Every scene job's result in scene order, the driver's source and the root read."""
    # The workers' process server starts now, importing while this process opens the
    # source (or synthesises the town) and lists its scenes.
    prepare_workers(cfg.engine, cfg.workers, cfg.spec.worker_modules)
    request = _prepared_request(cfg, store, given)
    driver = setup(cfg, request, given)
    handoff = getattr(driver.source, "handoff", None)
    request = replace(request, handoff=handoff() if handoff is not None else None)
    names = driver.names
    if progress is not None:
        progress(0, 0, len(names))  # the source is ready (the town synthesised): tasks start
    by_index: dict[int, SceneResult] = {}
    records = 0
    jobs = Jobs(setup, (cfg, request, given), scene_job, len(names))
    for i, res in run_scenes(jobs, cfg.workers, cfg.engine):
        by_index[i] = res
        records += res.stats.n
        if progress is not None:
            progress(len(by_index), records, len(names))
    return [by_index[i] for i in range(len(names))], driver.source, request.root


def _build(
    cfg: BuildConfig, store: Store, progress: Progress | None, given: Source | None
) -> BuildResult:
    results, source, root = _run_scene_jobs(cfg, store, progress, given)
    ok = [r for r in results if r.ok]
    digest = parts_digest(
        ok, {"config_hash": cfg.config_hash, "format": cfg.format, "max_shard_mb": cfg.max_shard_mb}
    )
    shards = _reuse(store, digest)
    if shards is None:
        settings = PackSettings(
            load_contract(cfg.record.contract_version),
            cfg.record.dims,
            shard_metadata(cfg),
            cfg.row_group_size,
        )
        shards = pack(
            store, ok, settings, sinks_for(cfg.format), max_shard_bytes=int(cfg.max_shard_mb * 1e6)
        )
    manifest = build_manifest(cfg, store, source, root, results, shards, digest)
    text = json.dumps(manifest.to_json(), indent=1, sort_keys=True)
    if not store.exists(MANIFEST) or store.read_bytes(MANIFEST) != text.encode():
        store.write_text(MANIFEST, text)
    # Every task of this build has ended, and the build lock keeps other builds out of a
    # local folder: a .partial left now is from a killed writer.
    for folder in (".state", ".state/parts", *store.dirs()):
        store.remove_partials(folder)
    errors = [dict(e) for e in manifest.errors]
    rate = len(errors) / max(len(results), 1)
    failed = bool(errors) and (cfg.on_error == "fail" or rate > cfg.max_error_rate)
    fresh = [r.peak_rss_mb for r in results if not r.resumed]
    return BuildResult(
        store.path(MANIFEST),
        sum(r.stats.n for r in ok),
        len({Path(s["path"]).with_suffix("") for s in shards}),
        sum(s["bytes"] for s in shards),
        errors,
        sum(1 for r in results if r.resumed),
        failed,
        max(fresh, default=0.0),
    )


def _absolute_paths(cfg: BuildConfig) -> BuildConfig:
    """Local paths made absolute: Ray workers do not run in the driver's directory."""
    out = cfg.out if "://" in str(cfg.out) else Path(cfg.out).absolute()
    return replace(
        cfg,
        out=out,
        root=None if cfg.root is None else Path(cfg.root).absolute(),
        split_file=None if cfg.split_file is None else Path(cfg.split_file).absolute(),
        index_cache=None if cfg.index_cache is None else Path(cfg.index_cache).absolute(),
    )


def _reuse(store: Store, digest: str) -> list[dict] | None:
    """The shards of an existing manifest built from the same parts, if all are intact."""
    if not store.exists(MANIFEST):
        return None
    try:
        manifest = Manifest.from_json(json.loads(store.read_text(MANIFEST)), MANIFEST)
    except (ValueError, ShardError) as exc:  # JSONDecodeError, UnicodeDecodeError
        log.warning("%s: %s; packing the shards again", store.path(MANIFEST), exc)
        return None
    if manifest.parts_digest != digest:
        return None
    for s in manifest.shards:
        path = confined(s.path, store.local, what=f"shard path in {MANIFEST}")
        # Reused only when every shard still holds the bytes the manifest certified.
        if store.size(path) != s.bytes or store.sha256(path) != s.sha256:
            log.warning("%s: differs from the manifest; packing the shards again", path)
            return None
    return [s.to_json() for s in manifest.shards]
