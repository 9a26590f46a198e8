"""The index of a nuScenes version folder's large tables: built once, cached, shared.

trainval's big tables hold 2.6 M sample_data and ego_pose rows and 1.2 M annotations
(2.3-2.8 GB of JSON). The index keeps, per table, what finding a record needs and
nothing of the records themselves: the tokens sorted, each record's byte offset and
length in its JSON file, and for sample_data and sample_annotation the rows of each
sample. It is built once per table fingerprint into a cache folder every build of that
dataroot shares, as NumPy ``.npy`` files. A process keeps the small files and one token
in FENCE of each table in memory and reads the rest by positioned reads (``os.pread``)
of the few elements a lookup needs, so N workers share one copy in the page cache and
each holds what its scene needs; a rerun pays only the opening (reading and checking
the files' sha256).

Files of one index (``<cache>/nuscenes-index/<key>/``; rows in token order):

* ``<table>.token.npy`` (N,) ``S{w}``: tokens, sorted; 32-hex-digit tokens as w = 16 raw
  bytes (any other tokens as their UTF-8 bytes); ``<table>.fence.npy``: every FENCE-th;
* ``<table>.offset.npy`` (N,) int64 and ``<table>.length.npy`` (N,) int32: the record's
  byte span in ``<table>.json``;
* ``sample_data.calib.npy`` (N,) int32: row of the record's calibrated sensor in
  ``calibrated_sensor.token.npy`` (-1: none);
* ``<table>.by_sample.npy`` (M,) int32 and ``<table>.by_sample_start.npy`` (S + 1,) int64
  for sample_data and sample_annotation: rows of sample row s are
  ``by_sample[start[s]:start[s + 1]]``, in token order;
* ``index.json``: what it was built from (format, table fingerprints, token codec, row
  counts) and each file's size and sha256, checked whenever the index is opened.

The key is a hash of the fingerprints of the six tables the index is made of: each file's
size, mtime and the sha256 of its first and last MiB (``quick``), or of all its bytes
(``full``). An index is written to a temporary folder and renamed into place, so a reader
sees a whole index or none; an index that fails its check is discarded with a warning and
rebuilt.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import subprocess
import sys
from operator import attrgetter
from pathlib import Path
from typing import Annotated, Any

import msgspec
import numpy as np

from nova_data.errors import ConfigError, SourceError
from nova_data.sources.nuscenes.json_chunks import (
    CHUNK_BYTES,
    RecordValidationError,
    decode_json_file,
    iter_json_chunks,
)
from nova_data.storage.cache_dir import (
    CorruptCacheError,
    discard_folder,
    file_fingerprint,
    file_stamp,
    publish_folder,
    read_verified,
)

__all__ = ["FINGERPRINTS", "INDEX_FORMAT", "TableIndex", "table_fingerprint"]

log = logging.getLogger(__name__)
INDEX_FORMAT = 3  # 3: files checked by CRC-32C (2: by sha256)
FINGERPRINTS = ("quick", "full")
FENCE = 512  # every FENCE-th token is kept in memory: a lookup reads one block of tokens
# Index files a process reads whole: the fences and what has a row per sample or per
# calibrated sensor (some 44 bytes a sample: 1.5 MB for trainval); every array with a row
# per sample_data, ego_pose, annotation or instance is read element by element.
_WHOLE = ("sample.", "calibrated_sensor.")
_WHOLE_SUFFIXES = (".fence.npy", ".by_sample_start.npy")
_EXIT_NOT_HEX = 3  # exit status of an indexing child that met a token the hex codec refuses
# Token fields kept per indexed table (besides its token and byte span), each as the row
# of the token in its own table; sample comes first: the others' rows refer to it.
INDEXED = {
    "sample": {},
    "instance": {},
    "ego_pose": {},
    "sample_data": {"sample_token": str, "calibrated_sensor_token": str},
    "sample_annotation": {"sample_token": str},
}
_SOURCES = (*INDEXED, "calibrated_sensor")
_GROUPED = ("sample_data", "sample_annotation")


class _NotHexError(Exception):
    """A token is not 2 * width hex digits: the index is rebuilt with the text codec."""


# What identifies a table's content (size, mtime, sha256 of its ends or of all of it).
table_fingerprint = file_fingerprint


class _Codec:
    """Tokens to fixed-width bytes: ``hex`` (2 * width hex digits) or ``text`` (UTF-8)."""

    def __init__(self, kind: str, width: int) -> None:
        self.kind, self.width = kind, width

    def column(self, tokens: list[str], path: Path) -> np.ndarray:
        """(N,) ``S{width}`` stored tokens; _NotHexError: the hex codec cannot hold one."""
        if self.kind == "hex":
            joined = "".join(tokens)
            try:
                raw = bytes.fromhex(joined)
            except ValueError:
                raise _NotHexError from None
            # fromhex skips white space and reads upper case: neither reads back as written.
            # Lengths are checked by the decoder (_decoder); this catches the rest.
            if len(raw) != self.width * len(tokens) or joined != joined.lower():
                raise _NotHexError
            return np.frombuffer(raw, f"S{self.width}")
        encoded = [t.encode() for t in tokens]
        if any(b"\0" in t for t in encoded):
            raise SourceError(f"{path}: a token holds a NUL character")
        return np.array(encoded, dtype="S") if encoded else np.zeros(0, "S1")

    def query(self, token: str) -> bytes | None:
        """The stored form of ``token``, or None when no stored token can equal it."""
        if not isinstance(token, str):
            return None
        if self.kind == "hex":
            if len(token) != 2 * self.width or token != token.lower():
                return None
            try:
                return bytes.fromhex(token)
            except ValueError:
                return None
        raw = token.encode()
        return raw if b"\0" not in raw else None


def _first_token(folder: Path) -> str:
    for chunk in iter_json_chunks(folder / "sample.json", _decoder("sample", None)):
        if chunk.rows:
            return chunk.rows[0].token
    return "0" * 32


def _decoder(table: str, codec: _Codec | None) -> msgspec.json.Decoder:
    """Decoder of a table's indexed fields; with the hex codec, token fields must have its
    length (checked while decoding; a refusal makes the index use the text codec)."""
    token: Any = str
    if codec is not None and codec.kind == "hex":
        digits = 2 * codec.width
        token = Annotated[str, msgspec.Meta(min_length=digits, max_length=digits)]
    columns = INDEXED.get(table, {})
    kinds = {name: (token if kind is str else kind) for name, kind in columns.items()}
    fields = [("token", token), *kinds.items()]
    return msgspec.json.Decoder(list[msgspec.defstruct(f"_{table}_row", fields)])


def _lookup(sorted_tokens: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(K,) int32 row of each key in ``sorted_tokens``, -1 where it is absent."""
    if len(sorted_tokens) == 0:
        return np.full(len(keys), -1, np.int32)
    rows = np.searchsorted(sorted_tokens, keys)
    rows = np.minimum(rows, len(sorted_tokens) - 1)
    found = sorted_tokens[rows] == keys  # array comparison: both sides NUL-padded alike
    return np.where(found, rows, -1).astype(np.int32)


def _groups(rows: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(by, start): rows grouped by owner row (``rows[i]``, -1: none), stable."""
    order = np.argsort(rows, kind="stable").astype(np.int32)
    order = order[rows[order] >= 0]
    counts = np.bincount(rows[rows >= 0], minlength=count)
    return order, np.concatenate(([0], np.cumsum(counts))).astype(np.int64)


def _sort_order(tokens: np.ndarray) -> np.ndarray:
    """Stable argsort of stored tokens; 16-byte ones as two big-endian integers (faster)."""
    if tokens.dtype.itemsize != 16 or len(tokens) == 0:
        return np.argsort(tokens, kind="stable")
    words = tokens.view(">u8").reshape(-1, 2)
    hi = words[:, 0].astype(np.uint64)
    order = np.argsort(hi, kind="stable")
    sorted_hi = hi[order]
    if np.any(sorted_hi[1:] == sorted_hi[:-1]):  # ties in the first 8 bytes: sort by all 16
        return np.lexsort((words[:, 1].astype(np.uint64), hi))
    return order


def _build_table(
    folder: Path, dest: Path, table: str, codec: _Codec, chunk_bytes: int, fence: int
) -> dict[str, Any]:
    """Write the index files of one table into ``dest``; returns its summary.

    sample_data and sample_annotation read ``sample.token.npy`` (written first) and
    sample_data ``calibrated_sensor.token.npy``, to keep those tokens as rows.
    """
    path = folder / f"{table}.json"
    others = {}
    if table != "sample":
        others["sample_token"] = np.load(dest / "sample.token.npy", allow_pickle=False)
        others["calibrated_sensor_token"] = np.load(
            dest / "calibrated_sensor.token.npy", allow_pickle=False
        )
    parts: dict[str, list[np.ndarray]] = {"token": [], "offset": [], "length": []}
    parts.update({name: [] for name in INDEXED[table]})
    try:
        for chunk in iter_json_chunks(path, _decoder(table, codec), chunk_bytes):
            rows = chunk.rows
            parts["token"].append(codec.column(list(map(attrgetter("token"), rows)), path))
            parts["offset"].append(chunk.offsets)
            parts["length"].append(chunk.lengths)
            for name in INDEXED[table]:  # a token of another table, kept as its row there
                values = list(map(attrgetter(name), rows))
                parts[name].append(_lookup(others[name], codec.column(values, path)))
            del rows
    except RecordValidationError:
        if codec.kind == "hex":
            raise _NotHexError from None
        raise
    tokens = _concat(parts.pop("token"), "S1")
    order = _sort_order(tokens)
    tokens = tokens[order]
    dup = np.flatnonzero(tokens[1:] == tokens[:-1])
    if len(dup):
        offset = int(np.concatenate(parts["offset"])[order[dup[0]]])
        raise SourceError(f"{path}: token of the record at byte {offset} is not unique")
    _save(dest, f"{table}.token", tokens)
    _save(dest, f"{table}.fence", tokens[::fence])
    for name, dtype in (("offset", np.int64), ("length", np.int32)):
        _save(dest, f"{table}.{name}", _concat(parts.pop(name), dtype)[order])
    summary = {"rows": len(tokens), "token_bytes": tokens.dtype.itemsize, "fence": fence}
    if table == "sample_data":
        calib_rows = _concat(parts.pop("calibrated_sensor_token"), np.int32)[order]
        _save(dest, "sample_data.calib", calib_rows)
        summary["no_calibrated_sensor"] = int(np.sum(calib_rows < 0))
    if table in _GROUPED:
        owner = _concat(parts.pop("sample_token"), np.int32)[order]
        by, start = _groups(owner, len(others["sample_token"]))
        _save(dest, f"{table}.by_sample", by)
        _save(dest, f"{table}.by_sample_start", start)
        summary["no_sample"] = int(np.sum(owner < 0))
    return summary


def _build(folder: Path, dest: Path, codec: _Codec, chunk_bytes: int) -> dict[str, Any]:
    """Write the index files of ``folder`` into ``dest``; returns the table summaries.

    sample (small, and the others' rows refer to it) is indexed first; the other tables
    are indexed by two processes at once where there are two CPUs (the tables are
    independent, and the build is a one-off that a user waits for).
    """
    calib_path = folder / "calibrated_sensor.json"
    try:
        calib_rows = decode_json_file(calib_path, _decoder("calibrated_sensor", codec))
    except RecordValidationError:
        if codec.kind == "hex":
            raise _NotHexError from None
        raise
    calib_tokens = np.sort(codec.column([r.token for r in calib_rows], calib_path))
    _save(dest, "calibrated_sensor.token", calib_tokens)
    summary = {"sample": _build_table(folder, dest, "sample", codec, chunk_bytes, FENCE)}
    rest = sorted(
        (t for t in INDEXED if t != "sample"),
        key=lambda t: -(folder / f"{t}.json").stat().st_size,
    )
    if (os.cpu_count() or 1) < 2:
        for table in rest:
            summary[table] = _build_table(folder, dest, table, codec, chunk_bytes, FENCE)
        return summary
    # Two groups of about equal bytes (largest table first); the second in a child
    # process (a subprocess, not multiprocessing: that would re-run a user's script).
    groups: list[list[str]] = [[], []]
    sizes = [0, 0]
    for table in rest:
        k = int(sizes[1] < sizes[0])
        groups[k].append(table)
        sizes[k] += (folder / f"{table}.json").stat().st_size
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            __name__,
            str(folder),
            str(dest),
            codec.kind,
            str(codec.width),
            str(chunk_bytes),
            str(FENCE),
            *groups[1],
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for table in groups[0]:
            summary[table] = _build_table(folder, dest, table, codec, chunk_bytes, FENCE)
    finally:
        out, err = child.communicate()
    if child.returncode == _EXIT_NOT_HEX:
        raise _NotHexError
    if child.returncode:
        lines = err.strip().splitlines()
        raise SourceError(lines[-1] if lines else f"indexing {groups[1]} failed")
    report = json.loads(out)
    summary.update(report["tables"])
    summary["indexing_child"] = {"tables": groups[1], "peak_rss_mb": report["peak_rss_mb"]}
    return summary


def _child_main(argv: list[str]) -> int:
    """Index the tables named in ``argv`` (see _build); prints their summaries as JSON."""
    folder, dest, kind, width, chunk_bytes, fence, *tables = argv
    codec = _Codec(kind, int(width))
    try:
        done = {
            t: _build_table(Path(folder), Path(dest), t, codec, int(chunk_bytes), int(fence))
            for t in tables
        }
    except _NotHexError:
        return _EXIT_NOT_HEX
    except SourceError as exc:
        sys.stderr.write(f"{exc}\n")
        return 1
    from nova_data.engine import peak_rss_mb

    sys.stdout.write(json.dumps({"tables": done, "peak_rss_mb": peak_rss_mb()}))
    return 0


def _concat(parts: list[np.ndarray], dtype) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype)


def _save(dest: Path, name: str, array: np.ndarray) -> None:
    np.save(dest / f"{name}.npy", np.ascontiguousarray(array), allow_pickle=False)


def _held_whole(name: str) -> bool:
    return name.startswith(_WHOLE) or name.endswith(_WHOLE_SUFFIXES)


class _NpyFile:
    """A 1-D ``.npy`` file read by positioned reads: the page cache is shared by every
    process, and a process holds only the elements it asked for.

    (Memory-mapping these files was measured: every lookup's page faults map the
    kernel's read-around window into the process, ~6 MB per binary search here, so each
    worker's RSS grew towards the whole index.)
    """

    def __init__(self, path: Path) -> None:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
            self.header = fh.tell()
        if len(shape) != 1 or dtype.hasobject:
            raise CorruptCacheError(f"{path.name} is not a 1-D array of plain values")
        self.path, self.dtype, self.size = path, dtype, shape[0]
        # A file object (not a bare descriptor): it is closed when the index is dropped.
        self._fh = open(path, "rb", buffering=0)  # noqa: SIM115

    def __len__(self) -> int:
        return self.size

    def read(self, start: int, count: int) -> np.ndarray:
        """Elements ``start`` to ``start + count`` (clipped to the array)."""
        start, stop = max(start, 0), min(start + count, self.size)
        if stop <= start:
            return np.zeros(0, self.dtype)
        item = self.dtype.itemsize
        raw = os.pread(self._fh.fileno(), (stop - start) * item, self.header + start * item)
        if len(raw) != (stop - start) * item:
            raise CorruptCacheError(f"{self.path.name} is shorter than its header says")
        return np.frombuffer(raw, self.dtype)

    def take(self, rows: np.ndarray) -> np.ndarray:
        """Elements at ``rows``: one read of their span when it is short, else one each."""
        rows = np.asarray(rows, np.int64)
        if len(rows) == 0:
            return np.zeros(0, self.dtype)
        low, high = int(rows.min()), int(rows.max())
        if high - low < 4 * len(rows) + 64:
            return self.read(low, high - low + 1)[rows - low]
        return np.concatenate([self.read(int(r), 1) for r in rows])

    def close(self) -> None:
        self._fh.close()


def _check_meta(meta: dict[str, Any]) -> None:
    """CorruptCacheError unless index.json lists its files (plain names, each with its
    checksum) and summarises every indexed table: what opening the index relies on."""
    files, summary = meta.get("files"), meta.get("summary")
    if not isinstance(files, dict) or not files:
        raise CorruptCacheError("index.json lists no files")
    for name, want in files.items():
        plain = isinstance(name, str) and "/" not in name and name not in (".", "..")
        if not plain or not name.endswith(".npy") or not isinstance(want, dict):
            raise CorruptCacheError(f"index.json lists {name!r}, not an index file")
    if not isinstance(summary, dict) or not all(isinstance(summary.get(t), dict) for t in INDEXED):
        raise CorruptCacheError("index.json does not summarise every table")
    codec = meta.get("codec")
    if not isinstance(codec, dict) or not {"kind", "width"} <= set(codec):
        raise CorruptCacheError("index.json names no token codec")


class TableIndex:
    """The opened index of one version folder (see the module doc for the files)."""

    def __init__(
        self,
        path: Path,
        meta: dict[str, Any],
        arrays: dict[str, Any],
        stamps: dict[str, list[int]] | None = None,
    ) -> None:
        self.path, self.meta, self._a = path, meta, arrays  # name -> array or _NpyFile
        # The file_stamp of each file as it was verified: what a worker of the same build
        # passes to open(verified=...) instead of hashing the files again.
        self.stamps = stamps or {}
        self._codec = _Codec(meta["codec"]["kind"], meta["codec"]["width"])

    @classmethod
    def open(
        cls,
        folder: Path,
        cache_dir: Path,
        fingerprint: str = "quick",
        *,
        chunk_bytes: int = CHUNK_BYTES,
        verified: dict[str, list[int]] | None = None,
    ) -> TableIndex:
        """The index of the version folder ``folder``, from ``cache_dir`` or built there.
        ``verified``: the ``stamps`` of the same index opened by another process of this
        build (the driver); its files that still have those stamps are not hashed again."""
        if fingerprint not in FINGERPRINTS:
            raise ConfigError(f"index fingerprint: {fingerprint!r} is not one of {FINGERPRINTS}")
        folder = Path(folder)
        prints = {t: table_fingerprint(folder / f"{t}.json", fingerprint) for t in _SOURCES}
        key_text = json.dumps({"format": INDEX_FORMAT, "tables": prints}, sort_keys=True)
        key = hashlib.sha256(key_text.encode()).hexdigest()[:32]
        root = Path(cache_dir) / "nuscenes-index"
        path = root / key
        if (path / "index.json").is_file():
            try:
                return cls._load(path, prints, verified)
            except CorruptCacheError as exc:
                log.warning("%s: %s; rebuilding the table index", path, exc)
                discard_folder(path, "table index")
        _write(folder, root, key, prints, chunk_bytes)
        return cls._load(path, prints)

    @classmethod
    def _load(
        cls, path: Path, prints: dict[str, Any], verified: dict[str, list[int]] | None = None
    ) -> TableIndex:
        """The index in ``path`` (CorruptCacheError for anything but a whole, current one:
        the caller rebuilds it)."""
        try:
            meta = json.loads((path / "index.json").read_text())
        except (OSError, ValueError) as exc:
            raise CorruptCacheError(f"index.json unreadable ({exc})") from None
        if not isinstance(meta, dict):
            raise CorruptCacheError("index.json is not an object")
        if meta.get("format") != INDEX_FORMAT or meta.get("tables") != prints:
            raise CorruptCacheError("index.json does not describe these tables")
        _check_meta(meta)
        arrays: dict[str, np.ndarray | _NpyFile] = {}
        stamps: dict[str, list[int]] = {}
        for name, want in meta["files"].items():
            whole = _held_whole(name)
            stamp = (verified or {}).get(name)
            data = read_verified(path, name, want, keep=whole, verified_stamp=stamp)
            file = path / name
            stamps[name] = file_stamp(file)
            key = name.removesuffix(".npy")
            try:
                if whole:
                    arrays[key] = np.load(io.BytesIO(data), allow_pickle=False)
                else:
                    arrays[key] = _NpyFile(file)
            except ValueError as exc:
                raise CorruptCacheError(f"{name} is not a NumPy array file ({exc})") from None
        return cls(path, meta, arrays, stamps)

    def rows(self, table: str) -> int:
        return len(self._a[f"{table}.token"])

    def _take(self, name: str, rows: np.ndarray) -> np.ndarray:
        column = self._a[name]
        if isinstance(column, _NpyFile):
            return column.take(rows)
        return column[np.asarray(rows, np.int64)]

    def _slice(self, name: str, start: int, stop: int) -> np.ndarray:
        column = self._a[name]
        if isinstance(column, _NpyFile):
            return column.read(start, stop - start)
        return column[start:stop]

    def find(self, table: str, token: str) -> int | None:
        """Row (token order) of ``token`` in ``table``, or None."""
        key = self._codec.query(token)
        if f"{table}.fence" in self._a:
            fence, step = self._a[f"{table}.fence"], self.meta["summary"][table]["fence"]
        else:  # calibrated_sensor: no fences, searched whole (it is small)
            fence, step = self._slice(f"{table}.token", 0, 1), max(self.rows(table), 1)
        if key is None or len(fence) == 0 or len(key) > fence.itemsize:
            return None
        probe = np.array([key], dtype=fence.dtype)
        block = int(np.searchsorted(fence, probe[0], side="right")) - 1
        if block < 0:
            return None
        tokens = self._slice(f"{table}.token", block * step, (block + 1) * step)
        i = int(np.searchsorted(tokens, probe[0]))
        # Compared as arrays: a scalar of an S array loses its trailing NUL bytes.
        found = i < len(tokens) and bool(tokens[i : i + 1] == probe)
        return block * step + i if found else None

    def find_whole(self, table: str, tokens: list[str]) -> np.ndarray:
        """(N,) int64 rows (token order) of ``tokens`` in ``table``, -1 where absent: one
        search over the whole token column, read at once, for a small table
        (calibrated_sensor: 10,200 rows at trainval size), where :meth:`find` per token
        costs ~20 us each."""
        column = self._slice(f"{table}.token", 0, self.rows(table))
        width = column.itemsize
        keys = [self._codec.query(t) for t in tokens]
        ok = np.array([k is not None and len(k) <= width for k in keys], bool)
        probe = np.array([k if good else b"" for k, good in zip(keys, ok)], dtype=column.dtype)
        if len(column) == 0:
            return np.full(len(tokens), -1, np.int64)
        rows = np.minimum(np.searchsorted(column, probe), len(column) - 1)
        # Compared byte for byte: S comparisons ignore trailing NUL bytes.
        same = (
            column[rows].view(np.uint8).reshape(-1, width)
            == probe.view(np.uint8).reshape(-1, width)
        ).all(axis=1)
        return np.where(ok & same, rows, -1).astype(np.int64)

    def tokens(self, table: str, rows: np.ndarray) -> list[str]:
        """The tokens of rows ``rows`` of ``table``, as the tables write them."""
        stored = np.ascontiguousarray(self._take(f"{table}.token", rows))
        if self._codec.kind == "hex":
            digits = stored.view(np.uint8).tobytes().hex()
            step = 2 * stored.itemsize
            return [digits[i : i + step] for i in range(0, len(digits), step)]
        return [bytes(t).decode() for t in stored]

    def span(self, table: str, row: int) -> tuple[int, int]:
        """(byte offset, byte length) of row ``row``'s record in ``<table>.json``."""
        offset = self._slice(f"{table}.offset", row, row + 1)
        length = self._slice(f"{table}.length", row, row + 1)
        return int(offset[0]), int(length[0])

    def of_sample(self, table: str, sample_row: int) -> np.ndarray:
        """Rows of ``table`` (sample_data or sample_annotation) of sample row ``sample_row``."""
        start = self._slice(f"{table}.by_sample_start", sample_row, sample_row + 2)
        return self._slice(f"{table}.by_sample", int(start[0]), int(start[1])).astype(np.int64)

    def calibration_row(self, sd_rows: np.ndarray) -> np.ndarray:
        """Row in the sorted calibrated_sensor tokens of each sample_data row (-1: none)."""
        return self._take("sample_data.calib", sd_rows)

    def close(self) -> None:
        for column in self._a.values():
            if isinstance(column, _NpyFile):
                column.close()


def _write(folder: Path, root: Path, key: str, prints: dict[str, Any], chunk_bytes: int) -> None:
    """Build the index into a temporary folder beside its place and rename it there."""

    def fill(tmp: Path) -> dict[str, Any]:
        log.info("indexing the tables of %s into %s", folder, root / key)
        try:
            codec = _Codec("hex", len(_first_token(folder)) // 2 or 16)
            summary = _build(folder, tmp, codec, chunk_bytes)
        except _NotHexError:
            for stale in tmp.iterdir():
                stale.unlink()
            codec = _Codec("text", 0)
            summary = _build(folder, tmp, codec, chunk_bytes)
        width = max(summary[t]["token_bytes"] for t in INDEXED)
        return {
            "format": INDEX_FORMAT,
            "folder": str(folder.resolve()),
            "tables": prints,
            "codec": {"kind": codec.kind, "width": width if codec.kind == "text" else codec.width},
            "summary": summary,
        }

    if publish_folder(root, key, fill, "index.json", "nuScenes table index"):
        _drop_stale(root, key, str(folder.resolve()))


def _drop_stale(root: Path, key: str, folder: str) -> None:
    """Delete older indexes of the same version folder (its tables have changed since)."""
    for other in root.iterdir():
        if other.name == key or other.name.startswith("."):
            continue
        try:
            meta = json.loads((other / "index.json").read_text())
        except (OSError, ValueError):
            continue  # not an index of this format: left alone
        if meta.get("folder") == folder:
            log.info("%s: removing the index of an older version of these tables", other)
            discard_folder(other, "table index")


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
