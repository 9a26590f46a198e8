"""Scene jobs as Ray tasks: the ``--engine ray`` of build-shards (``pip install nova-data[ray]``).

The task function is the local engine's job, unchanged; each Ray worker process builds the
job's context once (keyed by the setup arguments) and reuses it for every scene it runs.
A task whose worker dies (killed, OOM, lost node) is rerun up to ``max_retries`` times;
jobs publish whole files and are idempotent, so a rerun gives the same bytes. Errors a
job raises are not retried: they are bugs, and stop the build with Ray's traceback.
"""

from __future__ import annotations

import hashlib
import logging
import pickle
from collections.abc import Callable, Iterator
from typing import Any

from nova_data.engine.config import EngineConfig
from nova_data.engine.process import limit_threads
from nova_data.engine.protocol import Jobs
from nova_data.errors import ConfigError

__all__ = ["RayEngine"]

log = logging.getLogger(__name__)
_WORKER: dict[str, Any] = {}


def _scene_task(
    key: str, setup: Callable[..., Any], setup_args: tuple, job: Callable, index: int
) -> Any:
    """Run one job; ``key`` names the context, built once per worker process and build."""
    if _WORKER.get("key") != key:
        limit_threads()
        _WORKER["ctx"] = setup(*setup_args)
        _WORKER["key"] = key
    return job(_WORKER["ctx"], index)


def _import_ray():
    try:
        import ray
    except ModuleNotFoundError as exc:
        raise ConfigError(
            "--engine ray needs Ray: pip install 'nova-data[ray]' (or pip install ray)"
        ) from exc
    return ray


class RayEngine:
    """The ``ray`` engine (:class:`nova_data.engine.protocol.Engine`)."""

    def prepare(self, workers: int, preload: tuple[str, ...] = ()) -> None:
        """Nothing to start ahead: Ray starts (or joins) its instance in :meth:`run`."""

    def run(self, jobs: Jobs, workers: int, config: EngineConfig) -> Iterator[tuple[int, Any]]:
        """Yield ``(i, result)`` as Ray tasks finish."""
        yield from _run(jobs, workers, config)


def _run(jobs: Jobs, workers: int, engine: EngineConfig) -> Iterator[tuple[int, Any]]:
    ray = _import_ray()
    owned = not ray.is_initialized()
    if owned:
        if engine.address:
            log.info("connecting to the Ray cluster at %s", engine.address)
            ray.init(address=engine.address)
        else:
            # A private instance sized like the local engine: --workers CPUs.
            ray.init(num_cpus=max(workers, 1), include_dashboard=False)
    task = ray.remote(_scene_task).options(
        num_cpus=engine.cpus_per_task,
        memory=int(engine.memory_mb * 2**20),
        max_retries=engine.max_retries,
        retry_exceptions=False,
        name="nova-data-scene",
    )
    setup = jobs.setup
    key = hashlib.sha256(pickle.dumps((setup.__module__, setup.__qualname__, jobs.setup_args)))
    refs = {
        task.remote(key.hexdigest(), setup, jobs.setup_args, jobs.job, i): i
        for i in range(jobs.count)
    }
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield refs[ref], ray.get(ref)
    finally:
        # Reached early on an error or when the caller stops: do not leave tasks running.
        for ref in pending:
            ray.cancel(ref, force=True)
        if owned:
            ray.shutdown()
