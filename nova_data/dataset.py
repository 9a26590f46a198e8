"""PyTorch datasets over nova-data Parquet shards.

- :class:`ShardDataset` (map-style): random access by index or record id through a
  row-group index; Parquet files open lazily per process (safe with DataLoader workers,
  fork or spawn); a small row-group cache; column projection; optional pairs of
  consecutive frames (for the smoothness loss).
- :class:`ShardIterableDataset`: a seeded per-epoch shuffle of row groups and of rows
  within them, split across distributed ranks and DataLoader workers so each record is
  seen exactly once per epoch, resumable from :meth:`state_dict` on any number of ranks
  and workers (:mod:`nova_data.mixture` streams several datasets in proportions).

Samples are model-ready tensors (:func:`to_tensors`); ``transform=None`` gives the
decoded records instead.
"""

from __future__ import annotations

import json
import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from nova_data.cache_dir import cache_root
from nova_data.confine import confined
from nova_data.contract import load_contract
from nova_data.contract.arrow import decode_columns
from nova_data.errors import ConfigError, ShardError
from nova_data.manifest import Manifest
from nova_data.shard_cache import ShardCache
from nova_data.store import Store, sha256_of, shown_uri

__all__ = [
    "ShardDataset",
    "ShardIterableDataset",
    "collate",
    "model_columns",
    "read_manifest",
    "remote_cache",
    "to_tensors",
]

# The columns to_tensors uses: the default projection when transform is to_tensors, so the
# depth image, its mask and the provenance strings are not read or decoded for training.
MODEL_COLUMNS = (
    "record_id",
    "prev_record_id",
    "camera_jpeg",
    "depth_tokens",
    "depth_coverage",
    "map_bits",
    "occupancy_bits",
    "future_xyyaw",
    "future_valid",
    "goal_token_ids",
    "rationale_token_ids",
    "steer_rad",
    "speed_norm",
    "past_speed_mps",  # contract v2; left out of the projection on v1 shards
)
TENSOR_KEYS = (
    "image",
    "depth_tokens",
    "depth_coverage",
    "map",
    "goal_ids",
    "action",
    "future",
    "future_valid",
    "occupancy",
    "rationale_ids",
    "past_speed",
)


def model_columns(available) -> list[str]:
    """MODEL_COLUMNS that the shards' contract has (v1 shards have no past_speed_mps)."""
    names = set(available)
    return [c for c in MODEL_COLUMNS if c in names]


def to_tensors(record: dict[str, Any]) -> dict[str, Any]:
    """Model-ready tensors of one decoded record (missing columns are left out).

    image (3, H, W) uint8 RGB (a channels-first view, not contiguous); depth_tokens /
    depth_coverage (G, G) float32; map (L, N, N) and occupancy (2, N, N) bool; goal_ids /
    rationale_ids (k,) int64; action (2,) float32 = (steer_rad, speed_norm); future (T, 3)
    float32 and future_valid (T,) bool; past_speed (P,) float32 m/s (past_speed_mps).
    """
    out: dict[str, Any] = {"record_id": record.get("record_id")}
    if "camera_rgb" in record:  # decoded already (nova_data.augment)
        out["image"] = torch.from_numpy(np.ascontiguousarray(record["camera_rgb"])).permute(2, 0, 1)
    elif "camera_jpeg" in record:
        rgb = cv2.imdecode(np.frombuffer(record["camera_jpeg"], np.uint8), cv2.IMREAD_COLOR_RGB)
        # A (3, H, W) view of the decoded (H, W, 3) pixels: no copy here (collate's stack
        # makes the batch contiguous); decoding to RGB directly saves the channel flip.
        out["image"] = torch.from_numpy(rgb).permute(2, 0, 1)
    pairs = {
        "depth_tokens": "depth_tokens",
        "depth_coverage": "depth_coverage",
        "map_bits": "map",
        "occupancy_bits": "occupancy",
        "future_xyyaw": "future",
        "future_valid": "future_valid",
        "past_speed_mps": "past_speed",
    }
    for src, dst in pairs.items():
        if src in record:
            value = record[src]
            # Writable arrays (the unpacked bit-planes) are shared read-only with no copy;
            # read-only views into Arrow buffers are copied.
            value = value if value.flags.writeable else np.array(value)
            out[dst] = torch.from_numpy(value)
    for src, dst in (("goal_token_ids", "goal_ids"), ("rationale_token_ids", "rationale_ids")):
        if src in record:
            out[dst] = torch.from_numpy(np.asarray(record[src], np.int64))
    if "steer_rad" in record and "speed_norm" in record:
        out["action"] = torch.tensor([float(record["steer_rad"]), float(record["speed_norm"])])
    return out


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack tensors; strings and other values become lists. Pairs collate element-wise."""
    if isinstance(samples[0], tuple):
        return tuple(collate(list(group)) for group in zip(*samples))
    out: dict[str, Any] = {}
    for key in samples[0]:
        values = [s[key] for s in samples]
        out[key] = torch.stack(values) if isinstance(values[0], torch.Tensor) else values
    return out


def _is_uri(root: object) -> bool:
    text = os.fspath(root) if isinstance(root, (str, os.PathLike)) else ""
    return "://" in text and not text.startswith("file://")


def _shown(root: Path | str) -> str:
    """A root for messages (a URI without its query: :func:`nova_data.store.shown_uri`)."""
    return shown_uri(str(root)) if _is_uri(root) else str(root)


def _local(root: Path | str) -> Path:
    """A local dataset folder (``file://`` URIs included) as a Path."""
    return Path(os.fspath(root).removeprefix("file://"))


def remote_cache(root: Path | str | Sequence[Path | str]) -> Path | None:
    """The default shard cache of a run reading ``root``: ``<cache root>/shards``
    (:func:`nova_data.cache_dir.cache_root`) when a root is a URI, else None."""
    roots = [root] if isinstance(root, (str, os.PathLike)) else list(root)
    return cache_root() / "shards" if any(_is_uri(r) for r in roots) else None


def read_manifest(root: Path | str) -> Manifest:
    """The manifest of a dataset folder or a filesystem URI (``s3://``, ``gs://``, any
    fsspec URI), checked: a ShardError names a missing or invalid manifest and a shard
    path that leaves the folder (nova_data.confine)."""
    remote = _is_uri(root)
    store = Store(root) if remote else None
    # A URI's query (endpoint options, perhaps keys) is left out of every message.
    where = f"{_shown(root)}/manifest.json" if remote else _local(root) / "manifest.json"
    if remote:
        try:
            text = store.read_bytes("manifest.json")
        except (OSError, pa.ArrowException) as exc:
            raise ShardError(f"{where}: cannot be read ({exc})") from None
    else:
        if not where.is_file():
            raise ShardError(f"{where}: no manifest; run nova-data build-shards first")
        text = where.read_bytes()
    try:
        raw = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ShardError(f"{where}: not valid JSON ({exc})") from None
    manifest = Manifest.from_json(raw, str(where))
    shards = tuple(
        replace(
            s,
            path=confined(s.path, None if remote else _local(root), what=f"shard path in {where}"),
        )
        for s in manifest.shards
    )
    return replace(manifest, shards=shards)


def _check_same_records(root_a: Path, a: Manifest, root_b: Path, b: Manifest) -> None:
    """Datasets read as one must hold the same records: contract version, array sizes and
    feature settings (a model trained on them sees one kind of input)."""
    for what, key in (("contract version", "schema_version"), ("array sizes", "dims")):
        va, vb = getattr(a, key), getattr(b, key)
        if va != vb:
            raise ShardError(f"{root_b}: {what} {vb} differ from {root_a}'s {va}")
    rec_a, rec_b = a.record_config, b.record_config
    if rec_a != rec_b:
        diff = sorted(k for k in set(rec_a) | set(rec_b) if rec_a.get(k) != rec_b.get(k))
        raise ShardError(f"{root_b}: record settings {diff} differ from {root_a}'s")


class _Shards:
    """Manifest, shard row-group layout and per-process open files of one dataset folder,
    or of several built with the same record settings (read as one, in the given order)."""

    def __init__(
        self,
        root: Path | str | Sequence[Path | str],
        split: str | None,
        fmt: str = "parquet",
        verify: bool = True,
        cache_dir: Path | None = None,
        cache_limit_bytes: int | None = None,
    ) -> None:
        self.verify = verify
        roots = [root] if isinstance(root, (str, os.PathLike)) else list(root)
        if not roots:
            raise ShardError("no dataset folder given")
        # A URI (s3://, gs://, any fsspec URI) is read through its filesystem: shards are
        # fetched whole into ``cache_dir`` (checked against the manifest's sha256), or,
        # without a cache, their row groups are read by range requests.
        self.roots = [r if _is_uri(r) else _local(r) for r in roots]
        self.stores = {i: Store(r) for i, r in enumerate(self.roots) if _is_uri(r)}
        if self.stores and fmt != "parquet":
            raise ConfigError(f"format {fmt!r}: remote datasets are read as Parquet")
        self.cache = None if cache_dir is None else ShardCache(cache_dir, cache_limit_bytes)
        self.root = self.roots[0]
        self.format = fmt
        manifests = [read_manifest(r) for r in self.roots]
        self.manifest = manifests[0]
        for r, m in zip(self.roots[1:], manifests[1:], strict=True):
            _check_same_records(self.root, self.manifest, r, m)
        # (dataset folder number, manifest entry) of every shard read, in order.
        self.shards, self.shard_root = [], []
        for i, m in enumerate(manifests):
            for s in m.shards:
                if (split is None or s.split == split) and s.format == fmt:
                    self.shards.append(s)
                    self.shard_root.append(i)
        if not self.shards:
            where = ", ".join(map(_shown, self.roots))
            raise ShardError(f"{where}: no {fmt} shards{f' in split {split}' if split else ''}")
        self.contract = load_contract(self.manifest.schema_version)
        self.dims = dict(self.manifest.dims)
        self._pid = None
        self._files: dict[int, pq.ParquetFile] = {}
        self._verified: set[int] = set()
        self._cache: OrderedDict = OrderedDict()
        self._fetches: dict[int, Any] = {}  # shard -> Future of its download (prefetch)
        self._fetcher = None  # one download thread per process, started on first use
        self.units: list[tuple[int, int, int]] = []  # (shard, row group, rows)
        for k, shard in enumerate(self.shards):
            if fmt == "mcap":  # one unit per MCAP file
                self.units.append((k, 0, shard.rows))
                continue
            store = self.stores.get(self.shard_root[k])
            if store is None:
                size = self.path(k).stat().st_size if self.path(k).is_file() else -1
            else:
                size = store.size(shard.path)
            if size != shard.bytes:
                raise ShardError(
                    f"{self.path(k)}: {'missing' if size < 0 else f'{size} bytes'}, "
                    f"the manifest says {shard.bytes} bytes"
                )
            try:
                # A remote footer is read by a range request, before any shard is fetched.
                footer = store.open_input(shard.path) if store else self.path(k)
                meta = pq.read_metadata(footer)
            except (OSError, pa.ArrowException) as exc:
                raise ShardError(f"{self.path(k)}: unreadable Parquet footer ({exc})") from None
            for g in range(meta.num_row_groups):
                self.units.append((k, g, meta.row_group(g).num_rows))

    def path(self, k: int) -> Path | str:
        """The file of shard ``k``: a local path, or the URI of a remote one."""
        root = self.roots[self.shard_root[k]]
        if isinstance(root, Path):
            return root / self.shards[k].path
        return f"{_shown(root)}/{self.shards[k].path}"

    def _source(self, k: int) -> Path | pa.NativeFile:
        """What pyarrow opens for shard ``k``: the local file, the cached copy of a remote
        one, or (no cache) a remote file read by range requests."""
        store = self.stores.get(self.shard_root[k])
        if store is None:
            return self.path(k)
        shard = self.shards[k]
        if self.cache is not None:
            pending = self._fetches.pop(k, None)
            if pending is not None:
                return pending.result()  # its errors are raised here, in the reader
            return self.cache.fetch(store, shard.path, shard.sha256, shard.bytes)
        return store.open_input(shard.path)

    def prefetch(self, k: int) -> None:
        """Start downloading remote shard ``k`` into the cache in a background thread."""
        store = self.stores.get(self.shard_root[k])
        if store is None or self.cache is None or k in self._fetches or k in self._files:
            return
        self._own_process()
        if self._fetcher is None:
            from concurrent.futures import ThreadPoolExecutor

            self._fetcher = ThreadPoolExecutor(1, thread_name_prefix="nova-shard-fetch")
        shard = self.shards[k]
        self._fetches[k] = self._fetcher.submit(
            self.cache.fetch, store, shard.path, shard.sha256, shard.bytes
        )

    def prefetch_upcoming(self, upcoming: Sequence[int]) -> None:
        """Queue the downloads of the remote shards in ``upcoming`` (shard numbers in the
        order the stream first needs them) on the one download thread, in that order, so
        that they arrive while the current shard is decoded. With a cache limit, only as
        many not yet opened as fill half of it are queued (the rest on a later call)."""
        if self.cache is None or not self.stores:
            return
        budget = None if self.cache.limit is None else self.cache.limit // 2
        queued = 0
        for k in upcoming:
            if k in self._files:
                continue
            size = self.shards[k].bytes
            if budget is not None and queued and queued + size > budget:
                return
            self.prefetch(k)
            queued += size

    def __getstate__(self) -> dict[str, Any]:
        # Open files and cached rows stay in their process (spawned workers reopen lazily).
        state = dict(self.__dict__)
        state.update(_pid=None, _files={}, _cache=OrderedDict(), _verified=set())
        state.update(_fetches={}, _fetcher=None)
        return state

    def _own_process(self) -> None:
        if self._pid != os.getpid():  # a new (worker) process: never share file handles
            self._pid, self._files, self._cache = os.getpid(), {}, OrderedDict()
            self._verified = set()  # each process checks the bytes it reads itself
            self._fetches, self._fetcher = {}, None  # a forked copy's thread is not ours

    def _check(self, k: int) -> None:
        """Shard ``k``'s sha256 against the manifest, once per process (``verify``)."""
        if not self.verify or k in self._verified:
            return
        if self.shard_root[k] in self.stores:
            # Cached: checked as it was downloaded. Range reads: Parquet's page checksums
            # check each page read (a whole-file hash would read the whole shard).
            self._verified.add(k)
            return
        path = self.path(k)
        try:
            digest = sha256_of(path)
        except OSError as exc:
            raise ShardError(f"{path}: cannot be read ({exc.strerror})") from None
        if digest != self.shards[k].sha256:
            raise ShardError(f"{path}: sha256 differs from the manifest (damaged or replaced)")
        self._verified.add(k)

    def file(self, k: int) -> pq.ParquetFile:
        self._own_process()
        if k not in self._files:
            self._check(k)
            for attempt in (0, 1):
                try:
                    source = self._source(k)
                    self._files[k] = pq.ParquetFile(source, page_checksum_verification=True)
                    break
                except FileNotFoundError:
                    if attempt or self.cache is None:
                        raise ShardError(f"{self.path(k)}: missing") from None
                    # evicted by another process between fetch and open: fetch again
                except (OSError, pa.ArrowException) as exc:
                    raise ShardError(f"{self.path(k)}: unreadable Parquet ({exc})") from None
        return self._files[k]

    def _group(self, k: int, g: int, columns: list[str] | None) -> _RowGroup:
        """Row group ``g`` of shard ``k`` as read (the last four are kept)."""
        self._own_process()
        key = (k, g)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        if self.format == "mcap":
            from nova_data.sinks.mcap_sink import read_mcap_tables

            self._check(k)
            table = read_mcap_tables(self.path(k))
            table = table.select(columns) if columns else table
        else:
            # One thread: the DataLoader's workers are the parallelism (one core each).
            try:
                table = self.file(k).read_row_group(g, columns=columns, use_threads=False)
            except (OSError, pa.ArrowException) as exc:
                raise ShardError(f"{self.path(k)}: row group {g} unreadable ({exc})") from None
        group = self._cache[key] = _RowGroup(table)
        while len(self._cache) > 4:
            self._cache.popitem(last=False)
        return group

    def rows(self, k: int, g: int, columns: list[str] | None) -> list[dict[str, Any]]:
        """Every decoded row of a row group."""
        group = self._group(k, g, columns)
        if group.rows is None:
            group.rows = self._decode(group.table)
        return group.rows

    def row(self, k: int, g: int, i: int, columns: list[str] | None) -> dict[str, Any]:
        """Row ``i`` of a row group. The first row asked of a freshly read group is decoded
        alone (a random access decodes one row, not 16); the next one decodes the whole
        group in one pass (sequential reading, where decoding columns at once is faster)."""
        group = self._group(k, g, columns)
        if group.rows is not None:
            return group.rows[i]
        if not group.touched:
            group.touched = True
            return self._decode(group.table.slice(i, 1))[0]
        group.rows = self._decode(group.table)
        return group.rows[i]

    def _decode(self, table: pa.Table) -> list[dict[str, Any]]:
        cols = decode_columns(table, self.contract, self.dims)
        return [{name: values[i] for name, values in cols.items()} for i in range(table.num_rows)]


def _default_columns(columns: list[str] | None, transform, names: Sequence[str]):
    """The columns to read: those asked for; else what ``transform`` reads (MODEL_COLUMNS
    for to_tensors, ``transform.columns(names)`` when it says, every column otherwise)."""
    if columns is not None:
        return columns
    if transform is to_tensors:
        return model_columns(names)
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


def _checked_index(index: Any) -> int:
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise TypeError(f"record index {index!r} is not an integer")
    return int(index)


class _RowGroup:
    """A row group's Arrow table and, once decoded whole, its rows."""

    __slots__ = ("rows", "table", "touched")

    def __init__(self, table: pa.Table) -> None:
        self.table = table
        self.rows: list[dict[str, Any]] | None = None
        self.touched = False


class ShardDataset(Dataset):
    """Map-style dataset over one dataset folder, or a list of folders built with the same
    record settings (read one after another). ``columns``: contract fields to read
    (default: what ``transform`` needs, i.e. MODEL_COLUMNS for to_tensors, all columns for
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
        self.shards = _Shards(root, split, format, verify, cache_dir, cache_limit_bytes)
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
            where = ", ".join(map(_shown, roots))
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
        }

    def load_state_dict(self, state: dict[str, int]) -> None:
        """Resume from :meth:`state_dict` of any rank of a run with any number of ranks and
        workers: the records after the consumed prefix, split over this run's ranks. A
        state without ``consumed`` (written before elastic resume) skips ``samples_seen``
        of this rank's own stream, as then."""
        self.epoch, self.seed = int(state["epoch"]), int(state["seed"])
        if "consumed" in state:
            self.consumed, self.skip = int(state["consumed"]), 0
        else:
            self.consumed, self.skip = 0, int(state["samples_seen"])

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
        self.shards = _Shards(root, split, format, verify, cache_dir, cache_limit_bytes)
        _checked_columns(columns, self.shards.contract.names)
        columns = _default_columns(columns, transform, self.shards.contract.names)
        self.columns = None if columns is None else sorted(set(columns) | {"record_id"})
        self.shuffle, self.transform = shuffle, transform
        self._first_use: list[int] | None = None  # this pass's shards, in order of first use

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
