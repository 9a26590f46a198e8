"""Run one job per scene, in order or across worker processes, with the same results.

Each worker builds the town (and its sensor rig) once from (config, seed) — generation is
deterministic, so every process sees the same world — and runs scene jobs on it. Results
come back in scene order, so the output never depends on the number of workers.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any

__all__ = ["limit_threads", "map_scenes"]

_STATE: dict[str, Any] = {}


def limit_threads() -> None:
    """One BLAS / OpenCV thread per worker: parallelism comes from processes, not threads."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    import cv2

    cv2.setNumThreads(1)


def _init(setup: Callable[..., Any], args: tuple) -> None:
    limit_threads()
    _STATE["ctx"] = setup(*args)


def _run(job: Callable[[Any, int], Any], index: int) -> Any:
    return job(_STATE["ctx"], index)


def map_scenes(
    setup: Callable[..., Any],
    setup_args: tuple,
    job: Callable[[Any, int], Any],
    scenes: int,
    workers: int,
) -> Iterator[Any]:
    """Yield ``job(setup(*setup_args), i)`` for i in 0..scenes-1, in order."""
    if workers <= 1 or scenes == 1:
        ctx = setup(*setup_args)
        for i in range(scenes):
            yield job(ctx, i)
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
        futures = [pool.submit(_run, job, i) for i in range(scenes)]
        for future in futures:
            yield future.result()
