"""A JSON array of objects read in chunks of whole records, with each record's byte span.

nuScenes tables are single JSON arrays (trainval's sample_data.json: 2.6 M records,
1.2 GB). :func:`iter_json_chunks` reads such a file in blocks of about ``chunk_bytes``,
cuts each block after the last complete record, decodes the block's records with the
caller's msgspec decoder in one compiled call (only the fields it names) and gives the
file offset and byte length of every record, so that any single record can be read again
by its offset later.

How a block is cut: at a ``}`` followed by ``,`` or ``]``, tried from the block's end.
A cut inside a string or a nested object leaves an unterminated prefix, which the strict
decoder rejects at the block's last byte; such a cut is retried one ``}`` earlier. An
error before the block's end is either a literal that Python's json (the devkit's
reader) accepts and msgspec does not (NaN, Infinity: that block is then read record by
record by Python's json) or a real error, raised as :class:`SourceError` with the file
offset.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from nova_data.errors import SourceError

__all__ = [
    "CHUNK_BYTES",
    "JsonChunk",
    "RecordValidationError",
    "decode_json_file",
    "decode_record",
    "iter_json_chunks",
]

CHUNK_BYTES = 32 << 20
_WS = re.compile(rb"[ \t\r\n]*")
_AFTER_RECORD = re.compile(rb"[ \t\r\n]*[,\]]")
_RAWS = msgspec.json.Decoder(list[msgspec.Raw])
_MAX_CUTS = 64  # cut candidates tried in one block before it is grown
_AT_BYTE = re.compile(r"\(byte (\d+)\)")
_ANY = msgspec.json.Decoder()
_PY_JSON = json.JSONDecoder()
_PY_SEP = re.compile(r"[ \t\r\n]*,[ \t\r\n]*")


class RecordValidationError(SourceError):
    """A record of the right JSON syntax whose fields the decoder refuses."""


@dataclass(frozen=True)
class JsonChunk:
    """Whole records of a JSON array file.

    Attributes:
        offsets: (N,) int64 file offset of each record's ``{``.
        lengths: (N,) int32 byte length of each record, ``{`` to ``}`` inclusive.
        rows: the records decoded by the iterator's decoder (None without one).
    """

    offsets: np.ndarray
    lengths: np.ndarray
    rows: list[Any] | None


def _decode_rows(
    decoder: msgspec.json.Decoder | None,
    body: Any,
    records: list[Any] | None,
    offsets: np.ndarray,
    path: Path,
) -> list[Any] | None:
    """The records of ``body`` (a JSON array) decoded; errors name the record's byte."""
    if decoder is None:
        return None
    try:
        if records is not None:
            return msgspec.convert(records, decoder.type)
        return decoder.decode(body)
    except msgspec.ValidationError as exc:
        where = re.search(r"\$\[(\d+)\]", str(exc))
        at = f" (record at byte {int(offsets[int(where.group(1))])})" if where else ""
        raise RecordValidationError(f"{path}: {exc}{at}") from None
    except msgspec.DecodeError as exc:
        raise SourceError(f"{path}: invalid JSON: {exc}") from None


def _file_offset(exc: msgspec.DecodeError, body_start: int) -> int | None:
    """The file offset an error message points at, or None (truncated input)."""
    match = _AT_BYTE.search(str(exc))
    return None if match is None else body_start + int(match.group(1)) - 1


def _record_spans(body: bytes, lengths: np.ndarray) -> np.ndarray:
    """(N,) int64 start of each record in ``body``, from the records' lengths.

    Between records there is only white space and one comma (the decoder has checked
    the body), so record k + 1 starts at the first ``{`` after record k ends. The gap is
    guessed once and every guessed start checked against that rule at once; where a
    guess fails, the true start is taken and the rest guessed again from there.
    """
    n = len(lengths)
    starts = np.empty(n, np.int64)
    if n == 0:
        return starts
    braces = np.flatnonzero(np.frombuffer(body, np.uint8) == ord("{"))
    k, start = 0, int(braces[0])
    while k < n:
        starts[k] = start
        if k + 1 == n:
            break
        end = start + int(lengths[k])
        gap = int(braces[np.searchsorted(braces, end)]) - end
        guess = start + np.cumsum(lengths[k:-1].astype(np.int64) + gap)  # starts k+1..n-1
        ends = np.concatenate(([end], guess[:-1] + lengths[k + 1 : -1]))
        true = braces[np.searchsorted(braces, ends)]
        bad = np.flatnonzero(true != guess)
        good = len(guess) if len(bad) == 0 else int(bad[0])
        starts[k + 1 : k + 1 + good] = guess[:good]
        if good == len(guess):
            break
        k, start = k + 1 + good, int(true[good])
    return starts


def iter_json_chunks(
    path: Path,
    decoder: msgspec.json.Decoder | None = None,
    chunk_bytes: int = CHUNK_BYTES,
) -> Iterator[JsonChunk]:
    """The records of the JSON array at ``path``, about ``chunk_bytes`` of them at a time.

    ``decoder``: a msgspec decoder of ``list[...]`` that decodes each chunk's records
    (their types checked by it), or None for the byte spans alone. Raises SourceError
    naming the file and byte offset for invalid JSON, a file that is not an array of
    objects, a record the decoder refuses, or a truncated file.
    """
    path = Path(path)
    with open(path, "rb", buffering=0) as fh:
        # The block is decoded in place: the byte before a chunk's first record and the
        # one after its last are set to "[" and "]" for the decoder, then restored. So
        # buf keeps one byte before i (base: file offset of buf[0]).
        buf, base, i, eof = bytearray(b" "), -1, 1, False
        started, need_comma, after_comma = False, False, False

        def more(size: int) -> None:
            nonlocal base, i, eof
            del buf[: i - 1]
            base, i = base + i - 1, 1
            block = fh.read(size)
            eof = not block
            buf.extend(block)

        while True:
            i = _WS.match(buf, i).end()
            if i == len(buf):
                if eof:
                    raise SourceError(f"{path}: truncated JSON (no closing bracket)")
                more(chunk_bytes)
                continue
            c = buf[i]
            if not started:
                if c != ord("["):
                    raise SourceError(
                        f"{path}: expected a JSON array of records at byte {base + i}"
                    )
                started, i = True, i + 1
                continue
            if c == ord(",") and need_comma:
                need_comma, after_comma, i = False, True, i + 1
                continue
            if c == ord("]") and not after_comma:
                rest = bytes(buf[i + 1 :]).strip() + (b"" if eof else fh.read().strip())
                if rest:
                    raise SourceError(f"{path}: data after the array's end at byte {base + i}")
                return
            if c != ord("{") or need_comma:
                raise SourceError(f"{path}: invalid JSON at byte {base + i}: expected a record")
            cut = _cut(path, buf, base, i, eof, decoder)
            if cut is None:  # no whole record in the buffer yet
                if eof:
                    raise SourceError(f"{path}: truncated JSON in the record at byte {base + i}")
                more(max(chunk_bytes, len(buf) - i))
                continue
            end, chunk = cut
            yield chunk
            i, need_comma, after_comma = end, True, False


def _cut(
    path: Path,
    buf: bytearray,
    base: int,
    i: int,
    eof: bool,
    decoder: msgspec.json.Decoder | None,
) -> tuple[int, JsonChunk] | None:
    """(end in buf, chunk) of the records from buf[i] up to the last whole one, or None."""
    j = len(buf)
    for _ in range(_MAX_CUTS):
        j = buf.rfind(b"}", i, j)
        if j < 0:
            return None
        after = _AFTER_RECORD.match(buf, j + 1)
        if after is None or (after.end() == len(buf) and not eof):
            continue  # the byte after this } is not in the buffer yet, or is no separator
        before, behind = buf[i - 1], buf[j + 1]
        buf[i - 1], buf[j + 1] = ord("["), ord("]")
        body = memoryview(buf)[i - 1 : j + 2]
        try:
            try:
                raws = _RAWS.decode(body)
            except msgspec.DecodeError as exc:
                at = _file_offset(exc, base + i)
                if at is not None and at < base + j:
                    buf[i - 1], buf[j + 1] = before, behind
                    return _python_cut(path, buf, base, i, j + 1, decoder)
                continue  # the cut fell inside a string or a nested object
            lengths = np.fromiter(map(len, raws), np.int32, len(raws))
            del raws  # they hold views of ``buf``
            starts = _record_spans(body, lengths)
            view = np.frombuffer(body, np.uint8)
            wrong = (view[starts] != ord("{")) | (view[starts + lengths - 1] != ord("}"))
            if wrong.any():
                at = base + i + int(starts[np.argmax(wrong)]) - 1
                raise SourceError(f"{path}: the record at byte {at} is not an object")
            offsets = starts - 1 + base + i
            rows = _decode_rows(decoder, body, None, offsets, path)
            del view
            return j + 1, JsonChunk(offsets, lengths, rows)
        finally:
            body.release()
            buf[i - 1], buf[j + 1] = before, behind
    return None


def _python_cut(
    path: Path,
    buf: bytearray,
    base: int,
    i: int,
    stop: int,
    decoder: msgspec.json.Decoder | None,
) -> tuple[int, JsonChunk] | None:
    """The whole records of buf[i:stop], decoded one by one by Python's json.

    For what msgspec refuses and Python's json (the devkit's reader) accepts: NaN and
    Infinity literals. A record that is invalid for both raises SourceError naming its
    byte; a record that runs past ``stop`` ends the chunk before it.
    """
    try:
        text = buf[i:stop].decode()
    except UnicodeDecodeError as exc:
        raise SourceError(f"{path}: not valid UTF-8 at byte {base + i + exc.start}") from None
    records, offsets, lengths = [], [], []
    pos, byte_pos, last = 0, base + i, 0
    while pos < len(text):
        try:
            rec, end = _PY_JSON.raw_decode(text, pos)
        except json.JSONDecodeError as exc:
            if exc.pos >= len(text) - 1:
                if not records:
                    return None  # the first record goes on past this block: read more
                break  # the record goes on past this block
            at = byte_pos + _utf8_len(text[pos : exc.pos])
            raise SourceError(f"{path}: invalid JSON at byte {at}: {exc.msg}") from None
        if not isinstance(rec, dict):
            raise SourceError(f"{path}: the record at byte {byte_pos} is not an object")
        length = _utf8_len(text[pos:end])
        records.append(rec)
        offsets.append(byte_pos)
        lengths.append(length)
        byte_pos, last = byte_pos + length, end
        sep = _PY_SEP.match(text, end)
        if sep is None or sep.end() == len(text):
            break
        byte_pos += _utf8_len(sep.group())
        pos = sep.end()
    end = i + _utf8_len(text[:last])
    offsets_array = np.array(offsets, np.int64)
    rows = _decode_rows(decoder, None, records, offsets_array, path)
    return end, JsonChunk(offsets_array, np.array(lengths, np.int32), rows)


def _utf8_len(text: str) -> int:
    return len(text) if text.isascii() else len(text.encode())


def decode_record(raw: bytes) -> Any:
    """One JSON value; NaN and Infinity accepted as Python's json (the devkit's) does.

    Raises ValueError (``msgspec.DecodeError`` or ``json.JSONDecodeError``) when invalid.
    """
    try:
        return _ANY.decode(raw)
    except msgspec.DecodeError:
        return json.loads(raw)


def decode_json_file(path: Path, decoder: msgspec.json.Decoder | None = None) -> Any:
    """A whole (small) JSON file decoded; SourceError names the file and the problem."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise SourceError(f"{path}: file is missing") from None
    try:
        value = decode_record(data)
    except ValueError as exc:
        raise SourceError(f"{path}: invalid JSON: {exc}") from None
    if decoder is None:
        return value
    try:
        return msgspec.convert(value, decoder.type)
    except msgspec.ValidationError as exc:
        raise RecordValidationError(f"{path}: {exc}") from None
