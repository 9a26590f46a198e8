"""Paths read from data stay inside their root: a manifest's or marker's inside the
dataset folder, a source table's file names inside the dataroot, a cache's names inside
the cache.

Data is not trusted: a path in it is used only once it is a relative POSIX path whose
normalised form has no ``..`` part and, on a local root, does not resolve (through
symbolic links) outside the root. A name (a location, a scene name a file is named
after) must also be a single path part.
"""

from __future__ import annotations

import posixpath
from pathlib import Path, PurePosixPath

from nova_data.errors import NovaDataError, ShardError

__all__ = ["confined", "inside", "plain_name"]


def confined(
    rel: object,
    root: Path | None = None,
    *,
    what: str = "path",
    error: type[NovaDataError] = ShardError,
    root_name: str = "the dataset root",
) -> str:
    """``rel`` as a normalised relative POSIX path inside the root, or ``error`` (a
    ShardError by default; a source passes SourceError).

    ``root``: the local folder (symbolic links are resolved against it); None for a
    remote store, where only the path's form is checked. ``what`` names the path in the
    message ("shard path in manifest.json", "sample_data ABC filename", ...),
    ``root_name`` the root ("the dataset root", "the dataroot").
    """
    if not isinstance(rel, str) or not rel or "\0" in rel or "\\" in rel:
        raise error(f"{what} {rel!r}: not a relative POSIX path")
    pure = PurePosixPath(rel)
    norm = posixpath.normpath(rel)
    if pure.is_absolute() or norm.startswith("../") or norm == ".." or ":" in pure.parts[0]:
        raise error(f"{what} {rel!r}: outside {root_name}")
    if ".." in pure.parts:
        raise error(f"{what} {rel!r}: has a '..' part")
    if root is not None:
        base = Path(root).resolve()
        target = (base / norm).resolve()
        if target != base and base not in target.parents:
            raise error(f"{what} {rel!r}: resolves outside {root_name} ({target})")
    return norm


def inside(
    root: Path,
    rel: object,
    *,
    what: str,
    error: type[NovaDataError] = ShardError,
    root_name: str = "the dataset root",
    links: bool = True,
) -> Path:
    """The local file ``root / rel`` once ``rel`` is :func:`confined` to ``root``;
    ``links`` False checks the path's form only (a dataroot may hold symbolic links its
    user made, to samples on another disk: those are followed)."""
    checked = confined(rel, root if links else None, what=what, error=error, root_name=root_name)
    return Path(root) / checked


def plain_name(name: object, *, what: str, error: type[NovaDataError] = ShardError) -> str:
    """``name`` when it is one path part a file may be named after (no separator, not
    ``.`` or ``..``), else ``error``."""
    if (
        not isinstance(name, str)
        or not name
        or name in (".", "..")
        or any(c in name for c in "/\\\0")
    ):
        raise error(f"{what} {name!r}: not a plain name (a file is named after it)")
    return name
