"""Pack per-scene parts into shards sized by bytes, laid out by split, whole logs in order.

Scene tasks write ``<out>/.state/parts/<scene>.part`` (Parquet under an extension no
``*.parquet`` glob picks up); once every scene is done the parts of
each split, sorted by (log, scene), are concatenated into ``<out>/<split>/shard-NNNNN``
files, a new shard starting once the current one holds ``max_shard_bytes`` of parts. The
packing is a pure function of the parts, so a resumed build packs to the same bytes, and
a rerun whose parts did not change reuses the shards without rewriting them.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.contract import Contract, table_to_records
from nova_data.sinks.mcap_sink import write_mcap_shard
from nova_data.sinks.parquet import write_parquet_table

__all__ = ["pack", "parts_digest"]


def parts_digest(results: list[dict], settings: dict) -> str:
    items = sorted((r["scene"], r["part"]["sha256"]) for r in results)
    return hashlib.sha256(json.dumps([items, settings], sort_keys=True).encode()).hexdigest()


def pack(
    out: Path,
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
    for split in sorted(by_split):
        group, size, k = [], 0, 0
        for r in by_split[split] + [None]:
            if r is not None:
                group.append(r)
                size += r["part"]["bytes"]
            if group and (r is None or size >= max_shard_bytes):
                shards += _write(out, split, k, group, contract, dims, meta, row_group_size, fmt)
                group, size, k = [], 0, k + 1
    # Shards of an earlier build that this packing did not rewrite would be stale.
    keep = {s["path"] for s in shards}
    for old in [*Path(out).glob("*/shard-*.parquet"), *Path(out).glob("*/shard-*.mcap")]:
        if str(old.relative_to(out)) not in keep:
            old.unlink()
    return shards


def _write(out, split, k, group, contract, dims, meta, row_group_size, fmt) -> list[dict[str, Any]]:
    tables = [pq.read_table(Path(out) / r["part"]["path"]) for r in group]
    table = pa.concat_tables(tables)
    base = Path(out) / split / f"shard-{k:05d}"
    extra = {
        "split": split,
        "scenes": [r["scene"] for r in group],
        "logs": sorted({r["log_id"] for r in group}),
    }
    written = []
    if fmt in ("parquet", "both"):
        info = write_parquet_table(
            table, base.with_suffix(".parquet"), Path(out), contract, row_group_size
        )
        written.append({**asdict(info), **extra, "format": "parquet"})
    if fmt in ("mcap", "both"):
        records = table_to_records(table, contract, dims)
        info = write_mcap_shard(records, base.with_suffix(".mcap"), Path(out), contract, dims, meta)
        written.append({**asdict(info), **extra, "format": "mcap"})
    return written
