"""build-shards: scenes -> validated records -> Parquet shards + manifest, resumable.

One task per scene (the local engine spreads them over worker processes, the
Ray engine over a cluster). A task writes its part ``<out>/.state/parts/<scene>.part``,
published whole, then a done marker ``<out>/.state/<scene>.json`` carrying the config
hash; a rerun skips scenes whose marker matches, so a killed build (driver or worker)
redoes only unfinished scenes. The driver then packs the parts into byte-sized shards by a
deterministic plan (:mod:`nova_data.sinks.packer`) and writes the manifest last, with no
wall-clock content: the same inputs and config give the same bytes whatever the engine
or worker count. ``out`` is a local folder or a filesystem URI (:mod:`nova_data.store`).
Splits are by log (never by frame).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

from nova_data import __version__
from nova_data.build_lock import build_lock
from nova_data.cache_dir import cache_root
from nova_data.config_check import check_declared
from nova_data.confine import confined
from nova_data.contract import load_contract
from nova_data.done_markers import read_marker, write_marker
from nova_data.engine import EngineConfig, peak_rss_mb, prepare_workers, run_scenes
from nova_data.errors import ConfigError, NovaDataError, ShardError, SourceError
from nova_data.manifest import MANIFEST_FORMAT, Manifest
from nova_data.record_toml import record_config_from_toml
from nova_data.records import RecordConfig, iter_scene_records
from nova_data.settings import CliForm, section, setting
from nova_data.sinks.packer import pack, parts_digest
from nova_data.sinks.parquet import write_parquet_shard
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.sources.nuscenes.splits import OFFICIAL_ROLE, official_split
from nova_data.sources.nuscenes.table_index import FINGERPRINTS
from nova_data.sources.plausibility import MAX_SPEED_MPS
from nova_data.sources.protocol import Source, selection
from nova_data.store import Store

__all__ = ["BuildConfig", "BuildResult", "build_shards"]

log = logging.getLogger(__name__)
MANIFEST = "manifest.json"
SPLITS = ("train", "val", "test")
SPLIT_BY = ("official", "log-hash")
WAYMO_SPLITS = {"training": "train", "validation": "val", "testing": "test"}  # Waymo's own folders
# The choices of BuildConfig, declared once: build-shards' options offer these.
SOURCES = ("nuscenes", "waymo", "waymo-e2e", "town")
OUTPUT_FORMATS = ("parquet", "mcap", "both")
ON_ERROR = ("skip", "fail")


def scene_list(text: str) -> tuple[str, ...] | None:
    """Scene names from ``--scenes``: a file with one name per line, else names separated
    by commas or spaces (None: none given, every scene)."""
    return tuple(selection(text)) or None


def _cpu_count() -> int:
    return os.cpu_count() or 1


_TOWN = "Synthetic default: "  # the help of the town's settings begins so


@dataclass(frozen=True)
class BuildConfig:
    """What build-shards does; each field is also its option (:mod:`nova_data.settings`).
    ``source`` None: nuscenes with a ``root``, else the synthetic town."""

    # A local folder or a filesystem URI (s3://..., gs://..., memory://...).
    out: Path | str = setting(
        help="Dataset folder to build, or a filesystem URI (s3://, gs://, hdfs://, fsspec URIs).",
        cli=CliForm(required=True),
    )
    source: str | None = setting(
        None,
        "Input kind: nuscenes, waymo (perception v2 / v1), waymo-e2e (end-to-end driving "
        "TFRecords) or town [default: nuscenes with --root, else the synthetic town].",
        choices=SOURCES,
    )
    root: Path | None = setting(
        None,
        "Dataset root: nuScenes dataroot (version folder, maps/, can_bus/) or Waymo v2 root.",
        cli=CliForm(path="dir"),
    )
    # None: v1.0-mini, or for the town the folder of its export (v1.0-mini up to 10
    # scenes, v1.0-trainval above: town.export.nuscenes_export.town_version).
    version: str | None = setting(
        None,
        "nuScenes version folder [default: v1.0-mini; the synthetic town: v1.0-mini up to "
        "10 scenes, v1.0-trainval above].",
    )
    scenes: tuple[str, ...] | None = setting(
        None,
        "Scene names (separated by commas or spaces) or a file with one per line.",
        cli=CliForm(parse=scene_list),
    )
    workers: int = setting(
        1,
        "Scenes converted in parallel (the output does not depend on it).",
        low=1,
        cli=CliForm(default=_cpu_count, default_text="CPU count"),
    )
    on_error: str = setting(
        "skip",
        "A scene that fails is recorded in the manifest and skipped; the run fails with "
        "fail, or with skip above --max-error-rate.",
        choices=ON_ERROR,
    )
    max_error_rate: float = setting(
        0.1,
        "With --on-error skip: fail the run when more scenes than this share fail.",
        low=0.0,
        high=1.0,
    )
    val_fraction: float = setting(
        0.2, "Share of logs put in val by the log hash.", low=0.0, high=1.0
    )
    split_file: Path | None = setting(
        None,
        'JSON {"train": [...], "val": [...], "test": [...]} of log or scene names.',
        cli=CliForm(path="file"),
    )
    # How a scene's split is chosen when no split file names it.
    split_by: str = setting(
        "official",
        "Splits of scenes no --split-file names: nuScenes' official scene lists for the "
        "version (mini_train / mini_val, train / val / test) and Waymo's split folders, the "
        "log hash for scenes none names; or the log hash for every scene.",
        choices=SPLIT_BY,
    )
    # None: the front one (nuScenes / town CAM_FRONT, Waymo FRONT).
    camera: str | None = setting(
        None,
        "Camera the records use [default: the front one, CAM_FRONT / Waymo FRONT]: a "
        "nuScenes channel (CAM_BACK, ...) or a Waymo camera (FRONT_LEFT, SIDE_LEFT, ...).",
    )
    row_group_size: int = setting(16, "Records per Parquet row group.", low=1, cli=None)
    max_shard_mb: float = setting(
        512.0,
        "Shard size: a new shard starts once the current one holds this many MB.",
        low=0.001,
    )
    format: str = setting(
        "parquet",
        "Shard files: Parquet, the MCAP mirror (opens in Foxglove), or both.",
        choices=OUTPUT_FORMATS,
    )
    sweeps: int = setting(
        0, "Preceding LiDAR sweeps accumulated (motion-compensated) into each key frame.", low=0
    )
    allow_empty_map: bool = setting(
        False, "Waymo: build segments that have no TFRecord map (records say map_available=false)."
    )
    record: RecordConfig = setting(
        default_factory=RecordConfig,
        help="TOML with [record], [depth], [map], [goal], [motion] settings.",
        cli=CliForm(flag="--config", path="file", parse=record_config_from_toml),
    )
    town_scenes: int = setting(2, _TOWN + "scenes to drive.", low=1)
    town_seed: int = setting(0, _TOWN + "town seed.", cli=CliForm(flag="--seed"))
    town_duration_s: float = setting(
        20.0, _TOWN + "seconds per scene.", low=2.0, cli=CliForm(flag="--town-duration")
    )
    # Recovery pushes of the synthetic ego (town.world.drift), m.
    town_drift_m: float = setting(
        0.0,
        _TOWN + "largest sideways push of the ego, m (recovery data; 0 = none).",
        low=0.0,
        high=2.0,
        cli=CliForm(flag="--town-drift"),
    )
    # Traffic keeps the default 3 x 3 town's density per road.
    town_grid: tuple[int, int] = setting(
        (3, 3),
        _TOWN + "junctions along x and y (4-way ones get traffic lights, 3-way ones stop "
        "signs); traffic scales with the road count.",
        low=2,
    )
    # TownConfig's three_way.
    town_three_way: str = setting(
        "stop_sign",
        _TOWN + "what controls 3-way junctions (traffic-light: most routes then meet a light).",
        choices=("stop_sign", "traffic_light"),
        cli=CliForm(hyphens=True),
    )
    engine: EngineConfig = section(EngineConfig)
    # nuScenes table index: its cache folder (None: nova_data.cache_dir.cache_root()) and
    # how tables are recognised there.
    index_cache: Path | None = setting(
        None,
        "nuScenes: folder of the cached table index and parsed maps, shared by every "
        "build of a dataroot (waymo-e2e: of the shard index) "
        "[default: $XDG_CACHE_HOME/nova-data, else ~/.cache/nova-data].",
        cli=CliForm(path="folder"),
    )
    index_fingerprint: str = setting(
        "quick",
        "nuScenes: how the cache recognises unchanged tables: size, mtime and a hash of "
        "each table's first and last MiB (quick), or a hash of every byte (full).",
        choices=FINGERPRINTS,
    )
    # nova_data.sources.plausibility.
    max_speed_mps: float = setting(
        MAX_SPEED_MPS,
        "Fastest ego step between two poses a source accepts; a faster one is a pose "
        "glitch and fails its scene, naming the poses.",
        low=0.1,
        high=1000.0,
    )

    def __post_init__(self) -> None:
        if self.source is None:
            object.__setattr__(self, "source", "nuscenes" if self.root is not None else "town")
        check_declared(self)  # the fields' choices and bounds (SOURCES, OUTPUT_FORMATS, ...)
        if self.source != "town" and self.root is None:
            raise ConfigError(f"source {self.source} needs --root (the dataset root)")
        if self.camera is None:
            camera = "FRONT" if self.source in ("waymo", "waymo-e2e") else "CAM_FRONT"
            object.__setattr__(self, "camera", camera)
        if self.version is None:
            from nova_data.town.export.nuscenes_export import town_version

            version = town_version(self.town_scenes) if self.source == "town" else "v1.0-mini"
            object.__setattr__(self, "version", version)

    def content(self) -> dict[str, Any]:
        """The parts of the config that shape the output (paths and workers excluded)."""
        keep = {
            k: v
            for k, v in asdict(self).items()
            if k not in ("out", "root", "workers", "split_file", "engine")
            and k not in ("index_cache", "index_fingerprint")
        }
        keep["scenes"] = list(self.scenes) if self.scenes else None
        keep["split_file_sha256"] = _file_sha(self.split_file)
        keep["code_version"] = __version__  # a new release rebuilds rather than mixing outputs
        return json.loads(json.dumps(keep, default=str))

    @property
    def config_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.content(), sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class BuildResult:
    manifest_path: str  # in the output filesystem
    records: int
    shards: int
    bytes: int
    errors: list[dict[str, str]]
    skipped_done: int
    failed: bool
    peak_worker_rss_mb: float = 0.0  # the largest peak RSS of a process that built scenes


def _file_sha(path: Path | None) -> str | None:
    return None if path is None else hashlib.sha256(Path(path).read_bytes()).hexdigest()


def split_of_scene(
    cfg: BuildConfig, name: str, log_rec: dict, assigned: dict[str, str]
) -> tuple[str, str]:
    """(split, what chose it) of scene ``name``: a split file naming the scene or its log
    ("split-file"), Waymo's split folder ("waymo:<folder>"), the official nuScenes list
    for the version ("official:<list>"), else the log hash ("log-hash")."""
    if name in assigned:
        return assigned[name], "split-file"
    if log_rec["logfile"] in assigned:
        return assigned[log_rec["logfile"]], "split-file"
    if cfg.split_by == "official":
        folder = log_rec.get("split", "")
        if folder in WAYMO_SPLITS:
            return WAYMO_SPLITS[folder], f"waymo:{folder}"
        if cfg.source in ("nuscenes", "town"):
            listed = official_split(name, cfg.version)
            if listed is not None:
                return OFFICIAL_ROLE[listed], f"official:{listed}"
    return split_of_log(log_rec["logfile"], cfg.val_fraction, {}), "log-hash"


def split_of_log(log_id: str, val_fraction: float, assigned: dict[str, str]) -> str:
    """A user-assigned split, else val for a deterministic ``val_fraction`` of logs."""
    if log_id in assigned:
        return assigned[log_id]
    h = int(hashlib.sha256(log_id.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return "val" if h < val_fraction else "train"


def _read_split_file(path: Path | None) -> dict[str, str]:
    """JSON {"train": [log or scene names], "val": [...], "test": [...]}."""
    if path is None:
        return {}
    data = json.loads(Path(path).read_text())
    unknown = set(data) - set(SPLITS)
    if unknown:
        raise ConfigError(f"{path}: unknown split(s) {sorted(unknown)}; use {SPLITS}")
    return {name: split for split, names in data.items() for name in names}


def _dataroot(cfg: BuildConfig, store: Store) -> Path:
    if cfg.source != "town":
        return Path(cfg.root)
    from nova_data.town.config import DRIVE_REVISION, build_town_config
    from nova_data.town.export.nuscenes_export import export_nuscenes

    # Everything that shapes the town is in its folder's name (the drive revision too), so
    # a rebuild with other town options, or by a version whose drivers behave otherwise,
    # synthesises anew instead of reusing stale drives.
    name = f"town-r{DRIVE_REVISION}-seed{cfg.town_seed}-{cfg.town_scenes}x{cfg.town_duration_s:g}s"
    if cfg.town_drift_m:
        name += f"-drift{cfg.town_drift_m:g}m"
    if tuple(cfg.town_grid) != (3, 3):
        name += f"-grid{cfg.town_grid[0]}x{cfg.town_grid[1]}"
    if cfg.town_three_way != "stop_sign":
        name += "-lights3way"
    # A build that accumulates no sweeps reads only the key frames' LiDAR files.
    sweep_files = cfg.sweeps > 0
    if not sweep_files:
        name += "-keyframes"
    # A build that reads a camera other than CAM_FRONT needs the town's six.
    cameras = "front" if cfg.camera == "CAM_FRONT" else "all"
    if cameras == "all":
        name += "-cams6"
    # The town is read by every worker from a local path: beside a remote output it
    # lives in the user's cache (on a cluster, use --root on shared storage instead).
    root = store.local / "_source" / name if store.local is not None else cache_root() / name
    if not (root / cfg.version).is_dir():
        town = build_town_config(
            cfg.town_grid,
            cfg.town_duration_s,
            cfg.town_drift_m,
            cfg.town_three_way,
            sweep_files=sweep_files,
            cameras=cameras,
        )
        log.info("synthesising %d town scenes into %s", cfg.town_scenes, root)
        export_nuscenes(
            root, town, cfg.town_seed, cfg.town_scenes, version=cfg.version, workers=cfg.workers
        )
    return root


def _setup(
    cfg: BuildConfig, root: Path, index_verified: dict[str, list[int]] | None = None
) -> dict[str, Any]:
    """A process's context for scene jobs: the source, the scene names, the split file,
    the contract. ``index_verified``: the driver's nuScenes index stamps (a worker then
    checks the index's files are those the driver hashed, instead of hashing them)."""
    source: Source
    if cfg.source == "waymo-e2e":
        from nova_data.sources.waymo_e2e.source import WaymoE2ESource

        source = WaymoE2ESource(
            root, camera=cfg.camera, index_cache=cfg.index_cache, max_speed_mps=cfg.max_speed_mps
        )
    elif cfg.source == "waymo":
        from nova_data.sources.waymo.source import WaymoSource

        source = WaymoSource(
            root,
            allow_empty_map=cfg.allow_empty_map,
            camera=cfg.camera,
            max_speed_mps=cfg.max_speed_mps,
        )
    else:
        label = "synthetic" if cfg.source == "town" else "nuscenes"
        source = NuScenesSource(
            root,
            cfg.version,
            dataset=label,
            camera=cfg.camera,
            index_cache=cfg.index_cache,
            index_fingerprint=cfg.index_fingerprint,
            max_speed_mps=cfg.max_speed_mps,
            index_verified=index_verified,
        )
        if cfg.source == "town":  # and the light ahead of each frame, which only it knows
            from nova_data.town.source import TownSource, town_lights

            lights = partial(
                town_lights,
                cfg.town_grid,
                cfg.town_duration_s,
                cfg.town_drift_m,
                cfg.town_three_way,
                cfg.town_seed,
            )
            source = TownSource(source, lights)
    return {
        "cfg": cfg,
        "store": Store(cfg.out),
        "source": source,
        "names": source.scene_names(cfg.scenes),
        "assigned": _read_split_file(cfg.split_file),
        "contract": load_contract(),
    }


class _SceneSummary:
    """What the manifest keeps of a scene's records, gathered while they stream past."""

    def __init__(self) -> None:
        self.episode: dict[str, Any] = {}
        self.stats = {"n": 0, "speed_sum": 0.0, "speed_sq": 0.0, "steer_sum": 0.0, "steer_sq": 0.0}

    def watch(self, records: Iterator[dict]) -> Iterator[dict]:
        for record in records:
            if not self.episode:
                self.episode = {
                    "episode_id": record["episode_id"],
                    "route_length_m": float(record["route_length_m"]),
                }
            speed, steer = float(record["speed_mps"]), float(record["steer_rad"])
            s = self.stats
            s["n"] += 1
            s["speed_sum"] += speed
            s["speed_sq"] += speed**2
            s["steer_sum"] += steer
            s["steer_sq"] += steer**2
            self.episode["records"] = s["n"]
            yield record


def _shard_metadata(cfg: BuildConfig) -> dict[str, str]:
    """The key-value metadata every part and shard of a build carries."""
    return {
        "nova_data.map_layers": json.dumps(list(cfg.record.map.layers)),
        "nova_data.v_max_mps": str(cfg.record.motion.v_max_mps),
        "nova_data.config_hash": cfg.config_hash,
    }


def _scene_job(ctx: dict[str, Any], index: int) -> dict[str, Any]:
    cfg: BuildConfig = ctx["cfg"]
    name = ctx["names"][index]
    store: Store = ctx["store"]
    marker = f".state/{name}.json"
    done = read_marker(store, marker, "converting the scene again")
    if done is not None:
        # Reuse finished scenes only: failed ones are retried (the input may have been
        # fixed), and a part that went missing is rebuilt.
        part = done.get("part")
        if done.get("config_hash") == cfg.config_hash and not done.get("error") and part:
            # A part is reused only when its bytes are the ones the marker certified.
            path = confined(part.get("path"), store.local, what=f"part path in {marker}")
            if store.size(path) == part.get("bytes") and store.sha256(path) == part.get("sha256"):
                done["resumed"] = True
                return done
            log.warning("%s: part differs from its marker; converting the scene again", path)
    source: Source = ctx["source"]
    result: dict[str, Any] = {
        "scene": name,
        "config_hash": cfg.config_hash,
        "error": None,
    }
    scene, summary = None, _SceneSummary()
    try:
        log_rec = source.log_of(name)
        split, split_from = split_of_scene(cfg, name, log_rec, ctx["assigned"])
        scene = source.load(name, sweeps=cfg.sweeps)
        if not scene.frames:
            raise SourceError(f"scene {name}: no key frames")
        meta = _shard_metadata(cfg)
        # Records stream into the part one row group at a time: a worker holds one frame's
        # sensor data and one row group, however long the scene (Waymo: 200 frames).
        part = write_parquet_shard(
            summary.watch(iter_scene_records(scene, cfg.record, split=split)),
            f".state/parts/{name}.part",
            store,
            ctx["contract"],
            cfg.record.dims,
            meta,
            cfg.row_group_size,
        )
        result.update(
            {
                "split": split,
                "log_id": scene.log_id,
                "part": asdict(part),
                "episode": {**summary.episode, "split": split, "split_from": split_from},
                "stats": summary.stats,
            }
        )
    except Exception as exc:  # one scene's failure, of any kind, never stops the others
        result.update(_failure(name, exc, scene, summary.stats["n"]))
    result["peak_rss_mb"] = peak_rss_mb()  # of this worker process so far: what a task needs
    write_marker(store, marker, result)
    return result


def _failure(name: str, exc: Exception, scene, frames_done: int) -> dict[str, str]:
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


def build_shards(
    cfg: BuildConfig, progress: Callable[[int, int, int], None] | None = None
) -> BuildResult:
    """Build (or finish building) the dataset at ``cfg.out``; returns the summary.

    ``progress(scenes_done, records_done, scenes_total)`` is called once with 0 done when
    the scene tasks start (after the synthetic town, if any, is written), then as each
    scene finishes.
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
            return _build(cfg, store, progress)
    except OSError as exc:  # a full disk, a read-only folder: nothing half is published
        where = exc.filename or store.path("")
        raise ShardError(f"{where}: cannot write the dataset ({exc.strerror or exc})") from exc


# What a scene job of each source imports (beyond this module), for the workers' server.
_WORKER_MODULES = {
    "nuscenes": (),
    "waymo": ("nova_data.sources.waymo.source",),
    "waymo-e2e": ("nova_data.sources.waymo_e2e.source",),
    "town": ("nova_data.town.source", "nova_data.town.export.nuscenes_export"),
}


def _build(
    cfg: BuildConfig, store: Store, progress: Callable[[int, int, int], None] | None
) -> BuildResult:
    # The workers' process server starts now, importing while this process opens the
    # source (or synthesises the town) and lists its scenes.
    prepare_workers(cfg.engine, cfg.workers, _WORKER_MODULES[cfg.source])
    root = _dataroot(cfg, store)
    driver = _setup(cfg, root)
    names = driver["names"]
    stamps = getattr(driver["source"], "index_stamps", None)
    by_index: dict[int, dict] = {}
    records = 0
    if progress is not None:
        progress(0, 0, len(names))  # the source is ready (the town synthesised): tasks start
    jobs = run_scenes(_setup, (cfg, root, stamps), _scene_job, len(names), cfg.workers, cfg.engine)
    for i, res in jobs:
        by_index[i] = res
        records += res.get("stats", {}).get("n", 0)
        if progress is not None:
            progress(len(by_index), records, len(names))
    results = [by_index[i] for i in range(len(names))]
    errors = [
        {
            "scene": r["scene"],
            "reason": r["error"],
            "error_type": r.get("error_type", ""),
            "at": r.get("error_at", ""),
        }
        for r in results
        if r.get("error")
    ]
    ok = [r for r in results if not r.get("error")]
    settings = {
        "config_hash": cfg.config_hash,
        "format": cfg.format,
        "max_shard_mb": cfg.max_shard_mb,
    }
    digest = parts_digest(ok, settings)
    shards = _reuse(store, digest)
    if shards is None:
        meta = _shard_metadata(cfg)
        shards = pack(
            store,
            ok,
            load_contract(),
            cfg.record.dims,
            meta,
            max_shard_bytes=int(cfg.max_shard_mb * 1e6),
            row_group_size=cfg.row_group_size,
            fmt=cfg.format,
        )
    manifest = _manifest(cfg, store, root, results, errors, shards, digest)
    text = json.dumps(manifest.to_json(), indent=1, sort_keys=True)
    if not store.exists(MANIFEST) or store.read_bytes(MANIFEST) != text.encode():
        store.write_text(MANIFEST, text)
    # Every task of this build has ended, and the build lock keeps other builds out of a
    # local folder: a .partial left now is from a killed writer.
    for folder in (".state", ".state/parts", *store.dirs()):
        store.remove_partials(folder)
    rate = len(errors) / max(len(names), 1)
    failed = bool(errors) and (cfg.on_error == "fail" or rate > cfg.max_error_rate)
    fresh = [r["peak_rss_mb"] for r in results if not r.get("resumed") and "peak_rss_mb" in r]
    return BuildResult(
        store.path(MANIFEST),
        sum(r["stats"]["n"] for r in ok),
        len({Path(s["path"]).with_suffix("") for s in shards}),
        sum(s["bytes"] for s in shards),
        errors,
        sum(1 for r in results if r.get("resumed")),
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


def _manifest(
    cfg: BuildConfig,
    store: Store,
    root: Path,
    results: list[dict],
    errors: list[dict],
    shards: list[dict],
    digest: str,
) -> Manifest:
    contract = load_contract()
    ok = [r for r in results if not r.get("error")]
    train = [r["stats"] for r in ok if r["split"] == "train"] or [r["stats"] for r in ok]
    n = sum(s["n"] for s in train)

    def moments(key: str) -> dict[str, float]:
        if n == 0:
            return {"mean": 0.0, "std": 0.0}
        mean = sum(s[f"{key}_sum"] for s in train) / n
        var = max(sum(s[f"{key}_sq"] for s in train) / n - mean * mean, 0.0)
        return {"mean": mean, "std": var**0.5}

    raw = {
        "format": MANIFEST_FORMAT,
        "schema_version": contract.version,
        "code_version": __version__,
        "config": cfg.content(),
        "config_hash": cfg.config_hash,
        "dims": cfg.record.dims,
        "map_layers": list(cfg.record.map.layers),
        "source": {
            "kind": cfg.source,
            "version": cfg.version,
            "root": _source_root(cfg, store, root),
        },
        "shards": shards,
        "parts_digest": digest,
        "episodes": [r["episode"] for r in ok],
        "splits": {
            split: sorted({r["log_id"] for r in ok if r["split"] == split}) for split in SPLITS
        },
        "normalisation": {
            "speed_mps": moments("speed"),
            "steer_rad": moments("steer"),
            "v_max_mps": cfg.record.motion.v_max_mps,
            "records": n,
        },
        "errors": errors,
    }
    # Read back through the typed manifest: what is written is what every reader accepts.
    return Manifest.from_json(json.loads(json.dumps(raw)), MANIFEST)


def _source_root(cfg: BuildConfig, store: Store, root: Path) -> str:
    """The source as the manifest names it: the town inside a local output is relative."""
    if cfg.source == "town" and store.local is not None:
        return Path(root).relative_to(store.local).as_posix()
    return str(root)
