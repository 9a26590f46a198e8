"""BuildConfig: what build-shards does, each setting declared once (its option too).

The settings every build shares sit on :class:`BuildConfig`; a source's own settings are
its options dataclass (``source_options``, an instance of the registered source's
:attr:`~nova_data.sources.protocol.SourceSpec.options`, :mod:`nova_data.sources.registry`).
The config hash covers what shapes the output: the shared settings, the source's own and
the record settings, never paths, workers or the engine.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from nova_data.build.record_toml import record_config_from_toml
from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, hashed_values, section, setting
from nova_data.engine import EngineConfig
from nova_data.errors import ConfigError
from nova_data.plausibility import MAX_SPEED_MPS
from nova_data.records import RecordConfig
from nova_data.sinks.registry import OUTPUT_FORMATS
from nova_data.sources.protocol import SourceRequest, SourceSpec, selection
from nova_data.sources.registry import source_names, source_spec
from nova_data.version import __version__

__all__ = ["BuildConfig", "scene_list"]

SPLIT_BY = ("official", "log-hash")
ON_ERROR = ("skip", "fail")


def scene_list(text: str) -> tuple[str, ...] | None:
    """Scene names from ``--scenes``: a file with one name per line, else names separated
    by commas or spaces (None: none given, every scene)."""
    return tuple(selection(text)) or None


def _cpu_count() -> int:
    return os.cpu_count() or 1


@dataclass(frozen=True)
class BuildConfig:
    """What build-shards does; each field is also its option (:mod:`nova_data.config.settings`).

    ``source`` None: nuscenes with a ``root``, else the synthetic town. ``source_options``:
    the source's own settings, an instance of its options dataclass or a mapping of them
    (None: its defaults)."""

    # A local folder or a filesystem URI (s3://..., gs://..., memory://...).
    out: Path | str = setting(
        help="Dataset folder to build, or a filesystem URI (s3://, gs://, hdfs://, fsspec URIs).",
        cli=CliForm(required=True),
        hashed=False,
    )
    source: str | None = setting(
        None,
        "The registered source to read (build-shards --source NAME --help lists its own "
        "options) [default: nuscenes with --root, else the synthetic town].",
        choices=source_names(),
    )
    root: Path | None = setting(
        None,
        "Dataset root: nuScenes dataroot (version folder, maps/, can_bus/), Waymo or WOD-E2E root.",
        cli=CliForm(path="dir"),
        hashed=False,
    )
    source_options: Any = setting(None, "The source's own settings.", cli=None)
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
        hashed=False,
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
        hashed=False,  # its content is: split_file_sha256
    )
    # How a scene's split is chosen when no split file names it.
    split_by: str = setting(
        "official",
        "Splits of scenes no --split-file names: the dataset's own (nuScenes' official scene "
        "lists for the version, Waymo's split folders), the log hash for scenes it gives none; "
        "or the log hash for every scene.",
        choices=SPLIT_BY,
    )
    # None: the source's default (CAM_FRONT, Waymo FRONT).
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
    record: RecordConfig = setting(
        default_factory=RecordConfig,
        help="TOML with [record], [depth], [map], [goal], [motion], [map_vectors] settings.",
        cli=CliForm(flag="--config", path="file", parse=record_config_from_toml),
    )
    map_vectors: bool = setting(
        False,
        "Also write the map as vectors around the ego (map_vec_* columns, contract v5; "
        "window, points and counts from [map_vectors] of --config).",
        hashed=False,  # the record config it turns on is
    )
    engine: EngineConfig = section(EngineConfig, hashed=False)
    # The cache folder of source indexes (None: nova_data.storage.cache_dir.cache_root()).
    index_cache: Path | None = setting(
        None,
        "Folder of the cached source indexes (nuScenes: table index and parsed maps; "
        "WOD-E2E: shard index), shared by every build of a dataset "
        "[default: $XDG_CACHE_HOME/nova-data, else ~/.cache/nova-data].",
        cli=CliForm(path="folder"),
        hashed=False,
    )
    source_hashes: bool | None = setting(
        None,
        "Record each source file's size and sha256 in the manifest, so that validate "
        "--sources can tell the source changed [default: the source's: on, but off for "
        "WOD-E2E, whose sequences share shards of GBs: hashing them reads the dataset "
        "twice].",
        cli=CliForm(flag="--source-hashes/--no-source-hashes"),
        hashed=False,  # the manifest's, not the shards'
    )
    # nova_data.plausibility.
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
        check_declared(self)  # the fields' choices and bounds (sources, formats, ...)
        spec = self.spec
        if spec.needs_root and self.root is None:
            raise ConfigError(f"source {self.source} needs --root (the dataset root)")
        if not spec.needs_root and self.root is not None:
            raise ConfigError(
                f"source {self.source} makes its own data and takes no --root (read a "
                "synth export with --source nuscenes --root DIR)"
            )
        object.__setattr__(self, "source_options", _options(spec, self.source_options))
        if self.map_vectors and not self.record.map_vectors.enabled:
            vectors = replace(self.record.map_vectors, enabled=True)
            object.__setattr__(self, "record", replace(self.record, map_vectors=vectors))
        if self.camera is None:
            object.__setattr__(self, "camera", spec.default_camera)
        if self.source_hashes is None:
            object.__setattr__(self, "source_hashes", spec.source_hashes)

    @property
    def spec(self) -> SourceSpec:
        """The registered source this build reads."""
        return source_spec(self.source)

    def request(self, **more: Any) -> SourceRequest:
        """What the source is opened with (``more``: the root, output, handoff)."""
        fields = {
            "root": self.root,
            "options": self.source_options,
            "camera": self.camera,
            "index_cache": self.index_cache,
            "max_speed_mps": self.max_speed_mps,
            "workers": self.workers,
            "sweeps": self.sweeps,
        }
        return SourceRequest(**{**fields, **more})

    def content(self) -> dict[str, Any]:
        """The settings that shape the output (those not declared ``hashed=False``: paths,
        workers, the engine, caches), the source's own included."""
        keep = hashed_values(self)
        keep["source_options"] = hashed_values(self.source_options)
        keep["scenes"] = list(self.scenes) if self.scenes else None
        keep["split_file_sha256"] = _file_sha(self.split_file)
        keep["code_version"] = __version__  # a new release rebuilds rather than mixing outputs
        return json.loads(json.dumps(keep, default=str))

    @property
    def config_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.content(), sort_keys=True).encode()).hexdigest()[:16]


def _options(spec: SourceSpec, given: Any) -> Any:
    """The source's options: ``given`` as it is, made from a mapping, or the defaults."""
    if given is None:
        return spec.options()
    if isinstance(given, Mapping):
        try:
            return spec.options(**given)
        except TypeError as exc:
            raise ConfigError(f"source {spec.name}: {exc}") from None
    if not isinstance(given, spec.options):
        raise ConfigError(
            f"source_options: a {type(given).__name__}, not the {spec.options.__name__} of "
            f"source {spec.name}"
        )
    return given


def _file_sha(path: Path | None) -> str | None:
    return None if path is None else hashlib.sha256(Path(path).read_bytes()).hexdigest()
