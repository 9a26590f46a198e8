"""Peak memory per build worker stays flat as the number of scenes grows."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.town.config import TownConfig

BUDGET_MB = 1536  # the documented per-worker bound (docs/scaling.md)


@pytest.fixture(scope="module")
def large_town(tmp_path_factory) -> Path:
    """Eight 2 s scenes in a 9x9-junction town: a map with real-scale element counts."""
    from nova_data.town.nuscenes_export import export_nuscenes

    config = TownConfig(
        grid=(9, 9), scene_duration_s=2.0, camera_hz=2.0, image_size=(480, 270), vehicles=10
    )
    return export_nuscenes(tmp_path_factory.mktemp("large") / "nuscenes", config, 0, 8, workers=2)


def test_peak_worker_rss_is_flat_as_scenes_grow(large_town, small_record_config, tmp_path):
    expansion = json.loads((large_town / "maps/expansion/boston-seaport.json").read_text())
    # Real-scale element counts (as in benchmarks/bench_features.py): ~1,000 lanes,
    # connectors and walkways over some 380,000 nodes.
    elements = sum(len(expansion[k]) for k in ("lane", "lane_connector", "walkway"))
    assert elements > 1000 and len(expansion["node"]) > 100_000
    peaks = {}
    for n in (2, 8):
        scenes = tuple(f"scene-{i:04d}" for i in range(1, n + 1))
        result = build_shards(
            BuildConfig(
                out=tmp_path / f"n{n}",
                source="nuscenes",
                root=large_town,
                scenes=scenes,
                workers=2,  # spawned processes: each reports its own peak
                record=small_record_config,
            )
        )
        assert not result.errors and result.records == 5 * n
        peaks[n] = result.peak_worker_rss_mb
    assert 0 < peaks[8] <= BUDGET_MB
    # Four times the scenes per worker, the same peak (allocator noise aside).
    assert peaks[8] <= peaks[2] * 1.10 + 32, peaks
