"""Weighted mixtures of shard datasets, streamed, deterministic, resumable.

``ShardMixture([ShardIterableDataset(a), ShardIterableDataset(b)], weights=[3, 1])``
draws from its sources in fixed proportions. An epoch of the mixture is a global order
of (source, record) pairs fixed by (seed, epoch), split over ranks and DataLoader workers
and resumed on any number of them exactly as :class:`ShardIterableDataset` is (the same
stream logic). Two ways to draw (``replacement``):

* ``False`` (default): every source's records at most once per mixture epoch. Source i
  gives ``round(w_i / sum(w) * samples)`` records, the first of its own epoch order, and
  the sources are interleaved by a seeded permutation; ``samples`` defaults to the most
  the weights allow without repeating a record: ``min_i(len_i * sum(w) / w_i)``.
* ``True``: every draw picks a source with probability ``w_i / sum(w)`` and a record of
  it uniformly; ``samples`` defaults to the sources' total.

The sources must hold records of one kind: the same contract version and the same array
sizes (``dims``); a ShardError names the first field that differs. Each source reads with
its own columns and transform; the mixture's rank / world_size / batch_size split the
stream (the sources' own are not used).
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from nova_data.errors import ConfigError, ShardError
from nova_data.reading.dataset import ShardIterableDataset, _ElasticStream

__all__ = ["ShardMixture"]

log = logging.getLogger(__name__)


def _check_same_kind(sources: Sequence[ShardIterableDataset]) -> None:
    first = sources[0].shards
    for i, src in enumerate(sources[1:], 1):
        other = src.shards
        a, b = first.manifest.schema_version, other.manifest.schema_version
        if a != b:
            raise ShardError(
                f"mixture source {i} ({other.root}): record contract v{b}, source 0 "
                f"({first.root}) v{a}; build both with one converter version"
            )
        for key in sorted(set(first.dims) | set(other.dims)):
            if first.dims.get(key) != other.dims.get(key):
                raise ShardError(
                    f"mixture source {i} ({other.root}): dims.{key} = {other.dims.get(key)}, "
                    f"source 0 ({first.root}) has {first.dims.get(key)}"
                )
        rec_a, rec_b = first.manifest.record_config, other.manifest.record_config
        differ = sorted(k for k in set(rec_a) | set(rec_b) if rec_a.get(k) != rec_b.get(k))
        if differ:
            log.warning("mixture source %d (%s): record settings %s differ", i, other.root, differ)


class ShardMixture(_ElasticStream):
    """Samples from ``sources`` in the proportions ``weights`` (see the module doc)."""

    def __init__(
        self,
        sources: Sequence[ShardIterableDataset],
        weights: Sequence[float],
        *,
        samples: int | None = None,
        replacement: bool = False,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        batch_size: int = 1,
    ) -> None:
        if not sources or len(sources) != len(weights):
            raise ConfigError(f"mixture: {len(sources)} sources and {len(weights)} weights")
        if not all(isinstance(s, ShardIterableDataset) for s in sources):
            raise ConfigError("mixture: every source must be a ShardIterableDataset")
        numbers = all(
            isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            for v in weights
        )
        w = np.asarray(weights, np.float64) if numbers else np.array([np.nan])
        if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
            raise ConfigError(
                f"mixture: weights {list(weights)} must be finite numbers >= 0, not all 0"
            )
        if w.max() > 1e300:  # weights near the float limit: their sum would overflow
            w = w / w.max()
        _check_same_kind(sources)
        self._start(seed, rank, world_size, batch_size)
        self.sources, self.weights, self.replacement = list(sources), w / w.sum(), replacement
        sizes = np.array([sum(n for _, _, n in s.shards.units) for s in sources])
        if samples is None:
            if replacement:
                samples = int(sizes.sum())
            else:
                used = self.weights > 0
                samples = int(np.floor(np.min(sizes[used] / self.weights[used])))
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
            raise ConfigError(f"mixture: samples {samples!r} is not a positive integer")
        self.samples, self._sizes = int(samples), sizes
        if not replacement:
            counts = self._counts()
            over = [i for i, (c, n) in enumerate(zip(counts, sizes)) if c > n]
            if over:
                i = over[0]
                raise ConfigError(
                    f"mixture: {self.samples} samples need {counts[i]} records of source {i}, "
                    f"which has {sizes[i]}: fewer samples, or replacement=True"
                )

    def _counts(self) -> list[int]:
        """Records per source in an epoch without replacement: largest remainders, so the
        counts sum to ``samples`` and follow the weights as closely as whole numbers can."""
        exact = self.weights * self.samples
        counts = np.floor(exact).astype(int)
        for i in np.argsort(-(exact - counts), kind="stable")[: self.samples - counts.sum()]:
            counts[i] += 1
        return [int(c) for c in counts]

    def __len__(self) -> int:
        return self.samples

    def stream_id(self) -> str:
        parts = [s.stream_id() for s in self.sources]
        spec = ["mixture", parts, self.weights.tolist(), self.samples, self.replacement]
        return hashlib.sha256(json.dumps(spec).encode()).hexdigest()[:16]

    def epoch_size(self) -> int:
        return self.samples

    def epoch_order(self, epoch: int | None = None) -> list[tuple[int, Any]]:
        """(source, item of the source's epoch order) of every sample of ``epoch``."""
        epoch = self.epoch if epoch is None else epoch
        rng = np.random.default_rng([self.seed, epoch, 1])  # 1: not any source's stream
        orders = [s.epoch_order(epoch) for s in self.sources]
        if self.replacement:
            picks = rng.choice(len(self.sources), size=self.samples, p=self.weights)
            rows = rng.random(self.samples)
            return [(int(i), orders[i][int(u * self._sizes[i])]) for i, u in zip(picks, rows)]
        labels = np.repeat(np.arange(len(self.sources)), self._counts())
        labels = labels[rng.permutation(len(labels))]
        taken = [0] * len(self.sources)
        out = []
        for i in labels:
            out.append((int(i), orders[i][taken[i]]))
            taken[i] += 1
        return out

    def read(self, item: tuple[int, Any]) -> Any:
        source, inner = item
        return self.sources[source].read(inner)
