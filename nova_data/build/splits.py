"""Which split a scene goes to: by log, never by frame (no leakage between splits)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from nova_data.errors import ConfigError
from nova_data.sources.protocol import Source

__all__ = ["SPLITS", "read_split_file", "split_of_log", "split_of_scene"]

SPLITS = ("train", "val", "test")


def split_of_scene(
    name: str,
    log_rec: dict,
    source: Source,
    assigned: dict[str, str],
    *,
    split_by: str,
    val_fraction: float,
) -> tuple[str, str]:
    """(split, what chose it) of scene ``name``: a split file naming the scene or its log
    ("split-file"), with ``split_by`` official the dataset's own split of the scene
    (:meth:`Source.official_split`: "official:<list>", "waymo:<folder>"), else the log
    hash ("log-hash")."""
    if name in assigned:
        return assigned[name], "split-file"
    if log_rec["logfile"] in assigned:
        return assigned[log_rec["logfile"]], "split-file"
    if split_by == "official":
        own = source.official_split(name)
        if own is not None:
            return own
    return split_of_log(log_rec["logfile"], val_fraction, {}), "log-hash"


def split_of_log(log_id: str, val_fraction: float, assigned: dict[str, str]) -> str:
    """A user-assigned split, else val for a deterministic ``val_fraction`` of logs."""
    if log_id in assigned:
        return assigned[log_id]
    h = int(hashlib.sha256(log_id.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return "val" if h < val_fraction else "train"


def read_split_file(path: Path | None) -> dict[str, str]:
    """Log or scene name -> split, from JSON {"train": [...], "val": [...], "test": [...]}."""
    if path is None:
        return {}
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{path}: not a readable JSON split file ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a split file is an object of split -> names")
    unknown = set(data) - set(SPLITS)
    if unknown:
        raise ConfigError(f"{path}: unknown split(s) {sorted(unknown)}; use {SPLITS}")
    for split, names in data.items():
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ConfigError(f"{path}: {split} is not a list of log or scene names")
    return {name: split for split, names in data.items() for name in names}
