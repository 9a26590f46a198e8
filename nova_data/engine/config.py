"""How scene jobs are run: the engine's settings and the registry of engines."""

from __future__ import annotations

from dataclasses import dataclass

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, setting
from nova_data.errors import ConfigError

__all__ = ["ENGINES", "EngineConfig"]

# Engine name -> "module:class" of its Engine (nova_data.engine.protocol), imported when
# used: Ray is an optional extra.
ENGINES = {
    "local": "nova_data.engine.local:LocalEngine",
    "ray": "nova_data.engine.ray_tasks:RayEngine",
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

    kind: str = setting(
        "local",
        "Run scene tasks in local worker processes or as Ray tasks (nova-data[ray]).",
        choices=tuple(sorted(ENGINES)),
        cli=CliForm(flag="--engine"),
    )
    address: str | None = setting(
        None,
        "Ray cluster to join (auto, HOST:PORT, ray://HOST:10001) [default: a private "
        "local Ray instance with --workers CPUs].",
    )
    cpus_per_task: float = setting(1.0, "Ray: CPUs reserved per scene task.", low=0.0, cli=None)
    memory_mb: float = setting(
        1536.0,
        "Ray: memory reserved per scene task.",
        low=1.0,
        cli=CliForm(flag="--task-memory-mb"),
    )
    max_retries: int = setting(3, "Ray: reruns of a scene task whose worker died.", low=0)

    def __post_init__(self) -> None:
        check_declared(self, "engine.")
        if self.address and self.kind != "ray":
            raise ConfigError("--address needs --engine ray")
