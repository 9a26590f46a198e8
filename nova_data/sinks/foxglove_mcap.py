"""An MCAP writer for Foxglove: zstd chunks, JSON channels typed by the Foxglove schemas
(``foxglove_schemas.py``), each schema registered once. The build's MCAP mirror and the
scorer's episode file both write through it."""

from __future__ import annotations

import json
from typing import Any, BinaryIO

from mcap.writer import CompressionType, Writer

from nova_data.sinks.foxglove_schemas import schema_bytes

__all__ = ["FoxgloveMcapWriter"]


class FoxgloveMcapWriter:
    """``fh``: the open binary file; ``library``: the MCAP header's writer name. Schemas
    and channels are registered on first use, in the order they are first asked for."""

    def __init__(self, fh: BinaryIO, library: str) -> None:
        self.writer = Writer(fh, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def schema(self, name: str) -> int:
        """The id of the Foxglove JSON schema ``name`` (``foxglove.PosesInFrame``, ...)."""
        if name not in self._schemas:
            self._schemas[name] = self.writer.register_schema(
                name, "jsonschema", schema_bytes(name)
            )
        return self._schemas[name]

    def channel(self, topic: str, schema: str) -> int:
        """The id of the JSON channel ``topic`` whose messages are ``schema``."""
        if topic not in self._channels:
            self._channels[topic] = self.writer.register_channel(topic, "json", self.schema(schema))
        return self._channels[topic]

    def add_json(
        self, topic: str, schema: str, t_ns: int, message: dict[str, Any], sequence: int, *,
        sort_keys: bool = False,
    ) -> None:  # fmt: skip
        """One JSON message on ``topic`` at ``t_ns`` (log and publish time alike)."""
        data = json.dumps(message, sort_keys=sort_keys).encode()
        self.writer.add_message(self.channel(topic, schema), t_ns, data, t_ns, sequence)

    def finish(self) -> None:
        self.writer.finish()
