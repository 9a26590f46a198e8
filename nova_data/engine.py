"""Run one job per scene, in order or across worker processes, with the same results.

Each worker builds its context (the source, or the town and its sensor rig) once from
``setup(*setup_args)`` — generation is deterministic, so every process sees the same
world — and runs scene jobs on it. Jobs must be idempotent (they publish whole files),
so a job retried after a lost worker gives the same output. Two engines run them:

* ``local``: spawned worker processes on this machine (``workers`` of them);
* ``ray``: Ray tasks on a local Ray instance or a cluster (:mod:`nova_data.ray_engine`),
  with per-task CPU and memory resources and retries when a worker dies.

:func:`run_scenes` yields ``(index, result)`` as jobs finish (for progress);
:func:`map_scenes` yields results in scene order. Neither lets the output depend on the
engine or the number of workers: callers order results by index.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import resource
import sys
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from nova_data.errors import ConfigError

__all__ = ["EngineConfig", "limit_threads", "map_scenes", "peak_rss_mb", "run_scenes"]

_STATE: dict[str, Any] = {}


@dataclass(frozen=True)
class EngineConfig:
    """How scene jobs are run.

    Attributes:
        kind: ``local`` or ``ray``.
        address: Ray cluster address (``auto``, ``HOST:PORT``, ``ray://HOST:10001``);
            None starts a private local Ray instance with ``workers`` CPUs.
        cpus_per_task: Ray CPUs reserved per scene task.
        memory_mb: Ray memory reserved per scene task, MiB (a scheduling reservation;
            the measured peak is reported by build-shards as ``peak_worker_rss_mb``).
        max_retries: times Ray reruns a task whose worker died.
    """

    kind: str = "local"
    address: str | None = None
    cpus_per_task: float = 1.0
    memory_mb: float = 1536.0
    max_retries: int = 3

    def __post_init__(self) -> None:
        if self.kind not in ("local", "ray"):
            raise ConfigError(f"engine: {self.kind!r} is not local or ray")
        if self.address and self.kind != "ray":
            raise ConfigError("--address needs --engine ray")


def limit_threads() -> None:
    """One BLAS / OpenCV / torch thread per worker: parallelism comes from processes."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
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


def _exit_with_parent() -> None:
    """End this worker when the process that started it is gone (killed driver)."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)  # the driver is gone: its queued scenes are never collected

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _init(setup: Callable[..., Any], args: tuple) -> None:
    _exit_with_parent()
    limit_threads()
    _STATE["ctx"] = setup(*args)


def _run(job: Callable[[Any, int], Any], index: int) -> Any:
    return job(_STATE["ctx"], index)


def run_scenes(
    setup: Callable[..., Any],
    setup_args: tuple,
    job: Callable[[Any, int], Any],
    scenes: int,
    workers: int,
    engine: EngineConfig | None = None,
) -> Iterator[tuple[int, Any]]:
    """Yield ``(i, job(setup(*setup_args), i))`` for i in 0..scenes-1 as jobs finish."""
    engine = engine or EngineConfig()
    if engine.kind == "ray":
        from nova_data.ray_engine import run_ray

        yield from run_ray(setup, setup_args, job, scenes, workers, engine)
        return
    if workers <= 1 or scenes == 1:
        ctx = setup(*setup_args)
        for i in range(scenes):
            yield i, job(ctx, i)
        return
    # spawn, not fork: a forked child inherits OpenCV's and BLAS's thread pools mid-state
    # and can hang on its first call (seen under pytest).
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(workers, scenes),
        mp_context=context,
        initializer=_init,
        initargs=(setup, setup_args),
    ) as pool:
        futures = {pool.submit(_run, job, i): i for i in range(scenes)}
        for future in as_completed(futures):
            yield futures[future], future.result()


def map_scenes(
    setup: Callable[..., Any],
    setup_args: tuple,
    job: Callable[[Any, int], Any],
    scenes: int,
    workers: int,
    engine: EngineConfig | None = None,
) -> Iterator[Any]:
    """Yield ``job(setup(*setup_args), i)`` for i in 0..scenes-1, in order."""
    waiting: dict[int, Any] = {}
    next_index = 0
    for i, result in run_scenes(setup, setup_args, job, scenes, workers, engine):
        waiting[i] = result
        while next_index in waiting:
            yield waiting.pop(next_index)
            next_index += 1
