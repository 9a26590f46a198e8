"""The shards of one or more dataset folders, local or remote, as a reader sees them: the
checked manifest, the row-group layout, per-process open files verified against the
manifest, the remote shard cache and prefetching, and decoded rows.

:class:`Shards` is what the datasets (:mod:`nova_data.reading.dataset`) index into;
:func:`read_manifest` is the checked manifest of one folder or URI.
"""

from __future__ import annotations

import json
import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.contract import load_contract
from nova_data.contract.arrow import decode_columns
from nova_data.contract.manifest import Manifest
from nova_data.errors import ConfigError, ShardError
from nova_data.reading.shard_cache import ShardCache
from nova_data.storage.cache_dir import cache_root
from nova_data.storage.confine import confined
from nova_data.storage.store import Store, sha256_of, shown_uri

__all__ = ["Shards", "is_uri", "read_manifest", "remote_cache", "shown_root"]


def is_uri(root: object) -> bool:
    text = os.fspath(root) if isinstance(root, (str, os.PathLike)) else ""
    return "://" in text and not text.startswith("file://")


def shown_root(root: Path | str) -> str:
    """A root for messages (a URI without its query: :func:`nova_data.storage.store.shown_uri`)."""
    return shown_uri(str(root)) if is_uri(root) else str(root)


def _local(root: Path | str) -> Path:
    """A local dataset folder (``file://`` URIs included) as a Path."""
    return Path(os.fspath(root).removeprefix("file://"))


def remote_cache(root: Path | str | Sequence[Path | str]) -> Path | None:
    """The default shard cache of a run reading ``root``: ``<cache root>/shards``
    (:func:`nova_data.storage.cache_dir.cache_root`) when a root is a URI, else None."""
    roots = [root] if isinstance(root, (str, os.PathLike)) else list(root)
    return cache_root() / "shards" if any(is_uri(r) for r in roots) else None


def read_manifest(root: Path | str) -> Manifest:
    """The manifest of a dataset folder or a filesystem URI (``s3://``, ``gs://``, any
    fsspec URI), checked: a ShardError names a missing or invalid manifest and a shard
    path that leaves the folder (nova_data.storage.confine)."""
    remote = is_uri(root)
    store = Store(root) if remote else None
    # A URI's query (endpoint options, perhaps keys) is left out of every message.
    where = f"{shown_root(root)}/manifest.json" if remote else _local(root) / "manifest.json"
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


class Shards:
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
        self.roots = [r if is_uri(r) else _local(r) for r in roots]
        self.stores = {i: Store(r) for i, r in enumerate(self.roots) if is_uri(r)}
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
            where = ", ".join(map(shown_root, self.roots))
            raise ShardError(f"{where}: no {fmt} shards{f' in split {split}' if split else ''}")
        self.contract = load_contract(self.manifest.schema_version)
        self.dims = dict(self.manifest.dims)
        self._pid = None
        self._files: dict[int, pq.ParquetFile] = {}
        self._opened: dict[int, tuple[int, int | None] | None] = {}  # identity at opening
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
        return f"{shown_root(root)}/{self.shards[k].path}"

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
        state.update(_pid=None, _files={}, _cache=OrderedDict(), _verified=set(), _opened={})
        state.update(_fetches={}, _fetcher=None)
        return state

    def _own_process(self) -> None:
        if self._pid != os.getpid():  # a new (worker) process: never share file handles
            self._pid, self._files, self._cache = os.getpid(), {}, OrderedDict()
            self._opened = {}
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

    def _identity(self, k: int) -> tuple[int, int | None] | None:
        """(size, mtime ns) of remote shard ``k`` read by range requests (no cache: a
        cached copy was checked whole), or None."""
        store = self.stores.get(self.shard_root[k])
        if store is None or self.cache is not None:
            return None
        info = store.fs.get_file_info(store.path(self.shards[k].path))
        mtime = getattr(info, "mtime_ns", None)
        return info.size, mtime

    def _same_object(self, k: int) -> None:
        """ShardError when remote shard ``k`` is another object than the one opened: range
        reads of a replacement would return its records as this shard's (each page is
        checked by its CRC, so the object must be the same, not merely valid)."""
        opened = self._opened.get(k)
        if opened is not None and self._identity(k) != opened:
            raise ShardError(
                f"{self.path(k)}: replaced since the dataset opened it (size or time changed)"
            )

    def file(self, k: int) -> pq.ParquetFile:
        self._own_process()
        if k not in self._files:
            self._check(k)
            for attempt in (0, 1):
                try:
                    source = self._source(k)
                    self._opened[k] = self._identity(k)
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
                parquet = self.file(k)
                self._same_object(k)
                table = parquet.read_row_group(g, columns=columns, use_threads=False)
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


class _RowGroup:
    """A row group's Arrow table and, once decoded whole, its rows."""

    __slots__ = ("rows", "table", "touched")

    def __init__(self, table: pa.Table) -> None:
        self.table = table
        self.rows: list[dict[str, Any]] | None = None
        self.touched = False
