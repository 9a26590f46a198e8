"""One build per output folder; a killed driver's workers do not outlive it."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.errors import ConfigError


def _lock(out: Path, pid: int) -> Path:
    path = out / ".state" / "build.lock"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"host": socket.gethostname(), "pid": pid}))
    return path


def test_a_live_build_holds_the_folder(nuscenes_root3, small_record_config, tmp_path):
    out = tmp_path / "out"
    _lock(out, os.getppid())  # a live process
    with pytest.raises(ConfigError, match=rf"pid {os.getppid()}.*writing this folder"):
        build_shards(
            BuildConfig(out=out, source="nuscenes", root=nuscenes_root3, record=small_record_config)
        )


def test_a_stale_lock_is_taken_over(nuscenes_root3, small_record_config, tmp_path):
    out = tmp_path / "out"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock = _lock(out, dead.pid)
    result = build_shards(
        BuildConfig(
            out=out,
            source="nuscenes",
            root=nuscenes_root3,
            scenes=("scene-0061",),
            record=small_record_config,
        )
    )
    assert result.records > 0 and not lock.exists()


def test_an_output_that_is_a_file_is_refused(tmp_path):
    out = tmp_path / "file"
    out.write_text("not a folder")
    with pytest.raises(ConfigError, match="is a file"):
        build_shards(BuildConfig(out=out, source="nuscenes", root=tmp_path))


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_workers_exit_when_the_driver_is_killed(nuscenes_root3, tmp_path):
    code = (
        "import sys; from nova_data.build import BuildConfig, build_shards; "
        "build_shards(BuildConfig(out=sys.argv[1], source='nuscenes', root=sys.argv[2], "
        "workers=2))"
    )
    driver = subprocess.Popen(
        [sys.executable, "-c", code, str(tmp_path / "o"), str(nuscenes_root3)]
    )
    deadline = time.monotonic() + 60
    workers: list[int] = []
    while time.monotonic() < deadline and len(workers) < 2:
        workers = [c for c in _children(driver.pid) if "python" in _cmdline(c)]
        time.sleep(0.2)
    assert len(workers) >= 2, "the build did not start its workers"
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    assert not any(_alive(w) for w in workers)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited (its parent is gone, init reaps it)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_output_is_one_clear_error(nuscenes_root3, small_record_config, tmp_path):
    from nova_data.errors import NovaDataError

    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        with pytest.raises(NovaDataError, match=str(out)):
            build_shards(
                BuildConfig(
                    out=out, source="nuscenes", root=nuscenes_root3, record=small_record_config
                )
            )
    finally:
        out.chmod(0o755)
