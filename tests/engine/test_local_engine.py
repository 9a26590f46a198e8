"""The local engine's workers: forked from a forkserver started ahead, yet each sees the
driver's environment, working folder and import path as they are when the pool starts,
and gives the results one process gives."""

from __future__ import annotations

import multiprocessing
import os
import sys

import pytest

from nova_data.engine import EngineConfig, Jobs, map_scenes, prepare_workers


def _where(ctx: dict, i: int) -> tuple:
    """A job: what the worker's process sees."""
    return i, os.environ.get("NOVA_DATA_TEST_MARK"), os.getcwd(), "/nowhere/test" in sys.path


@pytest.mark.skipif(
    "forkserver" not in multiprocessing.get_all_start_methods(), reason="no forkserver here"
)
def test_workers_take_the_drivers_environment_folder_and_path(tmp_path, monkeypatch):
    prepare_workers(EngineConfig(), 2)  # the server starts before the changes below
    monkeypatch.setenv("NOVA_DATA_TEST_MARK", "set after the server started")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend("/nowhere/test")
    got = list(map_scenes(Jobs(dict, (), _where, 4), 2))
    want = [(i, "set after the server started", str(tmp_path), True) for i in range(4)]
    assert got == want
    assert list(map_scenes(Jobs(dict, (), _where, 4), 1)) == want  # as in one process


def test_preparing_starts_no_server_for_one_worker_and_does_not_import_ray():
    """One worker runs in the driver: no forkserver. Ray has nothing to start ahead, and
    preparing for it must not import Ray (an optional extra)."""
    import subprocess

    code = (
        "import sys, multiprocessing.forkserver as fs\n"
        "from nova_data.engine import EngineConfig, prepare_workers\n"
        "prepare_workers(EngineConfig(), 1)\n"
        "prepare_workers(EngineConfig(kind='ray'), 4)\n"
        "print(fs._forkserver._forkserver_pid, 'ray' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["None", "False"]
