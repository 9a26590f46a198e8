"""What build-shards needs of a source: the shape every reader of a dataset format has."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol, runtime_checkable

from nova_data.log_objects import Scene

__all__ = ["Source"]


@runtime_checkable
class Source(Protocol):
    """A dataset on disk read as scenes (``NuScenesSource``, ``WaymoSource``; the synthetic
    town through its nuScenes or Waymo export)."""

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        """Scene names in name order: all, the listed ones, or the lines of a file; a
        ConfigError names any that the dataset does not have."""

    def log_of(self, name: str) -> dict[str, Any]:
        """The log a scene was recorded in, with at least ``logfile`` (nuScenes: the log
        table's row; Waymo: ``logfile`` and ``split``): what split assignment reads."""

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        """The scene with its key frames (sensor payloads read when a record needs them);
        SourceError names the file, token or timestamp of bad input."""
