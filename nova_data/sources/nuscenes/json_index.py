"""Byte-offset index over a JSON array of objects: records are parsed on demand.

nuScenes trainval's sample_data.json holds 2.6 M records; loading it as Python dicts (as
the devkit does) needs gigabytes. :class:`JsonTable` streams the file once, keeps each
record's byte offset and length plus a few requested key fields, and parses a record only
when asked for it. Memory: ~30 bytes per record plus the key fields kept.
"""

from __future__ import annotations

import codecs
import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nova_data.errors import SourceError

__all__ = ["JsonTable", "iter_json_array"]

_CHUNK = 8 << 20
_DECODER = json.JSONDecoder()
_SKIP = " \t\r\n,"


def _nbytes(text: str) -> int:
    return len(text) if text.isascii() else len(text.encode())


def iter_json_array(path: Path) -> Iterator[tuple[int, int, dict[str, Any]]]:
    """Yield (byte offset, byte length, record) for each object of the JSON array at ``path``."""
    path = Path(path)
    decoder = codecs.getincrementaldecoder("utf-8")()
    with open(path, "rb") as fh:
        buf, pos, byte_pos, eof, started = "", 0, 0, False, False

        def fill() -> None:
            nonlocal buf, pos, eof
            raw = fh.read(_CHUNK)
            try:
                text = decoder.decode(raw, final=not raw)
            except UnicodeDecodeError as exc:
                raise SourceError(f"{path}: not valid UTF-8 near byte {byte_pos}") from exc
            eof = not raw
            buf, pos = buf[pos:] + text, 0

        while True:
            while True:
                while pos < len(buf) and buf[pos] in _SKIP:
                    byte_pos += 1
                    pos += 1
                if pos < len(buf) or eof:
                    break
                fill()
            if pos >= len(buf):
                raise SourceError(f"{path}: truncated JSON (no closing bracket)")
            if not started:
                if buf[pos] != "[":
                    raise SourceError(f"{path}: expected a JSON array of records")
                started, pos, byte_pos = True, pos + 1, byte_pos + 1
                continue
            if buf[pos] == "]":
                return
            try:
                record, end = _DECODER.raw_decode(buf, pos)
            except json.JSONDecodeError as exc:
                if eof:
                    raise SourceError(
                        f"{path}: invalid JSON at byte {byte_pos}: {exc.msg}"
                    ) from exc
                fill()
                continue
            length = _nbytes(buf[pos:end])
            if not isinstance(record, dict):
                raise SourceError(f"{path}: record at byte {byte_pos} is not an object")
            yield byte_pos, length, record
            byte_pos += length
            pos = end


class JsonTable:
    """Random access by token to the records of one nuScenes table file.

    ``keys`` names record fields kept in memory (as strings) for :meth:`rows_where`.
    """

    def __init__(self, path: Path, keys: Sequence[str] = ()) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise SourceError(f"{self.path}: table file is missing")
        tokens, offsets, lengths = [], [], []
        columns: dict[str, list[Any]] = {k: [] for k in keys}
        for offset, length, rec in iter_json_array(self.path):
            if "token" not in rec:
                raise SourceError(f"{self.path}: record at byte {offset} has no token")
            tokens.append(rec["token"])
            offsets.append(offset)
            lengths.append(length)
            for k in keys:
                columns[k].append(rec.get(k))
        order = np.argsort(np.array(tokens, dtype=object).astype(str), kind="stable")
        self._tokens = np.array(tokens, dtype=str)[order]
        self._offsets = np.array(offsets, np.int64)[order]
        self._lengths = np.array(lengths, np.int64)[order]
        self._columns = {k: [v[i] for i in order] for k, v in columns.items()}
        self._groups: dict[str, dict[Any, np.ndarray]] = {}
        self._fh = None

    def __len__(self) -> int:
        return len(self._tokens)

    def __contains__(self, token: str) -> bool:
        i = np.searchsorted(self._tokens, token)
        return bool(i < len(self._tokens) and self._tokens[i] == token)

    def _read(self, i: int) -> dict[str, Any]:
        if self._fh is None:
            self._fh = open(self.path, "rb")  # noqa: SIM115 - kept open for random access
        self._fh.seek(int(self._offsets[i]))
        return json.loads(self._fh.read(int(self._lengths[i])))

    def get(self, token: str, *, referrer: str = "") -> dict[str, Any]:
        """The record with ``token``; SourceError names the table, token and referrer."""
        i = int(np.searchsorted(self._tokens, token))
        if i >= len(self._tokens) or self._tokens[i] != token:
            via = f" (referenced by {referrer})" if referrer else ""
            raise SourceError(f"{self.path.name}: no record with token {token!r}{via}")
        return self._read(i)

    def rows_where(self, key: str, value: Any) -> list[dict[str, Any]]:
        """All records whose kept field ``key`` equals ``value``, in token order."""
        if key not in self._groups:
            groups: dict[Any, list[int]] = {}
            for i, v in enumerate(self._columns[key]):
                groups.setdefault(v, []).append(i)
            self._groups[key] = {k: np.array(v) for k, v in groups.items()}
        return [self._read(int(i)) for i in self._groups[key].get(value, [])]

    def column(self, key: str) -> list[Any]:
        return self._columns[key]

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
