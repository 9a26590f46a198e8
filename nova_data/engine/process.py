"""What every worker process does, whichever engine started it: one thread per
library, its peak memory, and ending when its driver is gone."""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import resource
import sys
import threading
from collections.abc import Callable
from typing import Any

__all__ = [
    "THREAD_VARIABLES",
    "exit_with_parent",
    "limit_threads",
    "peak_rss_mb",
    "worker_init",
    "worker_run",
]

_STATE: dict[str, Any] = {}

# The thread counts of the BLAS and OpenMP libraries, read when they are first loaded.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads() -> None:
    """One BLAS / OpenCV / torch thread per worker: parallelism comes from processes."""
    for var in THREAD_VARIABLES:
        os.environ[var] = "1"
    import cv2

    cv2.setNumThreads(1)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB.

    Linux: ``VmHWM`` of /proc/self/status, the high-water mark of this process's own
    address space. Not ``ru_maxrss``: Linux carries that over fork and exec, so a worker
    spawned by a large parent would report the parent's peak.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024  # kB
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024  # bytes on macOS


def exit_with_parent() -> None:
    """End this worker when the process that started it is gone (killed driver)."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)  # the driver is gone: its queued scenes are never collected

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def worker_init(
    setup: Callable[..., Any],
    args: tuple,
    driver: tuple[dict[str, str], str, list[str]] | None = None,
) -> None:
    """A pool worker's start: its context from ``setup(*args)``, kept for its jobs.

    ``driver``: the driver's environment, working folder and import path, taken on by a
    worker forked from a forkserver (which holds those of the time it started)."""
    if driver is not None:
        env, cwd, path = driver
        os.environ.clear()
        os.environ.update(env)
        os.chdir(cwd)
        sys.path[:] = path
    exit_with_parent()
    limit_threads()
    _STATE["ctx"] = setup(*args)


def worker_run(job: Callable[[Any, int], Any], index: int) -> Any:
    """One job on the context :func:`worker_init` built in this process."""
    return job(_STATE["ctx"], index)
