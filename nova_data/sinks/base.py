"""What a shard writer is: the interface every sink of the registry implements
(:mod:`nova_data.sinks.registry`), and the scene parts a shard is packed from."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.contract import Contract
from nova_data.storage.store import Store, sha256_of

__all__ = ["PackSettings", "PartFiles", "ShardInfo", "Sink", "describe_local"]


@dataclass(frozen=True)
class ShardInfo:
    """A written file as the manifest lists it (a shard, or a scene's part)."""

    path: str  # relative to the dataset root, POSIX
    rows: int
    bytes: int
    sha256: str
    row_groups: int


def describe_local(path: Path, rel: str, rows: int, row_groups: int) -> ShardInfo:
    """The ShardInfo of the local file ``path``, listed as ``rel``."""
    return ShardInfo(rel, rows, path.stat().st_size, sha256_of(path), row_groups)


@dataclass(frozen=True)
class PackSettings:
    """What every shard of a build is written with: the contract, the array sizes
    (``dims``), the key-value metadata each file carries and the Parquet row-group size."""

    contract: Contract
    dims: Mapping[str, int]
    metadata: Mapping[str, str]
    row_group_size: int


@dataclass(frozen=True)
class PartFiles:
    """The scene parts (Parquet files under ``.state/parts/``, paths in ``store``) one
    shard is packed from, in order; read one part at a time."""

    store: Store
    paths: Sequence[str]

    def schema(self) -> pa.Schema:
        with self.store.open_input(self.paths[0]) as f:
            return pq.read_schema(f)

    def tables(self) -> Iterator[pa.Table]:
        for path in self.paths:
            # ParquetFile.read, not pq.read_table: that one loads pyarrow.dataset and with
            # it pandas (~0.3 s of a build's start), for the same table.
            with self.store.open_input(path) as f:
                table = pq.ParquetFile(f).read()
            yield table


class Sink(Protocol):
    """Writes one shard file of a format from scene parts.

    Attributes:
        name: the format's ``--format`` name (parquet, mcap).
        suffix: the shard files' extension (``.parquet``).
    """

    name: str
    suffix: str

    def write(self, parts: PartFiles, rel: str, settings: PackSettings) -> ShardInfo:
        """Write the records of ``parts`` (in order) to ``rel`` in the parts' store,
        published whole, and describe the file."""
