"""Where nova-data keeps what it can rebuild: table indexes, the town beside remote outputs."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_root"]


def cache_root(override: Path | str | None = None) -> Path:
    """``override``, else ``$XDG_CACHE_HOME/nova-data``, else ``~/.cache/nova-data``.

    An empty XDG_CACHE_HOME counts as unset, as the XDG base-directory spec says.
    """
    if override is not None:
        return Path(override)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "nova-data"
