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
    command: list[str], scenes_done: Path, published: Path, *, expect_mark: bool = False
) -> subprocess.CompletedProcess:
    """Start ``command``, SIGKILL it once a file appears in ``scenes_done`` (where it marks
    a finished scene) or after 240 s, check that ``published`` (what a reader would see)
    does not exist (and with ``expect_mark`` that a scene had finished), then rerun the
    same command to the end. The build-shards callers do not expect the mark: a Ray
    cluster slow to start can be killed before its first scene, which still tests resume."""
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and not list(scenes_done.glob("*.json")):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not published.exists()
    assert list(scenes_done.glob("*.json")) or not expect_mark
    return subprocess.run(command, capture_output=True, text=True)
