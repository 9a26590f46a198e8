"""How scene jobs are run: the engine's settings and the registry of engines."""

from __future__ import annotations

from dataclasses import dataclass

from nova_data.errors import ConfigError

__all__ = ["ENGINES", "EngineConfig"]

# Engine name -> the module whose ``run(setup, setup_args, job, scenes, workers, engine)``
# runs the jobs (imported when used: Ray is an optional extra).
ENGINES = {
    "local": "nova_data.engine.local",
    "ray": "nova_data.engine.ray_tasks",
}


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
        if self.kind not in ENGINES:
            raise ConfigError(f"engine: {self.kind!r} is not one of {sorted(ENGINES)}")
        if self.address and self.kind != "ray":
            raise ConfigError("--address needs --engine ray")
