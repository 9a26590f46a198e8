"""The ``local`` engine: scene jobs in this process or in spawned worker processes."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from nova_data.engine.config import EngineConfig
from nova_data.engine.process import worker_init, worker_run

__all__ = ["run"]


def run(
    setup: Callable[..., Any],
    setup_args: tuple,
    job: Callable[[Any, int], Any],
    scenes: int,
    workers: int,
    engine: EngineConfig,
) -> Iterator[tuple[int, Any]]:
    """Yield ``(i, job(setup(*setup_args), i))`` as jobs finish: in this process with one
    worker (or one scene), else in ``workers`` spawned processes."""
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
        initializer=worker_init,
        initargs=(setup, setup_args),
    ) as pool:
        futures = {pool.submit(worker_run, job, i): i for i in range(scenes)}
        for future in as_completed(futures):
            yield futures[future], future.result()
