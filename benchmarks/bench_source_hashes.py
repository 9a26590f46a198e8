"""What recording the source files' sha256 in the manifest costs a build (``make
bench-source-hashes``, ``python benchmarks/bench_source_hashes.py [--scenes 3 --seconds 20]``).

Synthesises town scenes in the nuScenes layout (full-size camera at 2 Hz, real-size
LIDAR_TOP), then builds them with one worker ``--repeats`` times each with and without
``source_hashes``, alternately, every build into a fresh folder with the index cache warm,
and prints both medians and their ratio (the same command measures both: a ratio, not a
timing). It also prints the bytes hashed per key frame and the hashing alone, timed on
those files.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.build import BuildConfig, build_shards
from nova_data.engine import limit_threads
from nova_data.storage.store import sha256_of
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes


def _build(root: Path, out: Path, cache: Path, hashes: bool) -> tuple[float, int]:
    t = time.perf_counter()
    cfg = BuildConfig(
        out=out, source="nuscenes", root=root, workers=1, index_cache=cache, source_hashes=hashes
    )
    result = build_shards(cfg)
    return time.perf_counter() - t, result.records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    limit_threads()
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-hashes-"))
    config = replace(TownConfig(), scene_duration_s=args.seconds, camera_hz=2.0)
    root = export_nuscenes(tmp / "nus", config, 0, args.scenes)
    cache = tmp / "cache"
    _build(root, tmp / "warm", cache, True)  # the index and map caches filled
    times: dict[bool, list[float]] = {True: [], False: []}
    records = 0
    for run in range(args.repeats):
        for hashes in (True, False) if run % 2 == 0 else (False, True):
            took, records = _build(root, tmp / f"ds-{run}-{hashes}", cache, hashes)
            times[hashes].append(took)
    import json

    manifest = json.loads((tmp / "ds-0-True" / "manifest.json").read_text())
    files = [f for e in manifest["episodes"] for f in e["source_files"]]
    hashed = sum(f["bytes"] for f in files)
    t = time.perf_counter()
    for f in files:
        sha256_of(root / f["path"])
    alone = time.perf_counter() - t
    on, off = statistics.median(times[True]), statistics.median(times[False])
    print(f"{records} key frames, {len(files)} files, {hashed / records / 1e6:.2f} MB a key frame")
    print(f"build with hashes: median {on:.2f} s ({', '.join(f'{v:.2f}' for v in times[True])})")
    print(f"build without:     median {off:.2f} s ({', '.join(f'{v:.2f}' for v in times[False])})")
    print(f"ratio with / without: {on / off:.3f}x")
    print(f"hashing alone: {alone:.2f} s ({alone / off:.1%} of a build without)")


if __name__ == "__main__":
    main()
