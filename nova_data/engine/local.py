"""The ``local`` engine: scene jobs in this process or in worker processes on this machine.

Workers are forked from a forkserver where the platform has one (Linux, macOS): a clean
process, started once per driver, that has imported the library, so a worker starts in
milliseconds instead of importing it again (about 0.4 s of a second build's 3.5 s).
:meth:`LocalEngine.prepare` starts it early, so that its imports overlap the driver's own start-up
(the table index, the scene list). Each worker takes the driver's environment, working
folder and import path as they are when the pool starts, as a spawned process would.
Not a plain fork: a forked child inherits OpenCV's and BLAS's thread pools mid-state and
can hang on its first call (seen under pytest). Where there is no forkserver (Windows),
workers are spawned.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import sys
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from nova_data.engine.config import EngineConfig
from nova_data.engine.process import THREAD_VARIABLES, worker_init, worker_run
from nova_data.engine.protocol import Jobs

__all__ = ["LocalEngine"]

# Imported by the forkserver before it forks any worker: what every scene job needs.
PRELOAD = ("nova_data.build",)


def _start_method() -> str:
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


class LocalEngine:
    """The ``local`` engine (:class:`nova_data.engine.protocol.Engine`)."""

    def prepare(self, workers: int, preload: Iterable[str] = ()) -> None:
        """Start the forkserver (with ``PRELOAD`` and ``preload`` imported) if ``workers``
        processes will be used, and return at once: its imports run while the caller goes
        on. The server starts with one thread per library, as the workers then run."""
        if workers <= 1 or _start_method() != "forkserver":
            return
        multiprocessing.set_forkserver_preload([*PRELOAD, *preload])
        saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
        os.environ.update(dict.fromkeys(THREAD_VARIABLES, "1"))
        try:
            multiprocessing.forkserver.ensure_running()
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value

    def run(self, jobs: Jobs, workers: int, config: EngineConfig) -> Iterator[tuple[int, Any]]:
        """Yield ``(i, result)`` as jobs finish: in this process with one worker (or one
        job), else in ``workers`` worker processes."""
        if workers <= 1 or jobs.count == 1:
            ctx = jobs.setup(*jobs.setup_args)
            for i in range(jobs.count):
                yield i, jobs.job(ctx, i)
            return
        method = _start_method()
        if method == "forkserver":
            self.prepare(workers)
        driver = (dict(os.environ), os.getcwd(), list(sys.path))
        with ProcessPoolExecutor(
            max_workers=min(workers, jobs.count),
            mp_context=multiprocessing.get_context(method),
            initializer=worker_init,
            initargs=(jobs.setup, jobs.setup_args, driver),
        ) as pool:
            futures = {pool.submit(worker_run, jobs.job, i): i for i in range(jobs.count)}
            for future in as_completed(futures):
                yield futures[future], future.result()
