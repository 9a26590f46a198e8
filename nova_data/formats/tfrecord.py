"""TFRecord container (uncompressed) without TensorFlow: framing and masked CRC-32C.

Each record: uint64 length | uint32 masked_crc(length bytes) | data | uint32 masked_crc(data),
little-endian; ``mask(c) = ((c >> 15) | (c << 17)) + 0xa282ead8 mod 2**32``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import google_crc32c

from nova_data.errors import SourceError

__all__ = [
    "crc32c",
    "iter_records",
    "masked_crc32c",
    "read_record_at",
    "read_records",
    "write_records",
]


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli) of ``data``: google-crc32c's C implementation (about 20 GB/s
    here, against 8 MB/s for a table-driven loop in Python: a 2.3 MB WOD-E2E frame is
    checked in 0.1 ms instead of 0.3 s)."""
    return google_crc32c.value(bytes(data))


def masked_crc32c(data: bytes) -> int:
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def write_records(path: Path, records: list[bytes]) -> None:
    """Write ``records`` to ``path`` atomically (temp file, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "wb") as fh:
        for data in records:
            length = struct.pack("<Q", len(data))
            fh.write(length)
            fh.write(struct.pack("<I", masked_crc32c(length)))
            fh.write(data)
            fh.write(struct.pack("<I", masked_crc32c(data)))
    tmp.replace(path)


def read_records(path: Path, *, verify: bool = True) -> Iterator[bytes]:
    """Yield each record's payload; a bad length or CRC raises SourceError naming the offset."""
    for _, data in iter_records(path, verify=verify):
        yield data


def iter_records(path: Path, *, verify: bool = True) -> Iterator[tuple[int, bytes]]:
    """Yield ``(byte offset, payload)`` of each record (offsets for :func:`read_record_at`)."""
    path = Path(path)
    with open(path, "rb") as fh:
        offset = 0
        while True:
            data = _read_one(fh, path, offset, verify)
            if data is None:
                return
            yield offset, data
            offset += 16 + len(data)


def read_record_at(path: Path, offset: int, *, verify: bool = True) -> bytes:
    """The payload of the record that starts at byte ``offset`` of ``path``."""
    path = Path(path)
    with open(path, "rb") as fh:
        fh.seek(offset)
        data = _read_one(fh, path, offset, verify)
    if data is None:
        raise SourceError(f"{path}: no record at byte {offset}")
    return data


def _read_one(fh: BinaryIO, path: Path, offset: int, verify: bool) -> bytes | None:
    """The next record's payload, or None at the end of the file."""
    head = fh.read(12)
    if not head:
        return None
    if len(head) < 12:
        raise SourceError(f"{path}: truncated record header at byte {offset}")
    length_bytes, (length_crc,) = head[:8], struct.unpack("<I", head[8:])
    if verify and masked_crc32c(length_bytes) != length_crc:
        raise SourceError(f"{path}: bad length CRC at byte {offset}")
    (length,) = struct.unpack("<Q", length_bytes)
    data = fh.read(length)
    tail = fh.read(4)
    if len(data) < length or len(tail) < 4:
        raise SourceError(f"{path}: truncated record at byte {offset}")
    if verify and masked_crc32c(data) != struct.unpack("<I", tail)[0]:
        raise SourceError(f"{path}: bad data CRC in the record at byte {offset}")
    return data
