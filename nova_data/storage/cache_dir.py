"""Where nova-data keeps what it can rebuild (table indexes, parsed maps), and how.

A cached folder is written to a temporary folder beside its place, every file fsynced and
listed with its size and CRC-32C in a JSON file, then renamed into place: a reader sees a
whole folder or none. :func:`read_verified` is how a reader opens one: a file that does
not match its listing raises :class:`CorruptCacheError` (the caller discards and rebuilds).

CRC-32C, not a cryptographic hash: what a cache file has to be checked against is a
crash, a truncation or a flipped bit, which a 32-bit CRC catches (all bursts up to 32
bits, any other damage but for one time in 4 billion), and the 200 MB of a trainval-size
table index check in ~30 ms instead of ~160 ms with sha256 (google-crc32c, 13.7 GB/s
against 1.6 GB/s here), time every build's driver spends before its first scene. A
cache is rebuilt, not trusted, on any mismatch; it is no defence against someone who can
write to the cache folder, and was never meant to be.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import google_crc32c

from nova_data.errors import ConfigError

__all__ = [
    "CorruptCacheError",
    "cache_root",
    "crc32c_file",
    "discard_folder",
    "file_fingerprint",
    "file_stamp",
    "publish_folder",
    "read_verified",
    "sha256_file",
]

log = logging.getLogger(__name__)
_EDGE = 1 << 20  # bytes hashed at each end of a file by the quick fingerprint
_BLOCK = 1 << 20  # hashing reads: a bounded buffer, not a whole file


def cache_root(override: Path | str | None = None) -> Path:
    """``override``, else ``$XDG_CACHE_HOME/nova-data``, else ``~/.cache/nova-data``.

    An empty XDG_CACHE_HOME counts as unset, as the XDG base-directory spec says.
    """
    if override is not None:
        return Path(override)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "nova-data"


class CorruptCacheError(Exception):
    """A cached folder that cannot be trusted (reason in the message)."""


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(_BLOCK):
            digest.update(block)
    return digest.hexdigest()


def crc32c_file(path: Path) -> str:
    """CRC-32C of the file at ``path``, 8 hex digits, read in blocks."""
    crc = 0
    with open(path, "rb") as fh:
        while block := fh.read(_BLOCK):
            crc = google_crc32c.extend(crc, block)
    return f"{crc:08x}"


def file_fingerprint(path: Path, mode: str = "quick") -> dict[str, Any]:
    """What identifies a source file's content: size, mtime and the sha256 of its first
    and last MiB (``quick``) or of all its bytes (``full``)."""
    st = path.stat()
    if mode == "full":
        return {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": sha256_file(path)}
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        digest.update(fh.read(_EDGE))
        if st.st_size > _EDGE:
            fh.seek(max(st.st_size - _EDGE, _EDGE))
            digest.update(fh.read(_EDGE))
    return {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns, "edges_sha256": digest.hexdigest()}


def discard_folder(path: Path, what: str) -> None:
    """Move a bad cached folder aside (readers may still hold its files) and delete it."""
    aside = path.with_name(f".bad-{path.name}-{uuid.uuid4().hex[:8]}")
    try:
        path.rename(aside)
    except FileNotFoundError:
        return  # another process discarded it first
    except OSError as exc:
        raise ConfigError(
            f"{path}: cannot remove this {what} ({exc.strerror}); "
            "delete it or pass --index-cache DIR (a writable folder)"
        ) from None
    shutil.rmtree(aside)


def publish_folder(
    root: Path, key: str, fill: Callable[[Path], dict[str, Any]], meta_name: str, what: str
) -> bool:
    """Build ``root/key`` atomically: ``fill(tmp)`` writes the files into ``tmp`` and
    returns the metadata, written as ``meta_name`` with ``files`` (name -> bytes, sha256)
    added. False when another process published the same key first (its copy is kept)."""
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = root / f".tmp-{key}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
    except OSError as exc:
        raise ConfigError(
            f"{root}: cannot write the {what} there ({exc.strerror}); "
            "pass --index-cache DIR (a writable folder)"
        ) from None
    try:
        meta = fill(tmp)
        files = {}
        for file in sorted(tmp.iterdir()):
            with open(file, "rb") as fh:
                os.fsync(fh.fileno())
            files[file.name] = {"bytes": file.stat().st_size, "crc32c": crc32c_file(file)}
        with open(tmp / meta_name, "w") as fh:
            fh.write(json.dumps({**meta, "files": files}, indent=1, sort_keys=True))
            fh.flush()
            os.fsync(fh.fileno())
        try:
            tmp.rename(root / key)
        except OSError:
            if not (root / key / meta_name).is_file():
                raise
            shutil.rmtree(tmp)  # another process published the same key first
            return False
        return True
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def file_stamp(file: Path) -> list[int]:
    """What identifies one published file on this machine: inode, size, and modification
    and change times (ns). A cache file is never written in place (a folder is published
    by a rename), so the same stamp is the same bytes."""
    st = file.stat()
    return [st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def read_verified(
    path: Path,
    name: str,
    want: dict[str, Any],
    *,
    keep: bool = True,
    verified_stamp: list[int] | None = None,
) -> bytes:
    """The bytes of ``path/name``, which must have the listed ``bytes`` and ``crc32c``
    (CorruptCacheError otherwise). ``keep=False``: check by a streamed CRC and return
    b"" (a large file read later in parts). ``verified_stamp``: the :func:`file_stamp` the
    file had when another process of this build hashed it; a file with that stamp is not
    hashed again."""
    file = path / name
    try:
        size = file.stat().st_size
    except OSError:
        raise CorruptCacheError(f"{name} is missing") from None
    if size != want["bytes"]:
        raise CorruptCacheError(f"{name} is {size} bytes, not {want['bytes']} (truncated?)")
    data = file.read_bytes() if keep else b""
    if verified_stamp is not None and file_stamp(file) == verified_stamp:
        return data
    digest = f"{google_crc32c.value(data):08x}" if keep else crc32c_file(file)
    if digest != want.get("crc32c"):
        raise CorruptCacheError(f"{name} does not match its CRC-32C (changed or damaged)")
    return data
