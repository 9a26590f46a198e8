"""Parquet shards: contract schema, zstd on raw columns, no codec on JPEG/PNG, atomic.

Row groups of ``row_group_size`` records (default 16); tensors and bit-planes are
fixed-size binary with shape / dtype in field metadata (nova_data.contract.arrow); the
contract, its version and the dims ride in the file's schema metadata. A shard is
written to ``<name>.partial`` and renamed, so a reader never sees half a file.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from nova_data.contract import Contract, records_to_table

__all__ = ["ShardInfo", "sha256_of", "write_parquet_shard", "write_parquet_table"]

UNCOMPRESSED = ("camera_jpeg", "depth_u16")  # already compressed (JPEG / PNG)


@dataclass(frozen=True)
class ShardInfo:
    path: str  # relative to the dataset root
    rows: int
    bytes: int
    sha256: str
    row_groups: int


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_parquet_table(
    table, path: Path, root: Path, contract: Contract, row_group_size: int = 16
) -> ShardInfo:
    """Write an Arrow table in the contract's schema to ``path`` (atomic) and describe it."""
    compression = {
        name: ("NONE" if name in UNCOMPRESSED else "ZSTD") for name in table.column_names
    }
    dictionary = [s.name for s in contract.fields if s.dictionary]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    pq.write_table(
        table,
        tmp,
        row_group_size=row_group_size,
        compression=compression,
        compression_level={n: 1 for n, c in compression.items() if c == "ZSTD"},
        use_dictionary=dictionary,
        write_statistics=False,
    )
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    meta = pq.read_metadata(path)
    return ShardInfo(
        str(path.relative_to(root)),
        meta.num_rows,
        path.stat().st_size,
        sha256_of(path),
        meta.num_row_groups,
    )


def write_parquet_shard(
    records: list[Mapping[str, Any]],
    path: Path,
    root: Path,
    contract: Contract,
    dims: Mapping[str, int],
    metadata: Mapping[str, str],
    row_group_size: int = 16,
) -> ShardInfo:
    """Write ``records`` to ``path`` (atomic) and describe the result."""
    table = records_to_table(records, contract, dims, metadata)
    return write_parquet_table(table, path, root, contract, row_group_size)
