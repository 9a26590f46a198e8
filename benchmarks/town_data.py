"""Town datasets the benchmarks share: a nuScenes-layout dataroot and shards built from it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from nova_data.build import BuildConfig, build_shards
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes, town_version


def town_shards(tmp: Path, scenes: int, name: str = "shards", **build) -> Path:
    """``tmp/<name>``: build-shards of ``scenes`` 20 s town scenes (2 Hz key frames, default
    record config, splits by log hash) in ``tmp/nus``; both made once and reused."""
    root = tmp / "nus"
    version = town_version(scenes)  # above 10 scenes the export is v1.0-trainval
    if not (root / version).is_dir():
        export_nuscenes(root, replace(TownConfig(), camera_hz=2.0), 0, scenes, workers=2)
    out = tmp / name
    if not (out / "manifest.json").is_file():
        cfg = BuildConfig(
            out=out,
            source="nuscenes",
            root=root,
            source_options={"version": version},
            split_by="log-hash",
            **build,
        )
        build_shards(cfg)
    return out
