"""``nova-data validate``: every shard against the manifest, every record against the contract."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow.parquet as pq

from nova_data.contract import load_contract, validate_table
from nova_data.contract.arrow import METADATA_VERSION_KEY
from nova_data.errors import NovaDataError, ShardError
from nova_data.storage.confine import confined
from nova_data.storage.store import Store, sha256_of

__all__ = ["validate_dataset", "validate_sources"]


def validate_dataset(root: str | os.PathLike, *, records: bool = True) -> list[str]:
    """Every problem found, each naming the shard (empty = the dataset is sound).

    ``root``: a local dataset folder or a filesystem URI, as build-shards' ``--out``.
    """
    store = Store(root)
    path = store.path("manifest.json")
    if not store.exists("manifest.json"):
        return [f"{path}: no manifest (the build did not finish)"]
    try:
        manifest = json.loads(store.read_text("manifest.json"))
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
        return [f"{path}: not valid JSON ({exc})"]
    if not isinstance(manifest, dict) or not isinstance(manifest.get("shards"), list):
        return [f"{path}: no list of shards (not a nova-data manifest)"]
    try:
        contract = load_contract(manifest.get("schema_version", 1))
    except NovaDataError as exc:
        return [f"{path}: {exc}"]
    problems: list[str] = []
    listed = set()
    entries = [s for s in manifest["shards"] if isinstance(s, dict)]
    if len(entries) < len(manifest["shards"]):
        bad = len(manifest["shards"]) - len(entries)
        problems.append(
            f"{path}: {bad} shard entr{'y is' if bad == 1 else 'ies are'} not an object"
        )
    if not entries or not any(s.get("rows") for s in entries):
        problems.append(f"{path}: the dataset holds no records")
    for shard in entries:
        try:
            rel = confined(shard.get("path"), store.local, what="shard path in manifest.json")
            for key in ("bytes", "sha256", "rows"):
                if key not in shard:
                    raise ShardError(f"{rel}: manifest entry has no {key!r}")
        except (ShardError, AttributeError) as exc:
            problems.append(f"{path}: {exc}")
            continue
        listed.add(rel)
        size = store.size(rel)
        if size < 0:
            problems.append(f"{rel}: shard listed in the manifest is missing")
            continue
        if size != shard["bytes"]:
            problems.append(f"{rel}: {size} bytes, manifest says {shard['bytes']}")
        if store.sha256(rel) != shard["sha256"]:
            problems.append(f"{rel}: sha256 differs from the manifest (corrupted or replaced)")
            continue
        if shard.get("format") == "mcap":
            problems.extend(_check_mcap(store, rel, shard, contract, records))
        else:
            version = str(manifest.get("schema_version"))
            problems.extend(_check_parquet(store, rel, shard, version, contract, records))
    return problems + _unlisted(store, listed)


def _check_parquet(
    store: Store, rel: str, shard: dict, version: str, contract, records: bool
) -> list[str]:
    """A Parquet shard's rows, row groups and contract version against its manifest
    entry, and (``records``) every record against the contract."""
    try:
        pf = pq.ParquetFile(store.open_input(rel))
    except Exception as exc:  # pyarrow raises several types for a damaged file
        return [f"{rel}: unreadable Parquet ({exc})"]
    problems = []
    meta = pf.metadata
    if meta.num_rows != shard["rows"] or meta.num_row_groups != shard.get("row_groups"):
        problems.append(
            f"{rel}: {meta.num_rows} rows / {meta.num_row_groups} row groups, "
            f"manifest says {shard['rows']} / {shard.get('row_groups')}"
        )
    found = (pf.schema_arrow.metadata or {}).get(METADATA_VERSION_KEY, b"").decode()
    if found != version:
        problems.append(f"{rel}: contract version {found!r}, manifest says {version}")
    if records:
        problems.extend(f"{rel}: {p}" for p in validate_table(pf.read(), contract))
    return problems


def _unlisted(store: Store, listed: set[str]) -> list[str]:
    """Shard files on disk that the manifest does not list."""
    problems = []
    on_disk = [
        rel
        for folder in store.dirs()
        if folder not in ("_source", ".state")
        for rel in store.files(folder)
        if rel.endswith((".parquet", ".mcap"))
    ]
    for rel in on_disk:
        if rel not in listed:
            problems.append(f"{rel}: shard on disk is not in the manifest")
    return problems


def _check_mcap(store: Store, rel: str, shard: dict, contract, records: bool) -> list[str]:
    from nova_data.sinks.mcap_sink import read_mcap_tables

    try:
        with store.open_input(rel) as fh:
            table = read_mcap_tables(fh, name=rel)
    except Exception as exc:  # the mcap reader raises several types for a damaged file
        return [f"{rel}: unreadable MCAP ({exc})"]
    problems = []
    if table.num_rows != shard["rows"]:
        problems.append(f"{rel}: {table.num_rows} records, manifest says {shard['rows']}")
    if records:
        problems.extend(f"{rel}: {p}" for p in validate_table(table, contract))
    return problems


def validate_sources(root: str | os.PathLike) -> list[str]:
    """Every source file the manifest records (``build-shards --source-hashes``) whose
    size or sha256 differs now, or that is missing, each naming its episode: the source
    changed since the build (empty: it has not, or nothing was recorded: said in the list).

    The files are found under the manifest's source root (a town synthesised inside the
    output: relative to ``root``)."""
    from nova_data.reading.shards import read_manifest

    manifest = read_manifest(root)
    base = Path(manifest.source.root)
    if not base.is_absolute() and Store(root).local is not None:
        base = Store(root).local / base
    problems, recorded = [], 0
    for episode in manifest.episodes:
        for f in episode.source_files:
            recorded += 1
            path = base / f.path if not Path(f.path).is_absolute() else Path(f.path)
            if not path.is_file():
                problems.append(f"{path}: a source file of episode {episode.episode_id} is missing")
            elif path.stat().st_size != f.bytes or sha256_of(path) != f.sha256:
                problems.append(
                    f"{path}: a source file of episode {episode.episode_id} changed since the build"
                )
    if not recorded:
        problems.append(f"{root}: the manifest records no source files (built --no-source-hashes)")
    return problems
