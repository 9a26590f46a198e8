"""The manifest of a build: every shard, episode, split and failure, and the label
statistics, read back through :class:`nova_data.contract.manifest.Manifest` so that what
is written is what every reader accepts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from nova_data.build.config import BuildConfig
from nova_data.build.results import SceneResult
from nova_data.build.splits import SPLITS
from nova_data.contract.manifest import MANIFEST_FORMAT, Manifest
from nova_data.sources.protocol import Source
from nova_data.storage.store import Store
from nova_data.version import __version__

__all__ = ["build_manifest"]


def build_manifest(
    cfg: BuildConfig,
    store: Store,
    source: Source,
    root: Path | None,
    results: list[SceneResult],
    shards: list[dict],
    digest: str,
) -> Manifest:
    """The manifest of a build of ``results`` (every scene, failed ones included) packed
    into ``shards``; ``root``: the dataset root read (the town's synthesised one)."""
    ok = [r for r in results if r.ok]
    raw = {
        "format": MANIFEST_FORMAT,
        "schema_version": cfg.record.contract_version,
        "code_version": __version__,
        "config": cfg.content(),
        "config_hash": cfg.config_hash,
        "dims": cfg.record.dims,
        "map_layers": list(cfg.record.map.layers),
        "source": {
            "kind": cfg.source,
            "version": getattr(source, "version", None),
            "root": _source_root(store, root),
        },
        "shards": shards,
        "parts_digest": digest,
        "episodes": [r.episode for r in ok],
        "splits": {split: sorted({r.log_id for r in ok if r.split == split}) for split in SPLITS},
        "normalisation": _normalisation(cfg, ok),
        "errors": [
            {"scene": r.scene, "reason": r.error, "error_type": r.error_type, "at": r.error_at}
            for r in results
            if not r.ok
        ],
    }
    return Manifest.from_json(json.loads(json.dumps(raw)), "manifest.json")


def _normalisation(cfg: BuildConfig, ok: list[SceneResult]) -> dict[str, Any]:
    """Speed and steering mean / std over the train split's records (every record when
    there is no train split)."""
    train = [r.stats for r in ok if r.split == "train"] or [r.stats for r in ok]
    n = sum(s.n for s in train)

    def moments(sums: str, squares: str) -> dict[str, float]:
        if n == 0:
            return {"mean": 0.0, "std": 0.0}
        mean = sum(getattr(s, sums) for s in train) / n
        var = max(sum(getattr(s, squares) for s in train) / n - mean * mean, 0.0)
        return {"mean": mean, "std": var**0.5}

    return {
        "speed_mps": moments("speed_sum", "speed_sq"),
        "steer_rad": moments("steer_sum", "steer_sq"),
        "v_max_mps": cfg.record.motion.v_max_mps,
        "records": n,
    }


def _source_root(store: Store, root: Path | None) -> str:
    """The source as the manifest names it: a root inside a local output (the town's
    synthesised one) is relative to it."""
    if root is None:
        return ""
    if store.local is not None and Path(root).is_relative_to(store.local):
        return Path(root).relative_to(store.local).as_posix()
    return str(root)
