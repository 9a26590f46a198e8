"""Waymo conversion throughput and memory: segment read, records, build-worker peak RSS.

Run: ``make bench-waymo`` (``python benchmarks/bench_waymo.py [SECONDS]``, default 5).
Synthesises one town segment of SECONDS (FRONT 1920x1280, TOP 64 x 2650 range images,
~160k points per frame; a real segment is 20 s), then on one core: reads every frame's
JPEG and TOP points (the source defers them to the frame), builds the records end to
end, and reads the same segment from its v1 TFRecord alone (full v1 frames: zlib range
images, protobuf decoding), reported against the v2 read of the same command. Last,
``nova-data build-shards`` on each layout in a fresh process reports the worker's peak RSS
(VmHWM, from the segment's done marker).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.engine import limit_threads
from nova_data.records import RecordConfig, scene_records
from nova_data.sources.waymo.source import WaymoSource
from nova_data.town.config import TownConfig
from nova_data.town.export.waymo_export import export_waymo


def _read_all(src: WaymoSource, name: str) -> tuple[float, float]:
    """Seconds to load the segment and read every frame's payloads; mean points/frame."""
    t = time.perf_counter()
    scene = src.load(name)
    points = 0
    for frame in scene.frames:
        frame.camera.load_jpeg()
        points += len(frame.lidar.load_points())
    return time.perf_counter() - t, points / len(scene.frames)


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    limit_threads()
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-waymo-"))
    root = export_waymo(tmp / "wod", replace(TownConfig(), scene_duration_s=seconds), 0, 1)
    src = WaymoSource(root)
    (name,) = src.scene_names()
    read_s, points = _read_all(src, name)
    t = time.perf_counter()
    records = scene_records(src.load(name), RecordConfig(), split="train")
    e2e_s = time.perf_counter() - t
    n = len(records)
    print(f"| Waymo conversion ({os.cpu_count()} CPUs, 1 core) | value |\n| --- | ---: |")
    print(f"| frames | {n} |\n| points per frame (TOP) | {points:,.0f} |")
    print(f"| segment read (Parquet + range images -> points), frames/s | {n / read_s:.1f} |")
    print(f"| features + records (read excluded), frames/s | {n / (e2e_s - read_s):.1f} |")
    print(f"| end to end, frames/s | {n / e2e_s:.1f} |")
    v1_root = tmp / "v1" / "training"
    v1_root.mkdir(parents=True)
    for path in (root / "tfrecord").rglob("*.tfrecord"):
        shutil.copy(path, v1_root / path.name)
    v1_s, _ = _read_all(WaymoSource(v1_root.parent), name)
    print(
        f"| v1 TFRecord segment read, frames/s (vs v2 read) | {n / v1_s:.1f} "
        f"({read_s / v1_s:.2f}x) |"
    )
    for label, data in (("v2", root), ("v1", v1_root.parent)):
        out = tmp / f"out-{label}"
        # A fresh process (one segment is converted in the calling process): its VmHWM is
        # what one worker needs for one segment, packing included.
        cli = [sys.executable, "-m", "nova_data_cli.main", "build-shards", "--source", "waymo"]
        subprocess.run(
            [*cli, "--root", str(data), "--out", str(out)],
            check=True,
            capture_output=True,
        )
        peak = json.loads((out / ".state" / f"{name}.json").read_text())["peak_rss_mb"]
        print(f"| build-shards peak worker RSS, {label}, MB | {peak:,.0f} |")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
