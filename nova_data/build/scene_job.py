"""One scene job: a scene's records streamed into its part, its done marker written.

Each process that converts scenes builds a :class:`SceneContext` once (:func:`setup`: the
opened source, the scene names, the split file, the contract) and runs
:func:`scene_job` for each scene it is given. A job writes its part
``<out>/.state/parts/<scene>.part``, published whole, then its done marker
``<out>/.state/<scene>.json`` carrying the config hash; a rerun reuses a scene whose
marker matches and whose part still holds the certified bytes. One scene's failure, of
any kind, is recorded in its marker and never stops the others.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from nova_data.build.config import BuildConfig
from nova_data.build.results import SceneResult, SceneStats
from nova_data.build.splits import read_split_file, split_of_scene
from nova_data.contract import Contract, load_contract
from nova_data.engine import peak_rss_mb
from nova_data.errors import NovaDataError, SourceError
from nova_data.log_objects import Scene
from nova_data.records import iter_scene_records
from nova_data.sinks.parquet import write_parquet_shard
from nova_data.sources.protocol import Source, SourceRequest
from nova_data.storage.confine import confined
from nova_data.storage.done_markers import read_marker, write_marker
from nova_data.storage.store import Store, sha256_of

__all__ = ["SceneContext", "scene_job", "setup", "shard_metadata"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SceneContext:
    """What every scene job of a process shares."""

    cfg: BuildConfig
    store: Store
    source: Source
    names: list[str]
    assigned: dict[str, str]
    contract: Contract
    root: Path | None = None  # the source root its files are named relative to


def setup(cfg: BuildConfig, request: SourceRequest, source: Source | None = None) -> SceneContext:
    """A process's context for scene jobs: ``source`` (one given to build_shards) or the
    registered source opened from ``request``."""
    if source is None:
        source = cfg.spec.open(request)
    return SceneContext(
        cfg=cfg,
        store=Store(cfg.out),
        source=source,
        names=source.scene_names(cfg.scenes),
        assigned=read_split_file(cfg.split_file),
        contract=load_contract(cfg.record.contract_version),
        root=request.root,
    )


def shard_metadata(cfg: BuildConfig) -> dict[str, str]:
    """The key-value metadata every part and shard of a build carries."""
    return {
        "nova_data.map_layers": json.dumps(list(cfg.record.map.layers)),
        "nova_data.v_max_mps": str(cfg.record.motion.v_max_mps),
        "nova_data.config_hash": cfg.config_hash,
    }


class _SceneSummary:
    """What the manifest keeps of a scene's records, gathered while they stream past."""

    def __init__(self) -> None:
        self.episode: dict[str, Any] = {}
        self.stats = SceneStats()

    def watch(self, records: Iterator[dict]) -> Iterator[dict]:
        for record in records:
            if not self.episode:
                self.episode = {
                    "episode_id": record["episode_id"],
                    "route_length_m": float(record["route_length_m"]),
                }
            self.stats = self.stats.add(float(record["speed_mps"]), float(record["steer_rad"]))
            self.episode["records"] = self.stats.n
            yield record


def _reusable(ctx: SceneContext, name: str, marker: str) -> SceneResult | None:
    """The result an earlier run's marker certifies, if it is this config's, converted
    the scene (failed ones are retried: the input may have been fixed) and its part
    still holds the bytes the marker names (a part that went missing is rebuilt)."""
    done = read_marker(ctx.store, marker, "converting the scene again")
    if done is None:
        return None
    try:
        result = SceneResult.from_json(done)
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("%s: not a scene result (%s); converting the scene again", marker, exc)
        return None
    if result.config_hash != ctx.cfg.config_hash or not result.ok:
        return None
    path = confined(result.part.path, ctx.store.local, what=f"part path in {marker}")
    store = ctx.store
    if store.size(path) == result.part.bytes and store.sha256(path) == result.part.sha256:
        return replace(result, resumed=True)
    log.warning("%s: part differs from its marker; converting the scene again", path)
    return None


# sha256 of the source files this process has hashed, by their stamp: a file many scenes
# share (a WOD-E2E shard holds frames of many sequences) is read once per process.
_HASHED: dict[tuple, str] = {}
_HASHED_MAX = 4096


def _source_sha256(path: Path) -> tuple[int, str]:
    """(size, sha256) of a source file, reusing this process's hash while the file keeps
    its stamp (device, inode, size, mtime_ns, ctime_ns: any write changes ctime)."""
    st = path.stat()
    key = (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    if key not in _HASHED:
        if len(_HASHED) >= _HASHED_MAX:
            _HASHED.clear()
        _HASHED[key] = sha256_of(path)
    return st.st_size, _HASHED[key]


def source_file_entries(ctx: SceneContext, name: str) -> list[dict[str, Any]]:
    """Size and sha256 of each file scene ``name``'s records are made from (the source's
    ``source_files``; none for a source that does not list them), named relative to the
    source root."""
    listed = getattr(ctx.source, "source_files", None)
    out = []
    for path in listed(name) if listed is not None else []:
        path = Path(path)
        try:
            rel = path.relative_to(ctx.root).as_posix() if ctx.root is not None else str(path)
        except ValueError:
            rel = str(path)
        try:
            size, digest = _source_sha256(path)
            out.append({"path": rel, "bytes": size, "sha256": digest})
        except OSError as exc:
            raise SourceError(
                f"{path}: cannot be read to record its sha256 ({exc.strerror})"
            ) from None
    return out


def _with_source_files(ctx: SceneContext, result: SceneResult, marker: str) -> SceneResult:
    """A reused scene's result with its source files as this build records them: hashed
    now when the marker has none, left out when the build records none."""
    episode = dict(result.episode)
    if not ctx.cfg.source_hashes:
        episode.pop("source_files", None)
    elif "source_files" not in episode:
        episode["source_files"] = source_file_entries(ctx, result.scene)
        result = replace(result, episode=episode)
        write_marker(ctx.store, marker, result.to_json())
        return result
    return replace(result, episode=episode)


def scene_job(ctx: SceneContext, index: int) -> SceneResult:
    """Convert scene ``index`` of ``ctx.names`` (or reuse it); record the result in its
    done marker."""
    cfg, name = ctx.cfg, ctx.names[index]
    marker = f".state/{name}.json"
    reused = _reusable(ctx, name, marker)
    if reused is not None:
        return _with_source_files(ctx, reused, marker)
    result = SceneResult(scene=name, config_hash=cfg.config_hash)
    scene, summary = None, _SceneSummary()
    try:
        log_rec = ctx.source.log_of(name)
        split, split_from = split_of_scene(
            name,
            log_rec,
            ctx.source,
            ctx.assigned,
            split_by=cfg.split_by,
            val_fraction=cfg.val_fraction,
        )
        scene = ctx.source.load(name, sweeps=cfg.sweeps)
        if not scene.frames:
            raise SourceError(f"scene {name}: no key frames")
        # Records stream into the part one row group at a time: a worker holds one frame's
        # sensor data and one row group, however long the scene (Waymo: 200 frames).
        part = write_parquet_shard(
            summary.watch(iter_scene_records(scene, cfg.record, split=split)),
            f".state/parts/{name}.part",
            ctx.store,
            ctx.contract,
            cfg.record.dims,
            shard_metadata(cfg),
            cfg.row_group_size,
        )
        episode = {**summary.episode, "split": split, "split_from": split_from}
        if cfg.source_hashes:
            episode["source_files"] = source_file_entries(ctx, name)
        result = replace(result, split=split, log_id=scene.log_id, part=part, episode=episode)
    except Exception as exc:  # one scene's failure, of any kind, never stops the others
        result = replace(result, **_failure(name, exc, scene, summary.stats.n))
    # The peak RSS of this worker process so far: what a task needs.
    result = replace(result, stats=summary.stats, peak_rss_mb=peak_rss_mb())
    write_marker(ctx.store, marker, result.to_json())
    return result


def _failure(name: str, exc: Exception, scene: Scene | None, frames_done: int) -> dict[str, str]:
    """What the marker and the manifest record of a failed scene.

    nova-data's own errors name their file or token; any other exception (a bug, or
    input no check foresaw) is logged with its traceback and located by the frame being
    converted: its source token and files.
    """
    kind = type(exc).__name__
    if scene is None:
        at = "loading the scene"
    elif frames_done < len(scene.frames):
        frame = scene.frames[frames_done]
        lidar_path = frame.lidar.source_path if frame.lidar is not None else None
        files = [str(p) for p in (frame.camera.image_path, lidar_path) if p]
        at = f"frame {frame.index} (token {frame.token}; {', '.join(files) or 'in memory'})"
    else:
        at = "writing the scene's part"
    if isinstance(exc, NovaDataError):
        log.error("scene %s failed: %s", name, exc)
        reason = f"{kind}: {exc}"
    else:
        log.error("scene %s failed at %s: %s: %s", name, at, kind, exc, exc_info=exc)
        reason = f"{kind}: {exc} (at {at})"
    return {"error": reason, "error_type": kind, "error_at": at}
