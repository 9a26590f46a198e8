"""Paths read from a manifest or a marker stay inside the dataset root.

A manifest is data: a path in it is trusted only once it is a relative POSIX path whose
normalised form has no ``..`` part and, on a local root, does not resolve (through
symbolic links) outside the root.
"""

from __future__ import annotations

import posixpath
from pathlib import Path, PurePosixPath

from nova_data.errors import ShardError

__all__ = ["confined"]


def confined(rel: object, root: Path | None = None, *, what: str = "path") -> str:
    """``rel`` as a normalised relative POSIX path inside the dataset root, or ShardError.

    ``root``: the local dataset folder (symbolic links are resolved against it); None for
    a remote store, where only the path's form is checked. ``what`` names the path in
    the message ("shard path in manifest.json", ...).
    """
    if not isinstance(rel, str) or not rel or "\0" in rel or "\\" in rel:
        raise ShardError(f"{what} {rel!r}: not a relative POSIX path")
    pure = PurePosixPath(rel)
    norm = posixpath.normpath(rel)
    if pure.is_absolute() or norm.startswith("../") or norm == ".." or ":" in pure.parts[0]:
        raise ShardError(f"{what} {rel!r}: outside the dataset root")
    if ".." in pure.parts:
        raise ShardError(f"{what} {rel!r}: has a '..' part")
    if root is not None:
        base = Path(root).resolve()
        target = (base / norm).resolve()
        if target != base and base not in target.parents:
            raise ShardError(f"{what} {rel!r}: resolves outside the dataset root ({target})")
    return norm
