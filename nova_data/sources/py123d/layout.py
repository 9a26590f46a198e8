"""A py123d data root: ``<root>/logs/<split>/<log_name>/sync.arrow`` (split
``<dataset>_<train|val|test>``, e.g. ``nuscenes-mini_train``) and the maps,
``<root>/maps/<dataset>/<dataset>_<location>.arrow`` or a log's own ``map.arrow``."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from nova_data.errors import SourceError
from nova_data.sources.py123d.arrow import ModalityFile

__all__ = ["Py123dLog", "find_logs", "record_split"]

_ROLE = re.compile(r"_(train|val|test)$")


def record_split(split_name: str) -> str | None:
    """train / val / test of a py123d split name (``nuscenes-mini_val`` -> val), or None."""
    m = _ROLE.search(split_name)
    return m.group(1) if m else None


@dataclass(frozen=True)
class Py123dLog:
    """One log folder: its ``split_name`` (the folder's), ``log_name``, and what its
    ``sync.arrow`` says: ``dataset``, ``location``, ``version`` (py123d's), and the map
    file (None when the log has none). A log whose ``sync.arrow`` does not read is listed
    with its ``problem``, so that it fails alone when it is loaded."""

    path: Path
    split_name: str
    log_name: str
    dataset: str
    location: str | None
    version: str | None
    map_path: Path | None
    problem: str | None = None


def _map_path(root: Path, log_dir: Path, meta: dict) -> Path | None:
    own = log_dir / "map.arrow"
    if own.is_file():
        return own
    dataset, location = meta.get("dataset"), meta.get("location")
    if not dataset or not location:
        return None
    shared = root / "maps" / dataset / f"{dataset}_{location}.arrow"
    return shared if shared.is_file() else None


def find_logs(root: Path) -> list[Py123dLog]:
    """Every log under ``root`` (a py123d data root, or its ``logs`` folder), by split
    then log name. SourceError naming the root when it holds none."""
    root = Path(root)
    base = root if root.name == "logs" else root / "logs"
    data_root = base.parent
    logs = []
    folders = sorted(p for p in base.iterdir() if p.is_dir()) if base.is_dir() else []
    for split in folders:
        for log_dir in sorted(p for p in split.iterdir() if (p / "sync.arrow").is_file()):
            try:
                meta = ModalityFile(log_dir / "sync.arrow", "sync").metadata
            except SourceError as exc:
                logs.append(
                    Py123dLog(log_dir, split.name, log_dir.name, "", None, None, None, str(exc))
                )
                continue
            logs.append(
                Py123dLog(
                    log_dir,
                    split.name,
                    log_dir.name,
                    str(meta.get("dataset", "")),
                    meta.get("location"),
                    meta.get("version"),
                    _map_path(data_root, log_dir, meta),
                )
            )
    if not logs:
        raise SourceError(f"{root}: no py123d log (logs/<split>/<log_name>/sync.arrow)")
    return logs
