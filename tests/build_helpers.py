"""Helpers for build tests: a digest of a dataset folder, a build killed mid-way."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BUILD = [sys.executable, "-m", "nova_data_cli.main", "build-shards"]


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` but the resume state, by relative path."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and ".state" not in p.parts
    }


def kill_after_first_scene_then_resume(
    command: list[str], scenes_done: Path, published: Path
) -> subprocess.CompletedProcess:
    """Start ``command``, SIGKILL it once a file appears in ``scenes_done`` (where it marks
    a finished scene), check that ``published`` (what a reader would see) does not exist
    and that the mark is there, then rerun the same command to the end."""
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and not list(scenes_done.glob("*.json")):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not published.exists() and list(scenes_done.glob("*.json"))
    return subprocess.run(command, capture_output=True, text=True)
