"""The shards' manifest (``manifest.json``) as typed, versioned dataclasses.

build-shards writes one :class:`Manifest` with :meth:`Manifest.to_json`; every reader
(datasets, export, inspect, mixtures, training, scoring) opens it with
:meth:`Manifest.from_json`, which checks the types of what it reads and names the key of
anything wrong in a :class:`ShardError`. The validator (``nova-data validate``) reads the
raw JSON instead: it reports every problem of a damaged manifest rather than the first.

The manifest's own version is ``format`` ("nova-data shards"); the records' is
``schema_version`` (the record contract). Fields added since the first manifests have
defaults, so older datasets still open.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from nova_data.errors import ShardError

__all__ = [
    "MANIFEST_FORMAT",
    "EpisodeEntry",
    "Manifest",
    "Moments",
    "Normalisation",
    "ShardEntry",
    "SourceFile",
    "SourceInfo",
]

MANIFEST_FORMAT = "nova-data shards"


def _get(raw: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str, default=...):
    """``raw[key]`` checked to be ``kind``; ``default`` when absent (required without)."""
    if key not in raw:
        if default is ...:
            raise ShardError(f"{where}: no {key!r}: not a nova-data manifest")
        return default
    value = raw[key]
    bad = not isinstance(value, kind) or (isinstance(value, bool) and bool not in _kinds(kind))
    if bad:
        names = "/".join(k.__name__ for k in _kinds(kind))
        raise ShardError(f"{where}: {key!r} is {type(value).__name__}, not {names}")
    return value


def _kinds(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)


_SHA256 = re.compile(r"[0-9a-f]{64}")


def _sha256(raw: Mapping[str, Any], key: str, where: str) -> str:
    """``raw[key]``: a sha256, 64 lower-case hex digits (a cache names its files by it)."""
    value = _get(raw, key, str, where)
    if not _SHA256.fullmatch(value):
        raise ShardError(f"{where}: {key!r} {value[:80]!r} is not a sha256 (64 hex digits)")
    return value


def _count(raw: Mapping[str, Any], key: str, where: str, default=...) -> int:
    """``raw[key]``: an integer count, 0 or more."""
    value = _get(raw, key, int, where, default)
    if value < 0:
        raise ShardError(f"{where}: {key!r} is {value}, not a count")
    return value


def _source_files(raw: Mapping[str, Any], where: str) -> tuple[SourceFile, ...]:
    """An episode's ``source_files`` (absent: none recorded)."""
    out = []
    for item in _get(raw, "source_files", list, where, []):
        if not isinstance(item, dict):
            raise ShardError(f"{where}: a source file entry is not an object")
        out.append(
            SourceFile(
                _get(item, "path", str, where),
                _count(item, "bytes", where),
                _sha256(item, "sha256", where),
            )
        )
    return tuple(out)


def _strings(raw: Mapping[str, Any], key: str, where: str) -> tuple[str, ...]:
    values = _get(raw, key, list, where, [])
    if not all(isinstance(v, str) for v in values):
        raise ShardError(f"{where}: {key!r} holds a value that is not a string")
    return tuple(values)


@dataclass(frozen=True)
class ShardEntry:
    """One shard: ``path`` relative to the dataset root, ``format`` (parquet | mcap),
    ``split``, ``rows``, ``bytes`` and ``sha256`` of the file, ``row_groups`` (Parquet),
    the ``logs`` and ``scenes`` it holds."""

    path: str
    rows: int
    bytes: int
    sha256: str
    format: str = "parquet"
    split: str = ""
    row_groups: int = 0
    logs: tuple[str, ...] = ()
    scenes: tuple[str, ...] = ()

    @classmethod
    def from_json(cls, raw: Any, where: str) -> ShardEntry:
        if not isinstance(raw, dict):
            raise ShardError(f"{where}: a shard entry is not an object")
        at = f"{where} (shard {raw.get('path')!r})"
        return cls(
            path=_get(raw, "path", str, at),
            rows=_count(raw, "rows", at),
            bytes=_count(raw, "bytes", at),
            sha256=_sha256(raw, "sha256", at),
            format=_get(raw, "format", str, at, "parquet"),
            split=_get(raw, "split", str, at, ""),
            row_groups=_count(raw, "row_groups", at, 0),
            logs=_strings(raw, "logs", at),
            scenes=_strings(raw, "scenes", at),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "format": self.format,
            "split": self.split,
            "rows": self.rows,
            "bytes": self.bytes,
            "sha256": self.sha256,
            "row_groups": self.row_groups,
            "logs": list(self.logs),
            "scenes": list(self.scenes),
        }


@dataclass(frozen=True)
class Moments:
    """Mean and standard deviation of a label over the train split."""

    mean: float
    std: float


@dataclass(frozen=True)
class Normalisation:
    """Label statistics of the train split (all records when it is empty): speed (m/s)
    and steering (rad) moments, the record config's ``v_max_mps``, the record count."""

    speed_mps: Moments
    steer_rad: Moments
    v_max_mps: float
    records: int

    @classmethod
    def from_json(cls, raw: Any, where: str) -> Normalisation:
        if not isinstance(raw, dict):
            raise ShardError(f"{where}: 'normalisation' is not an object")

        def moments(key: str) -> Moments:
            m = _get(raw, key, dict, f"{where} normalisation")
            return Moments(
                _get(m, "mean", (int, float), f"{where} normalisation.{key}"),
                _get(m, "std", (int, float), f"{where} normalisation.{key}"),
            )

        return cls(
            moments("speed_mps"),
            moments("steer_rad"),
            _get(raw, "v_max_mps", (int, float), f"{where} normalisation"),
            _get(raw, "records", int, f"{where} normalisation"),
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "speed_mps": {"mean": self.speed_mps.mean, "std": self.speed_mps.std},
            "steer_rad": {"mean": self.steer_rad.mean, "std": self.steer_rad.std},
            "v_max_mps": self.v_max_mps,
            "records": self.records,
        }


@dataclass(frozen=True)
class SourceInfo:
    """What the shards were built from: ``kind`` (a build-shards source), the nuScenes
    ``version`` folder, the dataset ``root`` (relative for a town inside the output)."""

    kind: str = ""
    version: str | None = None
    root: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "version": self.version, "root": self.root}


@dataclass(frozen=True)
class SourceFile:
    """A file a scene's records were made from: its path relative to the source root,
    size and sha256 when the build read it (``validate --sources`` compares them)."""

    path: str
    bytes: int
    sha256: str

    def to_json(self) -> dict[str, Any]:
        return {"path": self.path, "bytes": self.bytes, "sha256": self.sha256}


@dataclass(frozen=True)
class EpisodeEntry:
    """One converted scene: its ``episode_id``, record count, route length (m), split,
    what chose the split (``official:mini_train``, ``waymo:training``, ...) and the
    source files its records were made from (empty when the build did not record them)."""

    episode_id: str
    records: int
    route_length_m: float
    split: str
    split_from: str = ""
    source_files: tuple[SourceFile, ...] = ()

    def to_json(self) -> dict[str, Any]:
        out = {
            "episode_id": self.episode_id,
            "records": self.records,
            "route_length_m": self.route_length_m,
            "split": self.split,
            "split_from": self.split_from,
        }
        if self.source_files:
            out["source_files"] = [f.to_json() for f in self.source_files]
        return out


@dataclass(frozen=True)
class Manifest:
    """A dataset's manifest.

    Attributes:
        schema_version: the record contract the shards hold.
        dims: the records' array sizes (``Contract.dims`` names).
        shards: every shard, Parquet and MCAP.
        config: the build config's content (``BuildConfig.content()``; its ``record``
            section is the record config).
        config_hash, code_version, parts_digest: what built the shards, for reuse checks.
        map_layers: the map raster's layer names, in plane order.
        source: what the shards were built from.
        episodes: one entry per converted scene.
        splits: split -> the logs in it.
        normalisation: label statistics, or None (manifests before they were kept).
        errors: the scenes that failed (scene, reason, error_type, at).
        format: the manifest's own format name.
    """

    schema_version: int
    dims: Mapping[str, int]
    shards: tuple[ShardEntry, ...]
    config: Mapping[str, Any] = field(default_factory=dict)
    config_hash: str = ""
    code_version: str = ""
    parts_digest: str = ""
    map_layers: tuple[str, ...] = ()
    source: SourceInfo = field(default_factory=SourceInfo)
    episodes: tuple[EpisodeEntry, ...] = ()
    splits: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    normalisation: Normalisation | None = None
    errors: tuple[Mapping[str, Any], ...] = ()
    format: str = MANIFEST_FORMAT

    @classmethod
    def from_json(cls, raw: Any, where: str = "manifest.json") -> Manifest:
        """The manifest of parsed JSON ``raw``; ShardError naming ``where`` and the key."""
        if not isinstance(raw, dict):
            raise ShardError(f"{where}: not a JSON object: not a nova-data manifest")
        for key, kind in (("shards", list), ("dims", dict), ("schema_version", int)):
            if not isinstance(raw.get(key), kind) or isinstance(raw.get(key), bool):
                raise ShardError(f"{where}: no {key!r} ({kind.__name__}): not a nova-data manifest")
        dims = raw["dims"]
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in dims.values()):
            raise ShardError(f"{where}: 'dims' holds a value that is not an integer")
        source = _get(raw, "source", dict, where, {})
        episodes = []
        for e in _get(raw, "episodes", list, where, []):
            if not isinstance(e, dict):
                raise ShardError(f"{where}: an episode entry is not an object")
            at = f"{where} (episode {e.get('episode_id')!r})"
            episodes.append(
                EpisodeEntry(
                    _get(e, "episode_id", str, at),
                    _get(e, "records", int, at),
                    _get(e, "route_length_m", (int, float), at),
                    _get(e, "split", str, at),
                    _get(e, "split_from", str, at, ""),
                    _source_files(e, at),
                )
            )
        splits = _get(raw, "splits", dict, where, {})
        normalisation = raw.get("normalisation")
        return cls(
            schema_version=raw["schema_version"],
            dims=dict(dims),
            shards=tuple(ShardEntry.from_json(s, where) for s in raw["shards"]),
            config=_get(raw, "config", dict, where, {}),
            config_hash=_get(raw, "config_hash", str, where, ""),
            code_version=_get(raw, "code_version", str, where, ""),
            parts_digest=_get(raw, "parts_digest", str, where, ""),
            map_layers=_strings(raw, "map_layers", where),
            source=SourceInfo(
                _get(source, "kind", str, f"{where} source", ""),
                _get(source, "version", (str, type(None)), f"{where} source", None),
                _get(source, "root", str, f"{where} source", ""),
            ),
            episodes=tuple(episodes),
            splits={k: _strings(splits, k, f"{where} splits") for k in splits},
            normalisation=None
            if normalisation is None
            else Normalisation.from_json(normalisation, where),
            errors=tuple(_get(raw, "errors", list, where, [])),
            format=_get(raw, "format", str, where, MANIFEST_FORMAT),
        )

    def to_json(self) -> dict[str, Any]:
        """The JSON object build-shards writes (``json.dumps(..., sort_keys=True)``)."""
        return {
            "format": self.format,
            "schema_version": self.schema_version,
            "code_version": self.code_version,
            "config": dict(self.config),
            "config_hash": self.config_hash,
            "dims": dict(self.dims),
            "map_layers": list(self.map_layers),
            "source": self.source.to_json(),
            "shards": [s.to_json() for s in self.shards],
            "parts_digest": self.parts_digest,
            "episodes": [e.to_json() for e in self.episodes],
            "splits": {k: list(v) for k, v in self.splits.items()},
            "normalisation": None if self.normalisation is None else self.normalisation.to_json(),
            "errors": [dict(e) for e in self.errors],
        }

    @property
    def record_config(self) -> Mapping[str, Any]:
        """The record config the shards were built with (RecordConfig.to_dict's form)."""
        record = self.config.get("record")
        if not isinstance(record, dict):
            raise ShardError("manifest: no record config (config.record)")
        return record

    @property
    def future_step_s(self) -> float:
        """The spacing of the records' future steps, s."""
        return float(self.record_config["motion"]["future_dt_s"])

    @property
    def past_step_s(self) -> float:
        """The spacing of the records' past speeds (``past_speed_mps``), s."""
        return float(self.record_config["motion"]["past_dt_s"])

    @property
    def goal_mode(self) -> str:
        """The goal mode the prompts are written in ("waypoint" before goal modes)."""
        return str(self.record_config.get("goal", {}).get("mode", "waypoint"))
