"""Write a dataset folder atomically: build it under ``<out>.partial``, then rename."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from nova_data.errors import ConfigError

__all__ = ["finish_output", "start_output"]


def start_output(out_dir: Path, scenes: int) -> Path:
    """The temporary folder to write into; refuses a non-empty ``out_dir`` (left untouched)."""
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise ConfigError(f"{out_dir}: already exists and is not empty; choose a new --out")
    if scenes < 1:
        raise ConfigError(f"scenes: must be at least 1, got {scenes}")
    tmp = out_dir.with_name(out_dir.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    return tmp


def finish_output(tmp: Path, out_dir: Path) -> Path:
    """Move the finished ``tmp`` into place as ``out_dir`` (an empty ``out_dir`` is replaced)."""
    out_dir = Path(out_dir)
    if out_dir.exists():
        out_dir.rmdir()
    os.replace(tmp, out_dir)
    return out_dir
