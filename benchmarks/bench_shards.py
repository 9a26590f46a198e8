"""build-shards and Dataset throughput, one core.

Run: ``make bench-shards`` (``python benchmarks/bench_shards.py``). Synthesises 2 town
scenes (10 s, full-size camera, camera at 2 Hz), then measures: build-shards key frames/s
with 1 worker (source reading, every feature stage, validation, Parquet writing), bytes
per record, ShardDataset samples/s decoded to tensors (sequential, num_workers=0), and
random single-record latency (files open, as in a worker; the row group cold: read,
decompressed and decoded for that one access).
"""

from __future__ import annotations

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
from nova_data.dataset import ShardDataset
from nova_data.engine import limit_threads
from nova_data.town.config import TownConfig
from nova_data.town.nuscenes_export import export_nuscenes


def main() -> None:
    limit_threads()
    import torch

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-shards-"))
    root = export_nuscenes(
        tmp / "nus", replace(TownConfig(), scene_duration_s=10.0, camera_hz=2.0), 0, 2
    )
    t = time.perf_counter()
    result = build_shards(BuildConfig(out=tmp / "ds", source="nuscenes", root=root, workers=1))
    build_s = time.perf_counter() - t
    ShardDataset(tmp / "ds")[0]  # warm-up: first-use imports (pyarrow.compute, cv2 codecs)
    rates = []
    for _ in range(3):
        ds = ShardDataset(tmp / "ds")
        t = time.perf_counter()
        for i in range(len(ds)):
            ds[i]
        rates.append(len(ds) / (time.perf_counter() - t))
    seq = statistics.median(rates)
    latencies = []
    ds = ShardDataset(tmp / "ds")
    for k in range(len(ds.shards.shards)):  # files are kept open per worker, as in training
        ds.shards.file(k)
    for i in random.Random(0).sample(range(len(ds)), min(30, len(ds))):
        ds.shards._cache.clear()  # cold row group: read and decompress it, decode the record
        t = time.perf_counter()
        ds[i]
        latencies.append((time.perf_counter() - t) * 1e3)
    rows = {
        "build-shards key frames/s (1 worker, end to end)": result.records / build_s,
        "bytes per record": result.bytes / result.records,
        "ShardDataset samples/s to tensors (1 core)": seq,
        "random single-record latency, files open, cold row group (ms, median)": statistics.median(
            latencies
        ),
    }
    print(f"| measure ({os.cpu_count()} CPUs) | value |\n| --- | ---: |")
    for name, value in rows.items():
        print(f"| {name} | {value:,.1f} |")
    print(json.dumps({"records": result.records, "shards": result.shards}))


if __name__ == "__main__":
    sys.exit(main())
