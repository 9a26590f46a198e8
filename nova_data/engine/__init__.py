"""Run one job per scene, in order or across worker processes, with the same results.

Each worker builds its context (the source, or the town and its sensor rig) once from
``setup(*setup_args)`` — generation is deterministic, so every process sees the same
world — and runs scene jobs on it. Jobs must be idempotent (they publish whole files),
so a job retried after a lost worker gives the same output. Two engines run them:

* ``local``: worker processes on this machine (``workers`` of them), forked from a
  forkserver that has imported the library (:mod:`nova_data.engine.local`);
* ``ray``: Ray tasks on a local Ray instance or a cluster (:mod:`nova_data.engine.ray_tasks`),
  with per-task CPU and memory resources and retries when a worker dies.

:func:`run_scenes` yields ``(index, result)`` as jobs finish (for progress);
:func:`map_scenes` yields results in scene order. Neither lets the output depend on the
engine or the number of workers: callers order results by index.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from typing import Any

from nova_data.engine.config import ENGINES, EngineConfig
from nova_data.engine.process import limit_threads, peak_rss_mb

__all__ = [
    "ENGINES",
    "EngineConfig",
    "limit_threads",
    "map_scenes",
    "peak_rss_mb",
    "prepare_workers",
    "run_scenes",
]


def prepare_workers(engine: EngineConfig, workers: int, preload: tuple[str, ...] = ()) -> None:
    """Let the engine start what its workers need before the first job is given (the
    local engine's forkserver, importing ``preload``); returns at once. An engine with
    nothing to start ahead has no ``prepare``."""
    runner = importlib.import_module(ENGINES[engine.kind])
    prepare = getattr(runner, "prepare", None)
    if prepare is not None:
        prepare(workers, preload)


def run_scenes(
    setup: Callable[..., Any],
    setup_args: tuple,
    job: Callable[[Any, int], Any],
    scenes: int,
    workers: int,
    engine: EngineConfig | None = None,
) -> Iterator[tuple[int, Any]]:
    """Yield ``(i, job(setup(*setup_args), i))`` for i in 0..scenes-1 as jobs finish, on
    the engine ``engine.kind`` names (ENGINES)."""
    engine = engine or EngineConfig()
    runner = importlib.import_module(ENGINES[engine.kind])
    yield from runner.run(setup, setup_args, job, scenes, workers, engine)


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
