"""PyTorch datasets over nova-data Parquet shards.

- :class:`ShardDataset` (map-style): random access by index or record id through a
  row-group index; Parquet files open lazily per process (safe with DataLoader workers,
  fork or spawn); a small row-group cache; column projection; optional pairs of
  consecutive frames (for the smoothness loss).
- :class:`ShardIterableDataset`: a seeded per-epoch shuffle of row groups and of rows
  within them, split across distributed ranks and DataLoader workers so each record is
  seen exactly once per epoch, resumable from :meth:`state_dict` on any number of ranks
  and workers (:mod:`nova_data.reading.mixture` streams several datasets in proportions).

Samples are tensors (:func:`nova_data.reading.tensors.to_tensors`); ``transform=None``
gives the decoded records instead. The shard files behind both are
:class:`nova_data.reading.shards.Shards`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from nova_data.errors import ConfigError
from nova_data.reading.shards import Shards, read_manifest, remote_cache, shown_root
from nova_data.reading.tensors import TENSOR_COLUMNS, collate, tensor_columns, to_tensors

__all__ = [
    "TENSOR_COLUMNS",
    "ShardDataset",
    "ShardIterableDataset",
    "collate",
    "read_manifest",
    "remote_cache",
    "tensor_columns",
    "to_tensors",
]


def _default_columns(columns: list[str] | None, transform, names: Sequence[str]):
    """The columns to read: those asked for; else what ``transform`` reads (TENSOR_COLUMNS
    for to_tensors, ``transform.columns(names)`` when it says, every column otherwise)."""
    if columns is not None:
        return columns
    if transform is to_tensors:
        return tensor_columns(names)
    if hasattr(transform, "columns"):
        return transform.columns(names)
    return None


def _checked_columns(columns: list[str] | None, names: Sequence[str]) -> None:
    if columns is None:
        return
    if isinstance(columns, str) or not all(isinstance(c, str) for c in columns):
        raise ConfigError(f"columns: {columns!r} is not a list of column names")
    unknown = sorted(set(columns) - set(names))
    if unknown:
        raise ConfigError(f"columns: {unknown} are not fields of the record contract")


def _integer(state: dict, key: str) -> int:
    """``state[key]``, an integer (ConfigError naming the key otherwise)."""
    value = state.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"resume state: {key} is {value!r}, not an integer")
    return int(value)


def _count(state: dict, key: str) -> int:
    """``state[key]``, an integer of 0 or more."""
    value = _integer(state, key)
    if value < 0:
        raise ConfigError(f"resume state: {key} is {value}, not a count")
    return value


def _checked_index(index: Any) -> int:
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise TypeError(f"record index {index!r} is not an integer")
    return int(index)


class ShardDataset(Dataset):
    """Map-style dataset over one dataset folder, or a list of folders built with the same
    record settings (read one after another). ``columns``: contract fields to read
    (default: what ``transform`` needs, i.e. TENSOR_COLUMNS for to_tensors, all columns for
    ``transform=None``)."""

    def __init__(
        self,
        root: Path | Sequence[Path],
        *,
        split: str | None = None,
        columns: list[str] | None = None,
        transform=to_tensors,
        pairs: bool = False,
        format: str = "parquet",
        verify: bool = True,
        cache_dir: Path | None = None,
        cache_limit_bytes: int | None = None,
    ) -> None:
        """``verify``: check each shard's sha256 against the manifest when a process first
        opens it (False: trusted storage, skip the read of every shard's bytes).
        ``root`` may be a filesystem URI (``s3://bucket/prefix``, ``gs://``, fsspec URIs):
        with ``cache_dir`` each shard is downloaded once into that folder (checked against
        the manifest's sha256, the least recently used evicted above
        ``cache_limit_bytes``); without it row groups are read by range requests."""
        self.shards = Shards(root, split, format, verify, cache_dir, cache_limit_bytes)
        _checked_columns(columns, self.shards.contract.names)
        columns = _default_columns(columns, transform, self.shards.contract.names)
        self.columns = (
            None if columns is None else sorted(set(columns) | {"record_id", "prev_record_id"})
        )
        self.transform, self.pairs = transform, pairs
        self._starts = np.cumsum([0] + [n for _, _, n in self.shards.units])
        self._ids: dict[str, list[tuple[int, int]]] | None = None

    def __len__(self) -> int:
        return int(self._starts[-1])

    def _record(self, index: int) -> dict[str, Any]:
        index = _checked_index(index)
        if not 0 <= index < len(self):
            raise IndexError(index)
        u = int(np.searchsorted(self._starts, index, side="right") - 1)
        k, g, _ = self.shards.units[u]
        return self.shards.row(k, g, index - int(self._starts[u]), self.columns)

    def folder_of(self, index: int) -> int:
        """Which dataset folder (its number in the order given) record ``index`` is from;
        with :meth:`index_of`'s ``folder`` it names a record when ids repeat across folders."""
        u = int(np.searchsorted(self._starts, index, side="right") - 1)
        return self.shards.shard_root[self.shards.units[u][0]]

    def index_of(self, record_id: str, *, folder: int | None = None) -> int:
        """Index of the record ``record_id``. Read over several dataset folders, ids are
        unique only within one (two synthetic towns name their logs alike): ``folder``
        (its number in the order given) says whose; without it the id must be in one."""
        if self._ids is None:
            ids: dict[str, list[tuple[int, int]]] = {}
            base = 0
            for k, shard in enumerate(self.shards.shards):
                if self.shards.format == "mcap":
                    col = [r["record_id"] for r in self.shards.rows(k, 0, ["record_id"])]
                else:
                    col = self.shards.file(k).read(columns=["record_id"]).column(0).to_pylist()
                for i, rid in enumerate(col):
                    ids.setdefault(rid, []).append((self.shards.shard_root[k], base + i))
                base += shard.rows
            self._ids = ids
        hits = [i for f, i in self._ids.get(record_id, ()) if folder is None or f == folder]
        if not hits:
            roots = self.shards.roots if folder is None else [self.shards.roots[folder]]
            where = ", ".join(map(shown_root, roots))
            raise KeyError(f"no record {record_id!r} in {where}")
        if len(hits) > 1:
            raise KeyError(f"record {record_id!r} is in more than one dataset folder: name one")
        return hits[0]

    def by_id(self, record_id: str) -> Any:
        return self[self.index_of(record_id)]

    def __getitem__(self, index: int) -> Any:
        rec = self._record(index)
        item = self.transform(rec) if self.transform else rec
        if not self.pairs:
            return item
        prev_id = rec.get("prev_record_id")
        prev = (
            self._record(self.index_of(prev_id, folder=self.folder_of(index))) if prev_id else rec
        )
        return (self.transform(prev) if self.transform else prev), item


class _ElasticStream(IterableDataset):
    """The stream of an epoch's global order (:meth:`epoch_order`, read by :meth:`read`),
    split over ``world_size`` ranks (every world_size-th item) and then over the
    DataLoader's workers in blocks of ``batch_size``, resumable on any number of ranks and
    workers (:meth:`state_dict`). Subclasses set ``seed``, ``rank``, ``world_size`` and
    ``batch_size`` and call :meth:`_start`."""

    def _start(self, seed: int, rank: int, world_size: int, batch_size: int) -> None:
        for name, value in (("rank", rank), ("world_size", world_size), ("batch_size", batch_size)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigError(f"{name}: {value!r} is not an integer")
        if world_size < 1 or not 0 <= rank < world_size:
            raise ConfigError(f"rank {rank} / world_size {world_size}: need 0 <= rank < world_size")
        if batch_size < 1:
            raise ConfigError(f"batch_size: {batch_size} is not positive")
        self.seed, self.rank, self.world_size, self.batch_size = seed, rank, world_size, batch_size
        # consumed: items of the epoch's global order all ranks took before a resume;
        # skip: items of this rank's own stream to pass (a state from before elastic
        # resume).
        self.epoch, self.consumed, self.skip = 0, 0, 0

    def epoch_order(self, epoch: int | None = None) -> list:
        raise NotImplementedError

    def read(self, item) -> Any:
        raise NotImplementedError

    def set_epoch(self, epoch: int) -> None:
        self.epoch, self.consumed, self.skip = epoch, 0, 0

    def state_dict(self, samples_seen: int) -> dict[str, int]:
        """Where to resume: pass the number of samples this rank has consumed this epoch
        since it started or resumed (the same on every rank, as in lockstep data-parallel
        training). The state names the prefix of the epoch's global order consumed by all
        ranks together, so it resumes on any number of ranks and workers."""
        if isinstance(samples_seen, bool) or not isinstance(samples_seen, (int, np.integer)):
            raise ConfigError(f"samples_seen: {samples_seen!r} is not an integer")
        if samples_seen < 0:
            raise ConfigError(f"samples_seen: {samples_seen} is negative")
        consumed = self.consumed + int(samples_seen) * self.world_size
        return {
            "epoch": self.epoch,
            "seed": self.seed,
            "consumed": consumed,
            "world_size": self.world_size,
            "samples_seen": int(samples_seen),
            "stream": self.stream_id(),
        }

    def load_state_dict(self, state: dict[str, int]) -> None:
        """Resume from :meth:`state_dict` of any rank of a run with any number of ranks and
        workers: the records after the consumed prefix, split over this run's ranks. A
        state without ``consumed`` (written before elastic resume) skips ``samples_seen``
        of this rank's own stream, as then. ConfigError for a state of another stream
        (another dataset, split or mixture: ``stream``) or with counts that are not."""
        if not isinstance(state, dict):
            raise ConfigError(f"resume state: {type(state).__name__}, not a state_dict()")
        if "stream" in state and state["stream"] != self.stream_id():
            raise ConfigError(
                "resume state: it is of another stream (another dataset, split, order or "
                "mixture), not this one's"
            )
        epoch, seed = _count(state, "epoch"), _integer(state, "seed")
        if "consumed" in state:
            consumed = _count(state, "consumed")
            if consumed > self.epoch_size():
                raise ConfigError(
                    f"resume state: consumed {consumed} of an epoch of {self.epoch_size()} samples"
                )
            skip = 0
        else:
            consumed, skip = 0, _count(state, "samples_seen")
        self.epoch, self.seed, self.consumed, self.skip = epoch, seed, consumed, skip

    def stream_id(self) -> str:
        """What the stream is (its records and their order's settings), as a digest a
        resume state carries."""
        raise NotImplementedError

    def epoch_size(self) -> int:
        """Samples in one epoch (all ranks)."""
        raise NotImplementedError

    def _order(self) -> list:
        """This rank's items in stream order: the epoch's global order less the consumed
        prefix, every world_size-th."""
        return self.epoch_order()[self.consumed :][self.rank :: self.world_size]

    def __iter__(self):
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info else (0, 1)
        order = self._order()
        mine = [
            order[pos]
            for pos in range(self.skip, len(order))
            if ((pos - self.skip) // self.batch_size) % nw == wid
        ]
        for index, item in enumerate(mine):
            self._ahead(mine, index)
            yield self.read(item)

    def _ahead(self, items: list, index: int) -> None:
        """Called before ``items[index]`` is read: a subclass may start fetching what
        comes next."""


class ShardIterableDataset(_ElasticStream):
    """Streams every record once per epoch, shuffled by (seed, epoch), split over
    ``world_size`` ranks and the DataLoader's workers. ``batch_size``: the DataLoader's,
    so that with workers the stream keeps this dataset's order (and resume is exact).
    ``root``, ``cache_dir``, ``cache_limit_bytes``: as for :class:`ShardDataset` (folders or
    URIs, one or a list)."""

    def __init__(
        self,
        root: Path | Sequence[Path],
        *,
        split: str | None = None,
        columns: list[str] | None = None,
        seed: int = 0,
        shuffle: bool = True,
        rank: int = 0,
        world_size: int = 1,
        batch_size: int = 1,
        transform=to_tensors,
        format: str = "parquet",
        verify: bool = True,
        cache_dir: Path | None = None,
        cache_limit_bytes: int | None = None,
    ) -> None:
        self._start(seed, rank, world_size, batch_size)
        self.shards = Shards(root, split, format, verify, cache_dir, cache_limit_bytes)
        _checked_columns(columns, self.shards.contract.names)
        columns = _default_columns(columns, transform, self.shards.contract.names)
        self.columns = None if columns is None else sorted(set(columns) | {"record_id"})
        self.shuffle, self.transform = shuffle, transform
        self._first_use: list[int] | None = None  # this pass's shards, in order of first use

    def stream_id(self) -> str:
        shards = [(s.path, s.sha256) for s in self.shards.shards]
        text = json.dumps(["records", shards, self.shuffle], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def epoch_size(self) -> int:
        return sum(n for _, _, n in self.shards.units)

    def epoch_order(self, epoch: int | None = None) -> list[tuple[int, int, int]]:
        """(shard, row group, row) of every record, in the global order of ``epoch``
        (default: the current one): row groups and the rows within them shuffled by
        (seed, epoch), the same for any number of ranks and workers."""
        units = list(range(len(self.shards.units)))
        rng = np.random.default_rng([self.seed, self.epoch if epoch is None else epoch])
        if self.shuffle:
            units = [units[i] for i in rng.permutation(len(units))]
        order = []
        for u in units:
            k, g, n = self.shards.units[u]
            rows = rng.permutation(n) if self.shuffle else np.arange(n)
            order.extend((k, g, int(r)) for r in rows)
        return order

    def read(self, item: tuple[int, int, int]) -> Any:
        """The sample of one (shard, row group, row) of :meth:`epoch_order`."""
        k, g, r = item
        rec = self.shards.row(k, g, r, self.columns)
        return self.transform(rec) if self.transform else rec

    def _ahead(self, items: list, index: int) -> None:
        """Remote shards with a cache: when the stream enters a shard, queue the downloads
        of the shards it enters after this one, in the order it first needs them (the
        row groups of an epoch are shuffled across shards, so a stream soon needs many),
        so that the downloads run while the shards already here are decoded."""
        if self.shards.cache is None or not self.shards.stores:
            return
        k = items[index][0]
        if index and items[index - 1][0] == k:
            return
        if index == 0 or self._first_use is None:
            # Shard numbers in order of first use, once per pass (a pass starts at 0).
            self._first_use = list(dict.fromkeys(item[0] for item in items))
        order = self._first_use
        self.shards.prefetch_upcoming(order[order.index(k) + 1 :])
