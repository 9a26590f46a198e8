"""What build-shards needs of a source: the shape every reader of a dataset format has."""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from nova_data.errors import SourceError
from nova_data.log_objects import Scene

__all__ = ["Source", "select_scenes", "selection"]


def selection(select: str | Path) -> list[str]:
    """The names a selection gives: the lines of a file, else the names of a comma /
    space separated string (``build-shards --scenes``)."""
    if Path(select).is_file():
        return [ln.strip() for ln in Path(select).read_text().splitlines() if ln.strip()]
    return [s for s in re.split(r"[,\s]+", str(select)) if s]


def select_scenes(
    names: Iterable[str], select: Iterable[str] | str | Path | None, where: object, noun: str
) -> list[str]:
    """``names`` sorted, or those ``select`` lists: names, a comma / space separated string,
    or a file with one per line (:func:`selection`); a SourceError naming ``where`` lists
    any unknown ``noun``s (scene, segment, sequence)."""
    names = sorted(names)
    if select is None:
        return names
    wanted = selection(select) if isinstance(select, str | Path) else list(select)
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        raise SourceError(f"{where}: unknown {noun}(s) {', '.join(unknown)}")
    return [n for n in names if n in set(wanted)]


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
