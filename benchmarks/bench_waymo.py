"""Waymo conversion throughput: segment read (range images -> points) and records, one core.

Run: ``make bench-waymo`` (``python benchmarks/bench_waymo.py``). Synthesises one 5 s
town segment (FRONT 1920x1280, TOP 64 x 2650 range images, ~160k points per frame), then
times WaymoSource.load and scene_records and reports frames/s; then reads the same segment
from its v1 TFRecord alone (full v1 frames: zlib range images, protobuf decoding) and
reports the v1 read rate against the v2 read of the same command.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.engine import limit_threads
from nova_data.records import RecordConfig, scene_records
from nova_data.sources.waymo.source import WaymoSource
from nova_data.town.config import TownConfig
from nova_data.town.waymo_export import export_waymo


def main() -> None:
    limit_threads()
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-waymo-"))
    root = export_waymo(tmp / "wod", replace(TownConfig(), scene_duration_s=5.0), 0, 1)
    src = WaymoSource(root)
    (name,) = src.scene_names()
    t = time.perf_counter()
    scene = src.load(name)
    load_s = time.perf_counter() - t
    t = time.perf_counter()
    records = scene_records(scene, RecordConfig(), split="train")
    rec_s = time.perf_counter() - t
    points = sum(len(f.lidar.points) for f in scene.frames) / len(scene.frames)
    n = len(records)
    print(f"| Waymo conversion ({os.cpu_count()} CPUs, 1 core) | value |\n| --- | ---: |")
    print(f"| frames | {n} |\n| points per frame (TOP) | {points:,.0f} |")
    print(f"| segment read (Parquet + range images -> points), frames/s | {n / load_s:.1f} |")
    print(f"| features + records, frames/s | {n / rec_s:.1f} |")
    print(f"| end to end, frames/s | {n / (load_s + rec_s):.1f} |")
    v1_root = tmp / "v1" / "training"
    v1_root.mkdir(parents=True)
    for path in (root / "tfrecord").rglob("*.tfrecord"):
        shutil.copy(path, v1_root / path.name)
    v1 = WaymoSource(v1_root.parent)
    t = time.perf_counter()
    v1.load(name)
    v1_s = time.perf_counter() - t
    print(
        f"| v1 TFRecord segment read, frames/s (vs v2 read) | {n / v1_s:.1f} "
        f"({load_s / v1_s:.2f}x) |"
    )


if __name__ == "__main__":
    sys.exit(main())
