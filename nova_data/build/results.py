"""What a build's pieces return: a scene's result (as its done marker records it) and the
build's summary."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from nova_data.sinks.base import ShardInfo

__all__ = ["BuildResult", "SceneResult", "SceneStats"]


@dataclass(frozen=True)
class SceneStats:
    """What the manifest's normalisation keeps of a scene's records: their count and the
    sums and sums of squares of speed (m/s) and steering (rad)."""

    n: int = 0
    speed_sum: float = 0.0
    speed_sq: float = 0.0
    steer_sum: float = 0.0
    steer_sq: float = 0.0

    def add(self, speed: float, steer: float) -> SceneStats:
        return SceneStats(
            self.n + 1,
            self.speed_sum + speed,
            self.speed_sq + speed**2,
            self.steer_sum + steer,
            self.steer_sq + steer**2,
        )


@dataclass(frozen=True)
class SceneResult:
    """One scene job's outcome, kept in the scene's done marker and read back on resume.

    A converted scene has ``split``, ``log_id``, ``part`` (its records as one Parquet
    file under ``.state/parts/``) and ``episode`` (its manifest entry); a failed one has
    ``error`` (kind and message), ``error_type`` and ``error_at`` (what was being read).
    """

    scene: str
    config_hash: str
    error: str | None = None
    error_type: str = ""
    error_at: str = ""
    split: str | None = None
    log_id: str | None = None
    part: ShardInfo | None = None
    episode: dict[str, Any] = field(default_factory=dict)
    stats: SceneStats = field(default_factory=SceneStats)
    peak_rss_mb: float = 0.0
    resumed: bool = False

    @property
    def ok(self) -> bool:
        return self.error is None and self.part is not None

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out.pop("resumed")
        return out

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> SceneResult:
        """The result a marker holds (KeyError / TypeError / ValueError when it is not one)."""
        raw = dict(raw)
        part = raw.pop("part", None)
        stats = raw.pop("stats", None) or {}
        return replace(
            cls(**raw),
            part=None if part is None else ShardInfo(**part),
            stats=SceneStats(**stats),
        )


@dataclass
class BuildResult:
    """A build's summary: the manifest's path in the output filesystem, records, shard
    files, bytes, the failed scenes, scenes reused from an earlier run, whether the run
    failed (``--on-error``) and the largest peak RSS of a process that built scenes."""

    manifest_path: str
    records: int
    shards: int
    bytes: int
    errors: list[dict[str, str]]
    skipped_done: int
    failed: bool
    peak_worker_rss_mb: float = 0.0
