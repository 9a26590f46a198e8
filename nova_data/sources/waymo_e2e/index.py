"""Where every WOD-E2E frame is: one pass over the shards, kept between runs.

A segment's frames are scattered over its split's shards in random order (the release
shuffles them), so a sequence can only be read after every shard has been indexed. The
pass reads each record's 12-byte header (its length CRC checked) and the first bytes of
its payload, where the frame name sits (:func:`protos.frame_name_prefix`), then seeks to
the next record: a 2.3 MB frame costs a few hundred bytes of reading. A record whose
prefix does not hold the name is read whole. Data CRCs are checked when a frame is read
for conversion.

The index is four flat arrays (shard number, byte offset, sequence id, frame index), kept
in ``<cache>/wod-e2e/<key>.npz`` where the key hashes every shard's path, size and mtime;
a changed shard changes the key. It is written to a temporary file and renamed, and a file
that fails to load is rebuilt with a warning, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import struct
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import google_crc32c
import numpy as np
from numpy.typing import NDArray

from nova_data.errors import SourceError
from nova_data.formats.tfrecord import masked_crc32c, read_record_at
from nova_data.sources.waymo_e2e.protos import decode_frame, frame_name_prefix, split_frame_name
from nova_data.storage.cache_dir import cache_root

__all__ = ["FrameIndex", "discover_shards", "index_shards", "split_folder"]

log = logging.getLogger(__name__)
_PREFIX_BYTES = 4096
_INDEX_VERSION = 2  # 2: the arrays carry their CRC-32C
# Shard names of the release (training_<stamps>.tfrecord-NNNNN-of-NNNNN, val_..., test_...)
# and the folder names a user may sort them into.
_SPLIT_PREFIX = (
    ("training", "training"),
    ("train", "training"),
    ("validation", "validation"),
    ("val", "validation"),
    ("testing", "testing"),
    ("test", "testing"),
)
_SHARD_RE = re.compile(r"\.tfrecord(-\d+-of-\d+)?$")


def split_folder(path: Path, root: Path) -> str:
    """Waymo's split folder name (training / validation / testing) of a shard: from its
    file name's prefix, else the nearest parent folder named after a split; "" if none."""
    candidates = [path.name, *(p.name for p in path.relative_to(root).parents if p.name)]
    for name in candidates:
        low = name.lower()
        for prefix, split in _SPLIT_PREFIX:
            if low == prefix or low.startswith(prefix + "_") or low.startswith(prefix + "."):
                return split
    return ""


def discover_shards(root: Path) -> list[Path]:
    """Every ``*.tfrecord`` / ``*.tfrecord-NNNNN-of-NNNNN`` file under ``root``, sorted."""
    return sorted(p for p in Path(root).rglob("*") if p.is_file() and _SHARD_RE.search(p.name))


@dataclass(frozen=True)
class FrameIndex:
    """Per frame: ``shard`` (F,) int32 into ``shards``, ``offset`` (F,) int64 byte offset
    of its record, ``sequence`` (F,) bytes sequence id, ``frame`` (F,) int32 frame index;
    sorted by (sequence, frame index, shard, offset)."""

    shards: tuple[Path, ...]
    shard: NDArray[np.int32]
    offset: NDArray[np.int64]
    sequence: NDArray[np.bytes_]
    frame: NDArray[np.int32]

    def sequences(self) -> list[str]:
        return [s.decode() for s in np.unique(self.sequence)]

    def rows_of(self, sequence: str) -> NDArray[np.intp]:
        """Rows of ``sequence`` in frame-index order (a binary search: the index is sorted)."""
        key = np.bytes_(sequence.encode())
        lo = int(np.searchsorted(self.sequence, key, side="left"))
        hi = int(np.searchsorted(self.sequence, key, side="right"))
        return np.arange(lo, hi)


def _key(root: Path, shards: list[Path]) -> str:
    items = []
    for p in shards:
        st = p.stat()
        items.append([str(p.relative_to(root)), st.st_size, st.st_mtime_ns])
    blob = json.dumps([_INDEX_VERSION, str(root.resolve()), items]).encode()
    return hashlib.sha256(blob).hexdigest()[:32]


def _scan(path: Path) -> list[tuple[int, str, int]]:
    """(byte offset, sequence id, frame index) of every record of one shard."""
    found = []
    size = path.stat().st_size
    if size == 0:  # read as empty, its frames would vanish from their sequences unnoticed
        raise SourceError(f"{path}: 0 bytes: an empty shard (a download cut short?)")
    with open(path, "rb") as fh:
        offset = 0
        while offset < size:
            head = fh.read(12)
            if len(head) < 12:
                raise SourceError(f"{path}: truncated record header at byte {offset}")
            if masked_crc32c(head[:8]) != struct.unpack("<I", head[8:])[0]:
                raise SourceError(f"{path}: bad length CRC at byte {offset}")
            (length,) = struct.unpack("<Q", head[:8])
            if offset + 16 + length > size:
                raise SourceError(f"{path}: truncated record at byte {offset}")
            where = f"{path} at byte {offset}"
            name = frame_name_prefix(fh.read(min(length, _PREFIX_BYTES)))
            if name is None:  # the name is not where protoc puts it: decode the record
                name = decode_frame(read_record_at(path, offset), where).name
            found.append((offset, *split_frame_name(name, where)))
            offset += 16 + length
            fh.seek(offset)
    return found


def _build(shards: list[Path]) -> dict[str, np.ndarray]:
    shard_ids, offsets, seqs, frames = [], [], [], []
    for k, path in enumerate(shards):
        for offset, seq, idx in _scan(path):
            shard_ids.append(k)
            offsets.append(offset)
            seqs.append(seq.encode())
            frames.append(idx)
    arrays = {
        "shard": np.array(shard_ids, np.int32),
        "offset": np.array(offsets, np.int64),
        "sequence": np.array(seqs, dtype="S") if seqs else np.zeros(0, "S1"),
        "frame": np.array(frames, np.int32),
    }
    order = np.lexsort((arrays["offset"], arrays["shard"], arrays["frame"], arrays["sequence"]))
    return {k: v[order] for k, v in arrays.items()}


_ARRAYS = ("shard", "offset", "sequence", "frame")


def _checksum(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """(1,) uint32 CRC-32C over the arrays' bytes, in order: an index edited (rows removed,
    a value changed) no longer matches it."""
    crc = 0
    for k in _ARRAYS:
        crc = google_crc32c.extend(crc, np.ascontiguousarray(arrays[k]).tobytes())
    return np.array([crc], np.uint32)


def _load(path: Path, n_shards: int) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in _ARRAYS}
            stored = z["crc32c"]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        log.warning("%s: unreadable WOD-E2E index (%s); rebuilding it", path, exc)
        return None
    if not np.array_equal(stored, _checksum(arrays)):
        log.warning("%s: WOD-E2E index does not match its checksum; rebuilding it", path)
        return None
    n = {len(v) for v in arrays.values()}
    bad = len(n) != 1 or (len(arrays["shard"]) and arrays["shard"].max() >= n_shards)
    if bad or arrays["sequence"].dtype.kind != "S":
        log.warning("%s: inconsistent WOD-E2E index; rebuilding it", path)
        return None
    return arrays


def index_shards(root: Path, cache_dir: Path | None = None) -> FrameIndex:
    """The index of every shard under ``root``, from the cache when it is current.

    ``cache_dir``: the cache folder (None: :func:`nova_data.storage.cache_dir.cache_root`). A
    cache that cannot be written (a read-only folder) is skipped with a warning.
    """
    root = Path(root)
    shards = discover_shards(root)
    if not shards:
        raise SourceError(
            f"{root}: no WOD-E2E shards (training_*.tfrecord-NNNNN-of-NNNNN, val_*, test_*)"
        )
    folder = cache_root(cache_dir) / "wod-e2e"
    path = folder / f"{_key(root, shards)}.npz"
    arrays = _load(path, len(shards)) if path.exists() else None
    if arrays is None:
        arrays = _build(shards)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / f".{path.stem}.{uuid.uuid4().hex}.npz"
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays, crc32c=_checksum(arrays))
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except OSError as exc:
            log.warning("%s: cannot keep the WOD-E2E index (%s)", folder, exc)
    return FrameIndex(tuple(shards), **arrays)
