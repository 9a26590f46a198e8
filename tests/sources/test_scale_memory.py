"""Peak memory per build worker stays flat as the number of scenes grows."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import town_scene_names

pytestmark = pytest.mark.slow  # builds in subprocesses to measure memory: `make test-fast` skips it

BUDGET_MB = 1536  # the documented per-worker bound (docs/scaling.md)


@pytest.fixture(scope="module")
def large_town(tmp_path_factory) -> Path:
    """Eight 2 s scenes in a 9x9-junction town: a map with real-scale element counts."""
    from nova_data.town.export.nuscenes_export import export_nuscenes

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
        scenes = tuple(town_scene_names(n, "v1.0-mini"))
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


@pytest.fixture(scope="module")
def waymo_segments(tmp_path_factory) -> dict[int, Path]:
    """Town Waymo segments of 1.5 s and 6 s (16 and 61 frames) with real-size TOP scans
    (64 x 2650 range images with per-pixel poses, ~160,000 points per frame; the camera
    is reduced)."""
    from nova_data.town.export.waymo_export import export_waymo

    roots = {}
    for seconds in (1.5, 6.0):
        config = TownConfig(scene_duration_s=seconds, waymo_image_size=(480, 320))
        out = tmp_path_factory.mktemp(f"waymo{seconds}") / "waymo"
        roots[seconds] = export_waymo(out, config, 0, 1)
    return roots


# One segment is converted in the calling process, so each build runs in a fresh one.
BUILD_ONE = """
import json, sys
from pathlib import Path
from nova_data.build import BuildConfig, build_shards
from nova_data.features.depth import DepthConfig
from nova_data.features.map_raster import MapRasterConfig
from nova_data.records import RecordConfig
record = RecordConfig(
    image_size=(64, 64), depth=DepthConfig(width=320, height=180), map=MapRasterConfig(size_px=64)
)
r = build_shards(BuildConfig(out=Path(sys.argv[2]), source="waymo", root=Path(sys.argv[1]),
                             record=record))
print(json.dumps({"records": r.records, "errors": r.errors, "peak": r.peak_worker_rss_mb}))
"""


@pytest.mark.parametrize("layout", ["v2", "v1"])
def test_waymo_worker_memory_does_not_grow_with_segment_length(waymo_segments, tmp_path, layout):
    # Holding a segment's range images, pixel poses and points costs ~20 MB per frame:
    # 45 more frames would add ~900 MB. Read frame by frame, the peak stays put.
    peaks, frames = {}, {}
    for seconds, root in waymo_segments.items():
        if layout == "v1":  # the same segment as a v1 download: only its TFRecord
            (record,) = list((root / "tfrecord").rglob("*.tfrecord"))
            root = tmp_path / f"v1-{seconds}" / "training"
            root.mkdir(parents=True)
            (root / record.name).write_bytes(record.read_bytes())
            root = root.parent
        run = subprocess.run(
            [sys.executable, "-c", BUILD_ONE, str(root), str(tmp_path / f"out{seconds}")],
            capture_output=True,
            text=True,
            check=True,
        )
        result = json.loads(run.stdout.strip().splitlines()[-1])
        assert not result["errors"] and result["records"] >= 10 * seconds
        peaks[seconds], frames[seconds] = result["peak"], result["records"]
    assert 0 < peaks[6.0] <= BUDGET_MB
    added = frames[6.0] - frames[1.5]
    assert peaks[6.0] - peaks[1.5] < 1.5 * added, peaks  # < 1.5 MB per added frame


# A two-worker build of one scene in a fresh driver process: the driver builds the
# table index (with the indexing child), the worker converts the scene.
BUILD_NUSCENES = """
import json, sys
from pathlib import Path
from nova_data.build import BuildConfig, build_shards
from nova_data.engine import peak_rss_mb
from nova_data.features.depth import DepthConfig
from nova_data.features.map_raster import MapRasterConfig
from nova_data.records import RecordConfig
record = RecordConfig(
    image_size=(64, 64), depth=DepthConfig(width=320, height=180), map=MapRasterConfig(size_px=64)
)
r = build_shards(BuildConfig(out=Path(sys.argv[2]), source="nuscenes", root=Path(sys.argv[1]),
                             scenes=tuple(sys.argv[3].split(",")), workers=2, record=record,
                             index_cache=Path(sys.argv[4])))
print(json.dumps({"records": r.records, "errors": r.errors, "driver": peak_rss_mb(),
                  "worker": r.peak_worker_rss_mb}))
"""
# Stated bounds on how per-process memory may grow with the tables' size, per table row
# (rows of all 13 tables), from 0.4 % to 3 % of trainval's rows. The driver indexes
# sample_data (37 bytes a row and its sort; the indexing child the other tables). A worker
# holds the index's fences and its per-sample arrays (about 0.3 bytes a row), yet measures
# 6.9-8.0 bytes a row over this range (1.3-1.5 MB), and 55-56 from 0.4 % to 6 % (a 21 MB
# step), while at trainval's full size it peaks at 237-245 MB (bench-tables), near the
# 230 MB here: the growth comes in steps this test does not explain (docs/scaling.md).
DRIVER_BYTES_PER_ROW = 60
WORKER_BYTES_PER_ROW = 12


def test_nuscenes_memory_grows_with_table_size_at_most_the_stated_slope(nuscenes_root3, tmp_path):
    from nova_data.town.export.inflate_tables import inflate_tables

    scenes = "scene-0061"
    peaks, rows = {}, {}
    for fraction in (0.004, 0.03):
        big = inflate_tables(nuscenes_root3, tmp_path / f"big{fraction}", fraction)
        rows[fraction] = sum(big.rows.values())
        out, cache = tmp_path / f"out{fraction}", tmp_path / f"cache{fraction}"
        run = subprocess.run(
            [sys.executable, "-c", BUILD_NUSCENES, str(big.root), str(out), scenes, str(cache)],
            capture_output=True,
            text=True,
            check=True,
        )
        result = json.loads(run.stdout.strip().splitlines()[-1])
        assert not result["errors"] and result["records"] > 0
        peaks[fraction] = result
    added = rows[0.03] - rows[0.004]
    assert added > 150_000  # 3 % of trainval: ~190,000 more rows
    driver = (peaks[0.03]["driver"] - peaks[0.004]["driver"]) * 2**20 / added
    worker = (peaks[0.03]["worker"] - peaks[0.004]["worker"]) * 2**20 / added
    assert driver <= DRIVER_BYTES_PER_ROW, (driver, peaks)
    assert worker <= WORKER_BYTES_PER_ROW, (worker, peaks)
    assert 0 < peaks[0.03]["worker"] <= BUDGET_MB
