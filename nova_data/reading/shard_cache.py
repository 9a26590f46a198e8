"""A local cache of remote shards, shared by the processes of one node.

Files are named by their sha256 (``<cache>/<sha256>.parquet``), so every process and
every dataset that needs a shard finds one copy, and a name states what its bytes must
be. A download streams into ``.<sha256>.<pid>.<random>.partial`` beside its place while
hashing it, and is renamed into place only when its sha256 is the manifest's: a reader
never sees a partial or unverified file, and two processes fetching the same shard at
once each write their own partial and the same bytes land. When the cache holds more
than ``limit_bytes``, the least recently used shards are deleted (opening a cached shard
marks it used); a process that already has a deleted shard open keeps reading it (POSIX
unlink), one that had not yet opened it fetches it again.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import time
import uuid
from pathlib import Path

from nova_data.errors import ConfigError, ShardError
from nova_data.storage.store import Store, shown_uri

__all__ = ["ShardCache"]

_BLOCK = 1 << 20
_STALE_PARTIAL_S = 3600.0  # a partial this old belongs to a download that died


def _size(limit: object) -> int | None:
    """``cache_limit_bytes`` as bytes (a finite number of 0 or more; None: no limit)."""
    if limit is None:
        return None
    number = isinstance(limit, (int, float)) and not isinstance(limit, bool)
    if not number or not math.isfinite(limit) or limit < 0:
        raise ConfigError(f"cache_limit_bytes: {limit!r} is not a size in bytes")
    return int(limit)


class ShardCache:
    """``folder``: the cache (created); ``limit_bytes``: evict down to this (None: keep
    everything)."""

    def __init__(self, folder: Path, limit_bytes: int | None = None) -> None:
        limit_bytes = _size(limit_bytes)
        self.folder, self.limit = Path(folder), limit_bytes
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"{folder}: cannot create the shard cache ({exc.strerror})") from None
        now = time.time()
        for partial in self.folder.glob(".*.partial"):
            try:
                if now - partial.stat().st_mtime > _STALE_PARTIAL_S:
                    partial.unlink()
            except FileNotFoundError:
                pass  # another process swept it first

    def fetch(self, store: Store, rel: str, sha256: str, size: int) -> Path:
        """The local copy of ``rel`` in ``store``, downloaded and checked when missing
        (named by ``sha256``, which must be one: 64 hex digits)."""
        if not re.fullmatch(r"[0-9a-f]{64}", str(sha256)):
            raise ShardError(
                f"{rel}: {str(sha256)[:80]!r} is not a sha256 to name a cached copy by"
            )
        suffix = Path(rel).suffix
        if suffix not in (".parquet", ".mcap"):
            raise ShardError(f"{rel}: not a shard file (.parquet or .mcap)")
        path = self.folder / f"{sha256}{suffix}"
        try:
            if path.stat().st_size == size:
                os.utime(path)  # used now: the last to be evicted
                return path
        except FileNotFoundError:
            pass
        tmp = self.folder / f".{sha256}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial"
        where = f"{shown_uri(store.uri)}/{rel}"
        digest = hashlib.sha256()
        try:
            with store.fs.open_input_stream(store.path(rel)) as src, open(tmp, "wb") as dst:
                while block := src.read(_BLOCK):
                    digest.update(block)
                    dst.write(block)
                dst.flush()
                os.fsync(dst.fileno())
            if digest.hexdigest() != sha256:
                raise ShardError(
                    f"{where}: the downloaded bytes do not match the manifest's "
                    "sha256 (damaged or replaced)"
                )
            os.replace(tmp, path)
        except OSError as exc:
            raise ShardError(f"{where}: download failed ({exc})") from None
        finally:
            tmp.unlink(missing_ok=True)
        self._evict(keep=path)
        return path

    def _evict(self, keep: Path) -> None:
        if self.limit is None:
            return
        entries = []
        for file in self.folder.iterdir():
            if file.name.startswith(".") or file == keep:
                continue
            try:
                st = file.stat()
            except FileNotFoundError:
                continue
            entries.append((st.st_mtime, st.st_size, file))
        total = sum(size for _, size, _ in entries) + keep.stat().st_size
        for _, size, file in sorted(entries, key=lambda e: (e[0], e[2].name)):
            if total <= self.limit:
                break
            file.unlink(missing_ok=True)
            total -= size
