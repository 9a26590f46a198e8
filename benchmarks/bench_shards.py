"""build-shards and Dataset throughput, one core.

Run: ``make bench-shards`` (``python benchmarks/bench_shards.py [--scenes 4 --seconds 20]``).
Synthesises town scenes in the nuScenes layout (full-size camera, camera at 2 Hz; 20 s is
a real nuScenes scene's length, 41 key frames), then measures, three times each, with the
median and the range printed:

* build-shards key frames/s with 1 worker, end to end (source reading, every feature
  stage, validation, Parquet writing, packing), each build into a fresh folder; the
  process's one-time costs (pyarrow's first use imports pandas, ~0.4 s) fall in the first;
* bytes per record;
* ShardDataset samples/s decoded to tensors (sequential, num_workers=0);
* random single-record latency (files open, as in a worker; the row group cold: read and
  decompressed, and the record decoded, for that one access), the median of 40 accesses.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.build import BuildConfig, build_shards
from nova_data.engine import limit_threads
from nova_data.reading.dataset import ShardDataset
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes


def _median_range(values: list[float]) -> str:
    return f"{statistics.median(values):,.1f} ({min(values):,.1f}-{max(values):,.1f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    limit_threads()
    import torch

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-shards-"))
    config = replace(TownConfig(), scene_duration_s=args.seconds, camera_hz=2.0)
    root = export_nuscenes(tmp / "nus", config, 0, args.scenes)
    builds = []
    for run in range(3):
        t = time.perf_counter()
        result = build_shards(
            BuildConfig(out=tmp / f"ds{run}", source="nuscenes", root=root, workers=1)
        )
        builds.append(result.records / (time.perf_counter() - t))
    data = tmp / "ds0"
    ShardDataset(data)[0]  # warm-up: first-use imports (pyarrow.compute, cv2 codecs)
    rates = []
    for _ in range(3):
        ds = ShardDataset(data)
        t = time.perf_counter()
        for i in range(len(ds)):
            ds[i]
        rates.append(len(ds) / (time.perf_counter() - t))
    latencies = []
    ds = ShardDataset(data)
    for k in range(len(ds.shards.shards)):  # files are kept open per worker, as in training
        ds.shards.file(k)
    for i in random.Random(0).sample(range(len(ds)), min(40, len(ds))):
        ds.shards._cache.clear()  # cold row group: read and decompress it, decode the record
        t = time.perf_counter()
        ds[i]
        latencies.append((time.perf_counter() - t) * 1e3)
    print(f"| measure ({os.cpu_count()} CPUs, {result.records} key frames) | median (range) |")
    print("| --- | ---: |")
    print(f"| build-shards key frames/s (1 worker, end to end) | {_median_range(builds)} |")
    print(f"| bytes per record | {result.bytes / result.records:,.0f} |")
    print(f"| ShardDataset samples/s to tensors (1 core) | {_median_range(rates)} |")
    print(
        "| random single-record latency, files open, cold row group (ms) | "
        f"{statistics.median(latencies):.1f} |"
    )
    print(json.dumps({"records": result.records, "shards": result.shards}))


if __name__ == "__main__":
    sys.exit(main())
