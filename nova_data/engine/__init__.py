"""Run one job per scene, in order or across worker processes, with the same results.

Each worker builds its context (the source, or the town and its sensor rig) once from
``setup(*setup_args)`` — generation is deterministic, so every process sees the same
world — and runs scene jobs on it. Jobs must be idempotent (they publish whole files),
so a job retried after a lost worker gives the same output. Two engines run them:

* ``local``: worker processes on this machine (``workers`` of them), forked from a
  forkserver that has imported the library (:mod:`nova_data.engine.local`);
* ``ray``: Ray tasks on a local Ray instance or a cluster (:mod:`nova_data.engine.ray_tasks`),
  with per-task CPU and memory resources and retries when a worker dies.

Both implement :class:`nova_data.engine.protocol.Engine` (``prepare`` and ``run`` over
:class:`Jobs`). :func:`run_scenes` yields ``(index, result)`` as jobs finish (for
progress); :func:`map_scenes` yields results in job order. Neither lets the output depend
on the engine or the number of workers: callers order results by index.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from typing import Any

from nova_data.engine.config import ENGINES, EngineConfig
from nova_data.engine.process import limit_threads, peak_rss_mb
from nova_data.engine.protocol import Engine, Jobs

__all__ = [
    "ENGINES",
    "Engine",
    "EngineConfig",
    "Jobs",
    "engine_for",
    "limit_threads",
    "map_scenes",
    "peak_rss_mb",
    "prepare_workers",
    "run_scenes",
]


def engine_for(config: EngineConfig) -> Engine:
    """The engine ``config.kind`` names in ENGINES (its module imported now: Ray is an
    optional extra)."""
    module, name = ENGINES[config.kind].split(":")
    return getattr(importlib.import_module(module), name)()


def prepare_workers(engine: EngineConfig, workers: int, preload: tuple[str, ...] = ()) -> None:
    """Let the engine start what its workers need before the first job is given (the
    local engine's forkserver, importing ``preload``); returns at once."""
    engine_for(engine).prepare(workers, preload)


def run_scenes(
    jobs: Jobs, workers: int, engine: EngineConfig | None = None
) -> Iterator[tuple[int, Any]]:
    """Yield ``(i, result)`` of every job as it finishes, on the engine ``engine.kind``
    names (ENGINES; None: the local one)."""
    config = engine or EngineConfig()
    yield from engine_for(config).run(jobs, workers, config)


def map_scenes(jobs: Jobs, workers: int, engine: EngineConfig | None = None) -> Iterator[Any]:
    """Every job's result, in job order."""
    waiting: dict[int, Any] = {}
    next_index = 0
    for i, result in run_scenes(jobs, workers, engine):
        waiting[i] = result
        while next_index in waiting:
            yield waiting.pop(next_index)
            next_index += 1
