"""What build-shards needs of a source: the shape every reader of a dataset format has
(:class:`Source`), how a registered source is opened (:class:`SourceSpec`, from a
:class:`SourceRequest`), and the scene selection every source shares."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from nova_data.errors import SourceError
from nova_data.log_objects import Scene

__all__ = [
    "SPLIT_FOLDERS",
    "Source",
    "SourceRequest",
    "SourceSpec",
    "folder_split",
    "select_scenes",
    "selection",
]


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
    """A dataset on disk read as scenes (``NuScenesSource``, ``WaymoSource``,
    ``WaymoE2ESource``; the synthetic town through its nuScenes export).

    ``dataset`` is what records name in their ``dataset`` column; ``version``, the
    dataset's version the manifest names, or None."""

    dataset: str

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        """Scene names in name order: all, the listed ones, or the lines of a file; a
        SourceError names any that the dataset does not have."""

    def log_of(self, name: str) -> dict[str, Any]:
        """The log a scene was recorded in, with at least ``logfile`` (nuScenes: the log
        table's row; Waymo: ``logfile`` and ``split``): what split assignment reads."""

    def official_split(self, name: str) -> tuple[str, str] | None:
        """The split (train, val or test) the dataset itself gives scene ``name`` (its
        official lists or split folders) and what says so (``official:<list>``,
        ``waymo:<folder>``); None when it gives none."""

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        """The scene with its key frames (sensor payloads read when a record needs them);
        SourceError names the file, token or timestamp of bad input."""


@dataclass(frozen=True)
class SourceRequest:
    """What build-shards gives a source to open: the settings every source shares and
    the source's own (``options``, an instance of its :attr:`SourceSpec.options`).

    Attributes:
        root: the dataset root (None for a source that makes its own data: the town).
        options: the source's own settings.
        camera: the camera records use (None: the source's default).
        index_cache: the folder of cached indexes (None: the user's cache).
        max_speed_mps: the fastest ego step between poses that is not a glitch.
        workers: processes the build converts scenes in.
        sweeps: preceding LiDAR sweeps accumulated into each key frame.
        output: the build's local output folder, or None for a remote one.
        handoff: what the driver's opened source hands to the workers' (its
            ``handoff()``: the nuScenes index stamps), or None.
    """

    root: Path | None
    options: Any
    camera: str | None = None
    index_cache: Path | None = None
    max_speed_mps: float = 70.0
    workers: int = 1
    sweeps: int = 0
    output: Path | None = None
    handoff: Any = None


@dataclass(frozen=True)
class SourceSpec:
    """A registered source (:mod:`nova_data.sources.registry`).

    Attributes:
        name: its ``--source`` name.
        help: one line for ``build-shards --help``.
        options: the dataclass of its own settings, declared with
            :func:`nova_data.config.settings.setting` (build-shards offers them).
        open: the source in a process that converts scenes (the driver and each worker).
        prepare: run once by the driver before any source is opened; returns the root
            every process reads (the town synthesises its drives there), or None.
        needs_root: whether ``--root`` is required (False: it is refused).
        default_camera: the camera records use when none is asked for.
        source_hashes: whether a build records the source files' sha256 unless told
            (``--source-hashes`` / ``--no-source-hashes``).
        worker_modules: what a scene job imports beyond the build, for the workers'
            process server to import ahead.
    """

    name: str
    help: str
    options: type
    open: Callable[[SourceRequest], Source]
    prepare: Callable[[SourceRequest], Path] | None = None
    needs_root: bool = True
    default_camera: str = "CAM_FRONT"
    worker_modules: tuple[str, ...] = ()
    source_hashes: bool = True


# The split folders of Waymo's releases (perception v1 / v2, end-to-end) -> record splits.
SPLIT_FOLDERS = {"training": "train", "validation": "val", "testing": "test"}


def folder_split(folder: str) -> tuple[str, str] | None:
    """:meth:`Source.official_split` of a scene filed in the split folder ``folder``
    (training, validation, testing: ``waymo:<folder>``), None for another folder."""
    role = SPLIT_FOLDERS.get(folder)
    return None if role is None else (role, f"waymo:{folder}")
