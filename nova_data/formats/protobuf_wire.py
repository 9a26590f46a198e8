"""Protocol-buffer wire format: a small encoder and a lazy decoder, no generated code.

Only what Waymo's ``Frame`` needs: varints (wire type 0), 64-bit (1), length-delimited
(2) and 32-bit (5) fields. Field numbers come from the caller, so no .proto is vendored.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

from nova_data.errors import SourceError

__all__ = [
    "WIRE_KINDS",
    "Message",
    "decode_fields",
    "double_field",
    "fields_by_number",
    "packed_doubles",
    "packed_varints",
    "read_varint",
    "string_field",
    "varint",
]


def varint(value: int) -> bytes:
    """Base-128 varint; negative int64 values take ten bytes (two's complement)."""
    if value < 0:
        value += 1 << 64
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


class Message:
    """Builds one serialized message field by field, in call order."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def _key(self, field: int, wire: int) -> None:
        self._parts.append(varint(field << 3 | wire))

    def int(self, field: int, value: int) -> Message:
        self._key(field, 0)
        self._parts.append(varint(int(value)))
        return self

    def bool(self, field: int, value: bool) -> Message:
        return self.int(field, 1 if value else 0)

    def double(self, field: int, value: float) -> Message:
        self._key(field, 1)
        self._parts.append(struct.pack("<d", value))
        return self

    def float(self, field: int, value: float) -> Message:
        self._key(field, 5)
        self._parts.append(struct.pack("<f", value))
        return self

    def bytes(self, field: int, value: bytes) -> Message:
        self._key(field, 2)
        self._parts.append(varint(len(value)))
        self._parts.append(value)
        return self

    def string(self, field: int, value: str) -> Message:
        return self.bytes(field, value.encode())

    def message(self, field: int, value: Message) -> Message:
        return self.bytes(field, value.serialize())

    def packed_ints(self, field: int, values) -> Message:
        return self.bytes(field, b"".join(varint(int(v)) for v in values))

    def packed_doubles(self, field: int, values) -> Message:
        return self.bytes(field, struct.pack(f"<{len(values)}d", *values))

    def serialize(self) -> bytes:
        return b"".join(self._parts)


def read_varint(data: memoryview, pos: int, where: str) -> tuple[int, int]:
    """(value, next position) of the varint at byte ``pos``; SourceError when truncated."""
    result = shift = 0
    while True:
        if pos >= len(data):
            raise SourceError(f"{where}: truncated varint at byte {pos}")
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise SourceError(f"{where}: varint longer than 10 bytes at byte {pos}")


def decode_fields(
    data: bytes | memoryview, where: str = "protobuf"
) -> Iterator[tuple[int, int, object]]:
    """Yield (field number, wire type, value) for each field of one message.

    Values: int for varints, bytes (8) / bytes (4) raw little-endian for fixed64 / fixed32,
    memoryview for length-delimited. ``where`` names the file / record in errors.
    """
    view = memoryview(data)
    pos = 0
    while pos < len(view):
        key, pos = read_varint(view, pos, where)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = read_varint(view, pos, where)
        elif wire == 1:
            value, pos = bytes(view[pos : pos + 8]), pos + 8
        elif wire == 2:
            length, pos = read_varint(view, pos, where)
            if pos + length > len(view):
                raise SourceError(f"{where}: field {field} runs past the end of the message")
            value, pos = view[pos : pos + length], pos + length
        elif wire == 5:
            value, pos = bytes(view[pos : pos + 4]), pos + 4
        else:
            raise SourceError(f"{where}: unsupported wire type {wire} for field {field}")
        if pos > len(view):
            raise SourceError(f"{where}: field {field} truncated")
        yield field, wire, value


# The wire types a field of each kind may arrive in (proto2 repeated scalars packed or not).
WIRE_KINDS = {
    "message": (2,),
    "bytes": (2,),
    "string": (2,),
    "int": (0,),
    "ints": (0, 2),
    "double": (1,),
    "doubles": (1, 2),
    "float": (5,),
    "floats": (5, 2),
}


def fields_by_number(
    data: object, where: str = "protobuf", kinds: dict[int, str] | None = None
) -> dict[int, list]:
    """The values of one message grouped by field number, in wire order.

    ``data`` must be a length-delimited value (bytes, memoryview); ``kinds`` (field number
    -> a key of WIRE_KINDS) says what the fields used are, and a field in another wire
    type is a SourceError naming ``where``: a file of another kind (a motion Scenario, a
    tf.Example) is refused before any of its values is used as this message's."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise SourceError(f"{where}: expected a message, got a {type(data).__name__} field")
    out: dict[int, list] = {}
    for number, wire, value in decode_fields(data, where):
        if kinds is not None and number in kinds and wire not in WIRE_KINDS[kinds[number]]:
            raise SourceError(
                f"{where}: field {number} has wire type {wire}, not that of a {kinds[number]} "
                "(not the message this file should hold)"
            )
        out.setdefault(number, []).append(value)
    return out


def double_field(
    fields: dict[int, list], number: int, default: float = 0.0, where: str = "protobuf"
) -> float:
    """The first value of a double (fixed64) field of :func:`fields_by_number`'s result."""
    if number not in fields:
        return default
    raw = fields[number][0]
    if not isinstance(raw, bytes) or len(raw) != 8:
        raise SourceError(f"{where}: field {number} is not a double")
    return struct.unpack("<d", raw)[0]


def string_field(fields: dict[int, list], number: int, where: str, default: str = "") -> str:
    """The first value of a string field, decoded as UTF-8 (SourceError otherwise)."""
    if number not in fields:
        return default
    value = fields[number][0]
    if not isinstance(value, (bytes, memoryview)):
        raise SourceError(f"{where}: field {number} is not a string")
    try:
        return bytes(value).decode("utf-8")
    except UnicodeDecodeError:
        raise SourceError(f"{where}: field {number} is not UTF-8 text") from None


def packed_doubles(value: object) -> list[float]:
    """Doubles of a packed (length-delimited) or single fixed64 field value."""
    if not isinstance(value, (bytes, bytearray, memoryview)):
        raise SourceError(f"doubles expected, got a {type(value).__name__} field")
    raw = bytes(value)
    if len(raw) % 8:
        raise SourceError(f"packed doubles of {len(raw)} bytes (not a multiple of 8)")
    return list(struct.unpack(f"<{len(raw) // 8}d", raw))


def packed_varints(value: object, where: str = "protobuf") -> list[int]:
    """Integers of a packed (length-delimited) run of varints."""
    if not isinstance(value, (bytes, bytearray, memoryview)):
        raise SourceError(f"{where}: packed integers expected, got a {type(value).__name__}")
    view = memoryview(bytes(value))
    out, pos = [], 0
    while pos < len(view):
        number, pos = read_varint(view, pos, where)
        out.append(number)
    return out
