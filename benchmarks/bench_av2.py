"""The AV2 source against the nuScenes source: per added key frame on one core.

Run: ``make bench-av2`` (``python benchmarks/bench_av2.py [--repeats N]``). Synthesises
the same town (seed 0) twice per layout: a nuScenes dataroot (CAM_FRONT 1600x900 = 1.44
MP, 2 Hz key frames, LIDAR_TOP 32 beams; scenes of 4 s and 24 s, 9 and 49 key frames)
and an AV2 root (ring cameras 1380x1044, so ring_front_center is 1044x1380 = 1.44 MP,
the same pixel count; 10 Hz sweeps of both 32-beam LiDARs; logs of 4 s and 12 s, 40 and
121 key frames). On each, ``nova-data build-shards --workers
1`` in a fresh process with the default record settings. "Per added key frame" is the
slope between the two lengths, (time long - time short) / (frames long - frames short),
so start-up and per-scene costs cancel; wall times are medians of ``--repeats`` runs.
The ratio is AV2 / nuScenes (below 1: AV2 is faster per key frame).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.town.config import TownConfig
from nova_data.town.export.synth import synthesize

ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
# synth format -> (build-shards source, the short and the long scene, s)
LAYOUTS = {"nuscenes": ("nuscenes", (4.0, 24.0)), "av2": ("av2", (4.0, 12.0))}


def _build(source: str, root: Path, out: Path) -> float:
    cmd = [sys.executable, "-m", "nova_data_cli.main", "build-shards", "--source", source]
    cmd += ["--root", str(root), "--out", str(out), "--workers", "1"]
    env = {**os.environ, **ONE_THREAD}
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return wall


def _records(out: Path) -> int:
    return sum(e["records"] for e in json.loads((out / "manifest.json").read_text())["episodes"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-av2-"))
    # The nuScenes camera at the key-frame rate: records read key frames only.
    config = replace(TownConfig(), av2_image_size=(1380, 1044), camera_hz=2.0)
    rows = {}
    for fmt, (source, lengths) in LAYOUTS.items():
        timing = {}
        for seconds in lengths:
            root = synthesize(
                fmt,
                tmp / f"{fmt}-{seconds:g}",
                replace(config, scene_duration_s=seconds),
                seed=0,
                scenes=1,
            )
            walls, frames = [], 0
            for k in range(args.repeats):
                out = tmp / f"out-{fmt}-{seconds:g}-{k}"
                walls.append(_build(source, root, out))
                frames = _records(out)
                shutil.rmtree(out)
            timing[seconds] = (statistics.median(walls), frames)
        (short_s, short_n), (long_s, long_n) = (timing[s] for s in lengths)
        rows[fmt] = ((long_s - short_s) / (long_n - short_n) * 1e3, short_n, long_n)
    print(
        f"| per added key frame, build-shards --workers 1 ({os.cpu_count()} CPUs) | ms | frames |"
    )
    print("| --- | ---: | ---: |")
    for fmt, (ms, a, b) in rows.items():
        print(f"| {fmt} | {ms:.1f} | {a} -> {b} |")
    print(f"| AV2 / nuScenes | {rows['av2'][0] / rows['nuscenes'][0]:.2f}x | |")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
