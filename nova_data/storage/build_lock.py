"""One build at a time per output folder: a lock file naming its host and process.

``<out>/.state/build.lock`` holds ``{"host", "pid"}`` of the build that holds it and is
created exclusively (``O_CREAT | O_EXCL``). A second build-shards into the same ``--out``
refuses at once, naming the holder; a lock whose process is gone (same host, pid not
running) is stale and taken over. Locks on other filesystems (object stores) are not
taken: their writers publish whole objects, and two builds there are the user's to
avoid (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
from collections.abc import Iterator
from pathlib import Path

from nova_data.errors import ConfigError

__all__ = ["build_lock"]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # a process of another user holds that pid
    return True


@contextlib.contextmanager
def build_lock(
    folder: Path | None, *, state: str = ".state", command: str = "build-shards"
) -> Iterator[None]:
    """Hold the lock of the local output folder ``folder`` (None: no lock):
    ``<folder>/<state>/build.lock``; ``command`` names the writer in the error."""
    if folder is None:
        yield
        return
    path = Path(folder) / state / "build.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    me = {"host": socket.gethostname(), "pid": os.getpid()}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                holder = json.loads(path.read_text() or "{}")
            except (OSError, ValueError):
                holder = {}
            stale = holder.get("host") == me["host"] and not _alive(int(holder.get("pid", 0)))
            if stale or not holder:
                path.unlink(missing_ok=True)  # its build died: take the lock over
                continue
            raise ConfigError(
                f"{folder}: another {command} (pid {holder.get('pid')} on "
                f"{holder.get('host')}) is writing this folder; wait for it, or remove "
                f"{path} if that build is gone"
            ) from None
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        break
    else:
        raise ConfigError(f"{path}: could not take the build lock")
    try:
        yield
    finally:
        path.unlink(missing_ok=True)
