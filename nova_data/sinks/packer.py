"""Pack per-scene parts into shards sized by bytes, laid out by split, whole logs in order.

Scene tasks write ``<out>/.state/parts/<scene>.part`` (Parquet under an extension no
``*.parquet`` glob picks up); once every scene is done the parts of
each split, sorted by (log, scene), are concatenated into ``<out>/<split>/shard-NNNNN``
files, a new shard starting once the current one holds ``max_shard_bytes`` of parts. The
packing is a pure function of the parts, so a resumed build packs to the same bytes
whatever engine or worker wrote them, and a rerun whose parts did not change reuses the
shards without rewriting them. Parts are streamed: packing holds one part at a time.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import asdict
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.contract import Contract, table_to_records
from nova_data.sinks.mcap_sink import write_mcap_shard
from nova_data.sinks.parquet import write_parquet_tables
from nova_data.store import Store

__all__ = ["pack", "parts_digest", "plan_shards"]


def parts_digest(results: list[dict], settings: dict) -> str:
    items = sorted((r["scene"], r["part"]["sha256"]) for r in results)
    return hashlib.sha256(json.dumps([items, settings], sort_keys=True).encode()).hexdigest()


def pack(
    store: Store,
    results: list[dict],
    contract: Contract,
    dims: dict,
    meta: dict,
    *,
    max_shard_bytes: int,
    row_group_size: int,
    fmt: str,
) -> list[dict[str, Any]]:
    """Write the shards of ``results`` (successful scene results with a ``part``)."""
    shards: list[dict[str, Any]] = []
    by_split: dict[str, list[dict]] = {}
    for r in sorted(results, key=lambda r: (r["log_id"], r["scene"])):
        by_split.setdefault(r["split"], []).append(r)
    counts: dict[str, int] = {}
    for split, group in plan_shards(by_split, max_shard_bytes):
        k = counts[split] = counts.get(split, -1) + 1
        shards += _write(store, split, k, group, contract, dims, meta, row_group_size, fmt)
    # Shards of an earlier build that this packing did not rewrite would be stale.
    keep = {s["path"] for s in shards}
    for folder in store.dirs():
        for old in store.files(folder):
            name = old.rsplit("/", 1)[-1]
            stale = name.startswith("shard-") and name.endswith((".parquet", ".mcap"))
            if stale and old not in keep:
                store.delete(old)
    return shards


def plan_shards(
    by_split: dict[str, list[dict]], max_shard_bytes: int
) -> list[tuple[str, list[dict]]]:
    """(split, scene results) per shard: parts in (log, scene) order, cut by bytes.

    A new shard starts once the current one holds ``max_shard_bytes`` of parts; the plan
    depends only on the parts, never on which worker or engine wrote them.
    """
    plan = []
    for split in sorted(by_split):
        group, size = [], 0
        for r in by_split[split]:
            group.append(r)
            size += r["part"]["bytes"]
            if size >= max_shard_bytes:
                plan.append((split, group))
                group, size = [], 0
        if group:
            plan.append((split, group))
    return plan


def _part_tables(store: Store, group: list[dict]) -> Iterator[pa.Table]:
    for r in group:
        # ParquetFile.read, not pq.read_table: that one loads pyarrow.dataset and with it
        # pandas (~0.3 s of a build's start), for the same table.
        with store.open_input(r["part"]["path"]) as f:
            table = pq.ParquetFile(f).read()
        yield table


def _write(store, split, k, group, contract, dims, meta, row_group_size, fmt) -> list[dict]:
    base = f"{split}/shard-{k:05d}"
    extra = {
        "split": split,
        "scenes": [r["scene"] for r in group],
        "logs": sorted({r["log_id"] for r in group}),
    }
    written = []
    if fmt in ("parquet", "both"):
        schema = pq.read_schema(store.open_input(group[0]["part"]["path"]))
        info = write_parquet_tables(
            _part_tables(store, group), schema, base + ".parquet", store, contract, row_group_size
        )
        written.append({**asdict(info), **extra, "format": "parquet"})
    if fmt in ("mcap", "both"):
        records = (
            rec
            for table in _part_tables(store, group)
            for rec in table_to_records(table, contract, dims)
        )
        info = write_mcap_shard(records, base + ".mcap", store, contract, dims, meta)
        written.append({**asdict(info), **extra, "format": "mcap"})
    return written
