"""The registered shard formats: what ``build-shards --format`` writes.

One line per format: its name and its :class:`~nova_data.sinks.base.Sink`; ``both``
writes every format. Adding a format is a sink module and one line here.
"""

from __future__ import annotations

from nova_data.errors import ConfigError
from nova_data.sinks.base import Sink
from nova_data.sinks.mcap_sink import McapSink
from nova_data.sinks.parquet import ParquetSink

__all__ = ["OUTPUT_FORMATS", "SINKS", "sinks_for"]

SINKS: dict[str, Sink] = {
    "parquet": ParquetSink(),
    "mcap": McapSink(),
}
OUTPUT_FORMATS = (*SINKS, "both")


def sinks_for(fmt: str) -> tuple[Sink, ...]:
    """The sinks ``--format fmt`` writes, in registration order."""
    if fmt == "both":
        return tuple(SINKS.values())
    if fmt not in SINKS:
        raise ConfigError(f"format: {fmt!r} is not one of {list(OUTPUT_FORMATS)}")
    return (SINKS[fmt],)
