"""build-shards frames/s with the local and the Ray engine, 1 and 2 workers.

Run: ``make bench-scale`` (``python benchmarks/bench_scale.py [--scenes 4]``). Synthesises
town scenes (10 s, full-size camera at 2 Hz) once, then builds the same dataset four times
in this one command: local engine with 1 and 2 workers, Ray engine (a private local Ray
instance) with 1 and 2 workers. Reports key frames/s end to end (scene tasks, packing,
manifest; Ray start-up included), the ratio to the local 1-worker baseline, the peak RSS
of a scene worker, and whether every build's shards are byte-identical to the baseline's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.build import BuildConfig, build_shards
from nova_data.engine import EngineConfig
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes


def _shard_digest(out: Path) -> str:
    manifest = json.loads((out / "manifest.json").read_text())
    digest = hashlib.sha256()
    for shard in manifest["shards"]:
        digest.update((out / shard["path"]).read_bytes())
    return digest.hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=4)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-scale-"))
    town = replace(TownConfig(), scene_duration_s=10.0, camera_hz=2.0)
    root = export_nuscenes(tmp / "nus", town, 0, args.scenes, workers=2)
    runs = [("local", 1), ("local", 2), ("ray", 1), ("ray", 2)]
    rows, baseline, base_digest = [], None, None
    for kind, workers in runs:
        out = tmp / f"{kind}-{workers}"
        t = time.perf_counter()
        result = build_shards(
            BuildConfig(
                out=out,
                source="nuscenes",
                root=root,
                workers=workers,
                engine=EngineConfig(kind=kind),
            )
        )
        rate = result.records / (time.perf_counter() - t)
        baseline = baseline or rate
        digest = _shard_digest(out)
        base_digest = base_digest or digest
        rows.append((kind, workers, rate, rate / baseline, result.peak_worker_rss_mb, digest))
    print(f"{args.scenes} scenes, {result.records} key frames, {os.cpu_count()} CPUs\n")
    print("| engine | workers | key frames/s | vs local x1 | peak worker RSS (MB) | same bytes |")
    print("| --- | ---: | ---: | ---: | ---: | --- |")
    for kind, workers, rate, ratio, rss, digest in rows:
        same = "yes" if digest == base_digest else "NO"
        print(f"| {kind} | {workers} | {rate:.1f} | {ratio:.2f} | {rss:.0f} | {same} |")


if __name__ == "__main__":
    sys.exit(main())
