"""Pack per-scene parts into shards sized by bytes, laid out by split, whole logs in order.

Scene jobs write ``<out>/.state/parts/<scene>.part`` (Parquet under an extension no
``*.parquet`` glob picks up); once every scene is done the parts of each split, sorted by
(log, scene), go to ``<out>/<split>/shard-NNNNN`` files, a new shard starting once the
current one holds ``max_shard_bytes`` of parts, and each format's sink
(:mod:`nova_data.sinks.registry`) writes its file of that shard. The packing is a pure
function of the parts, so a resumed build packs to the same bytes whatever engine or
worker wrote them, and a rerun whose parts did not change reuses the shards without
rewriting them. Parts are streamed: packing holds one part at a time.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

from nova_data.build.results import SceneResult
from nova_data.sinks.base import PackSettings, PartFiles, Sink
from nova_data.sinks.registry import SINKS
from nova_data.storage.store import Store

__all__ = ["pack", "parts_digest", "plan_shards"]


def parts_digest(results: list[SceneResult], settings: dict) -> str:
    """A digest of the converted scenes' parts and the packing settings: equal digests
    pack to equal shards."""
    items = sorted((r.scene, r.part.sha256) for r in results)
    return hashlib.sha256(json.dumps([items, settings], sort_keys=True).encode()).hexdigest()


def pack(
    store: Store,
    results: list[SceneResult],
    settings: PackSettings,
    sinks: Sequence[Sink],
    *,
    max_shard_bytes: int,
) -> list[dict[str, Any]]:
    """Write the shards of ``results`` (converted scenes) with every sink; returns their
    manifest entries."""
    shards: list[dict[str, Any]] = []
    by_split: dict[str, list[SceneResult]] = {}
    for r in sorted(results, key=lambda r: (r.log_id, r.scene)):
        by_split.setdefault(r.split, []).append(r)
    counts: dict[str, int] = {}
    for split, group in plan_shards(by_split, max_shard_bytes):
        k = counts[split] = counts.get(split, -1) + 1
        base = f"{split}/shard-{k:05d}"
        parts = PartFiles(store, [r.part.path for r in group])
        extra = {
            "split": split,
            "scenes": [r.scene for r in group],
            "logs": sorted({r.log_id for r in group}),
        }
        for sink in sinks:
            info = sink.write(parts, base + sink.suffix, settings)
            shards.append({**asdict(info), **extra, "format": sink.name})
    _remove_stale(store, {s["path"] for s in shards})
    return shards


def _remove_stale(store: Store, keep: set[str]) -> None:
    """Shards of an earlier build (of any format) that this packing did not rewrite
    would be stale."""
    suffixes = tuple(sink.suffix for sink in SINKS.values())
    for folder in store.dirs():
        for old in store.files(folder):
            name = old.rsplit("/", 1)[-1]
            if name.startswith("shard-") and name.endswith(suffixes) and old not in keep:
                store.delete(old)


def plan_shards(
    by_split: dict[str, list[SceneResult]], max_shard_bytes: int
) -> list[tuple[str, list[SceneResult]]]:
    """(split, scene results) per shard: parts in (log, scene) order, cut by bytes.

    A new shard starts once the current one holds ``max_shard_bytes`` of parts; the plan
    depends only on the parts, never on which worker or engine wrote them.
    """
    plan = []
    for split in sorted(by_split):
        group, size = [], 0
        for r in by_split[split]:
            group.append(r)
            size += r.part.bytes
            if size >= max_shard_bytes:
                plan.append((split, group))
                group, size = [], 0
        if group:
            plan.append((split, group))
    return plan
