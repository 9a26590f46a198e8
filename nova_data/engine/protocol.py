"""What an engine is: the written interface every engine of ``ENGINES`` implements."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from nova_data.engine.config import EngineConfig

__all__ = ["Engine", "Jobs"]


@dataclass(frozen=True)
class Jobs:
    """``count`` jobs, ``job(context, i)`` for i in 0..count-1, where each process that
    runs some of them builds ``context = setup(*setup_args)`` once. ``setup``, its
    arguments and ``job`` travel to worker processes: module-level functions and
    picklable values."""

    setup: Callable[..., Any]
    setup_args: tuple
    job: Callable[[Any, int], Any]
    count: int


class Engine(Protocol):
    """Runs :class:`Jobs` (the local process pool, Ray tasks). Jobs are idempotent (they
    publish whole files), so an engine may rerun one whose worker died."""

    def prepare(self, workers: int, preload: tuple[str, ...]) -> None:
        """Start what ``workers`` workers need before the first job is given (importing
        the modules ``preload`` names), and return at once; nothing to start: no-op."""

    def run(self, jobs: Jobs, workers: int, config: EngineConfig) -> Iterator[tuple[int, Any]]:
        """Yield ``(i, job(context, i))`` for every job as it finishes, in any order."""
