"""The Ray engine: same bytes as the local engine, a killed worker retried, resume."""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.engine import EngineConfig
from tests.build_helpers import BUILD, kill_after_first_scene_then_resume, tree_digest

ray = pytest.importorskip("ray")
TASK_TITLE = "ray::nova-data-scene"  # Ray names a busy worker process after its task


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head():
    """A local Ray head on 127.0.0.1 with 2 CPUs, as `ray start` runs it on a cluster node.

    Ray >= 2.61 refuses to start a cluster without an authentication token (older
    releases ignore RAY_AUTH_TOKEN). The head and this process, which drives the build,
    share one through the environment, as every node of a real cluster must."""
    ray_cli = str(Path(sys.executable).parent / "ray")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))
        env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
        # On a loaded 2-core machine the head's GCS once missed `ray start`'s 30 s wait; the
        # same start then worked. So one more try, after clearing what the first left.
        failures = []
        for _attempt in range(2):
            port = _free_port()
            started = subprocess.run(
                [
                    ray_cli,
                    "start",
                    "--head",
                    "--node-ip-address=127.0.0.1",
                    f"--port={port}",
                    "--num-cpus=2",
                    "--include-dashboard=false",
                    "--disable-usage-stats",
                ],
                env=env,
                capture_output=True,
                text=True,
            )
            if started.returncode == 0:
                break
            failures.append(f"{started.stdout}\n{started.stderr}")
            subprocess.run([ray_cli, "stop", "--force"], env=env, capture_output=True)
        else:
            raise RuntimeError("`ray start --head` failed twice:\n" + "\n---\n".join(failures))
        try:
            yield f"127.0.0.1:{port}"
        finally:
            subprocess.run([ray_cli, "stop", "--force"], env=env, capture_output=True)


def _busy_workers() -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                title = (entry / "cmdline").read_bytes().split(b"\0")[0].decode()
            except OSError:
                continue
            if title.startswith(TASK_TITLE):
                pids.append(int(entry.name))
    return pids


def _config(out: Path, root: Path, record, engine: EngineConfig, workers: int = 2) -> BuildConfig:
    return BuildConfig(
        out=out, source="nuscenes", root=root, workers=workers, record=record, engine=engine
    )


def test_ray_build_with_a_killed_worker_equals_the_local_build(
    ray_head, nuscenes_root3, small_record_config, tmp_path
):
    build_shards(_config(tmp_path / "local", nuscenes_root3, small_record_config, EngineConfig()))
    out = tmp_path / "ray"
    engine = EngineConfig(kind="ray", address=ray_head, max_retries=3)
    outcome: dict = {}

    def run() -> None:
        try:
            outcome["result"] = build_shards(
                _config(out, nuscenes_root3, small_record_config, engine)
            )
        except BaseException as exc:  # handed to the test thread below
            outcome["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    killed = None
    deadline = time.time() + 240
    while thread.is_alive() and killed is None and time.time() < deadline:
        busy = _busy_workers()
        if busy:
            killed = busy[0]
            os.kill(killed, signal.SIGKILL)  # mid-task: Ray must rerun that scene elsewhere
        time.sleep(0.02)
    thread.join(300)
    assert "error" not in outcome, outcome.get("error")
    assert killed is not None, "no Ray worker was seen running a scene task"
    result = outcome["result"]
    assert result.records == 21 and not result.errors and not result.failed
    assert result.peak_worker_rss_mb > 0
    assert tree_digest(out) == tree_digest(tmp_path / "local")


def test_ray_build_resumes_after_a_killed_driver(ray_head, nuscenes_root3, tmp_path):
    config = tmp_path / "small.toml"
    config.write_text(
        "[record]\nimage_size = [64, 64]\n[depth]\nwidth = 320\nheight = 180\n[map]\nsize_px = 64\n"
    )
    args = ["--root", str(nuscenes_root3), "--config", str(config), "--workers", "1"]
    local = subprocess.run(
        [*BUILD, "--out", str(tmp_path / "local"), *args], capture_output=True, text=True
    )
    assert local.returncode == 0, local.stderr
    out = tmp_path / "ray"
    command = [*BUILD, "--out", str(out), *args, "--engine", "ray", "--address", ray_head]
    resumed = kill_after_first_scene_then_resume(command, out / ".state", out / "manifest.json")
    assert resumed.returncode == 0, resumed.stderr
    assert "already done" in resumed.stdout and "peak worker memory" in resumed.stdout
    assert tree_digest(out) == tree_digest(tmp_path / "local")
