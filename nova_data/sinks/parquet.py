"""Parquet shards: contract schema, zstd on raw columns, no codec on JPEG/PNG, atomic.

Row groups of ``row_group_size`` records (default 16); tensors and bit-planes are
fixed-size binary with shape / dtype in field metadata (nova_data.contract.arrow); the
contract, its version and the dims ride in the file's schema metadata. Files are
published whole through :class:`nova_data.storage.store.Store`, so a reader never sees half one.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.contract import Contract, arrow_schema, records_to_table
from nova_data.sinks.base import PackSettings, PartFiles, ShardInfo, describe_local
from nova_data.storage.store import Store

__all__ = [
    "ParquetSink",
    "ShardInfo",
    "describe_local",
    "write_parquet_shard",
    "write_parquet_tables",
]

UNCOMPRESSED = ("camera_jpeg", "depth_u16")  # already compressed (JPEG / PNG)


def _options(schema: pa.Schema, contract: Contract) -> dict[str, Any]:
    compression = {name: ("NONE" if name in UNCOMPRESSED else "ZSTD") for name in schema.names}
    return {
        "compression": compression,
        "compression_level": {n: 1 for n, c in compression.items() if c == "ZSTD"},
        "use_dictionary": [s.name for s in contract.fields if s.dictionary],
        "write_statistics": False,
        # A CRC per page: readers with page_checksum_verification (ShardDataset) refuse a
        # damaged page instead of decoding it.
        "write_page_checksum": True,
    }


def write_parquet_tables(
    tables: Iterable[pa.Table],
    schema: pa.Schema,
    rel: str,
    store: Store,
    contract: Contract,
    row_group_size: int = 16,
) -> ShardInfo:
    """Write the rows of ``tables`` (in order) to ``rel`` in full row groups; describe it.

    Tables are streamed: at most one table plus one unfinished row group is held, so a
    512 MB shard packed from many scene parts needs memory for one part, not the shard.
    The row-group layout is that of writing the concatenation in one call.
    """
    with store.writing(rel) as tmp:
        with pq.ParquetWriter(tmp, schema, **_options(schema, contract)) as writer:
            # from_batches, not schema.empty_table(): that one imports pandas (~0.3 s).
            pending = pa.Table.from_batches([], schema=schema)
            for table in tables:
                pending = pa.concat_tables([pending, table])
                full = (pending.num_rows // row_group_size) * row_group_size
                if full:
                    writer.write_table(pending.slice(0, full), row_group_size=row_group_size)
                    pending = pending.slice(full)
            if pending.num_rows:
                writer.write_table(pending, row_group_size=row_group_size)
        meta = pq.read_metadata(tmp)
        return describe_local(tmp, rel, meta.num_rows, meta.num_row_groups)


def write_parquet_shard(
    records: Iterable[Mapping[str, Any]],
    rel: str,
    store: Store,
    contract: Contract,
    dims: Mapping[str, int],
    metadata: Mapping[str, str],
    row_group_size: int = 16,
) -> ShardInfo:
    """Write ``records`` to ``rel`` in ``store`` (published whole) and describe the result.

    Records are consumed as they come, one row group at a time (a generator of records is
    never held whole); if it raises, nothing is published.
    """
    schema = arrow_schema(contract, dims, metadata)

    def tables() -> Iterator[pa.Table]:
        batch: list[Mapping[str, Any]] = []
        for record in records:
            batch.append(record)
            if len(batch) == row_group_size:
                yield records_to_table(batch, contract, dims, metadata)
                batch = []
        if batch:
            yield records_to_table(batch, contract, dims, metadata)

    return write_parquet_tables(tables(), schema, rel, store, contract, row_group_size)


class ParquetSink:
    """Parquet shards (:class:`nova_data.sinks.base.Sink`): the parts' rows concatenated
    in full row groups, streamed one part at a time."""

    name, suffix = "parquet", ".parquet"

    def write(self, parts: PartFiles, rel: str, settings: PackSettings) -> ShardInfo:
        return write_parquet_tables(
            parts.tables(),
            parts.schema(),
            rel,
            parts.store,
            settings.contract,
            settings.row_group_size,
        )
