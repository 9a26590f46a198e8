"""build-shards against a user's own devkit pipeline: per added key frame, and end to end.

Run: ``make bench-keyframes`` (needs ``.venv-devkit``: ``make devkit``). Synthesises two
nuScenes-layout dataroots of a town with real-scale map element counts (``--grid 9``:
~1,000 lanes, connectors and walkways, ~185,000 map nodes): 3 scenes of 5 s (11 key frames each)
and 3 scenes of 20 s (41 each: a real nuScenes scene), 2 Hz key frames, 1600x900
CAM_FRONT, real-size LIDAR_TOP. On each, in one command:

* the devkit pipeline (tests/devkit/devkit_pipeline.py, in the devkit's venv): image
  decode + resize, get_map_mask for 5 layers, map_pointcloud_to_image, a z-buffer, a
  morphological fill, patch means;
* ``nova-data build-shards --workers 1`` as a user runs it (a fresh process; every
  feature, validation, the Parquet write, the manifest), first with an empty cache folder
  (it indexes the tables and parses the map expansion) and then again into a fresh
  ``--out`` with the cache filled.

"Per added key frame" is the slope between the two dataroots: (time for 123 frames - time
for 33) / 90, so start-up and per-process costs cancel; the devkit's is the median
of its timed frame loop. "End to end" is the wall time of the whole process for the 33
frames. Ratios are devkit / nova-data (higher is faster). Process wall times are medians
of ``--repeats`` runs.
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
from nova_data.town.export.nuscenes_export import export_nuscenes

ROOT = Path(__file__).resolve().parents[1]
ONE_THREAD = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def _wall(cmd: list[str], env: dict[str, str]) -> tuple[float, str]:
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return wall, proc.stdout


def _devkit(python: str, root: Path, repeats: int) -> dict[str, float]:
    runs = []
    for _ in range(repeats):
        script = ROOT / "tests" / "devkit" / "devkit_pipeline.py"
        cmd = [python, str(script), str(root), "v1.0-mini"]
        wall, out = _wall(cmd, {**os.environ, **ONE_THREAD})
        runs.append({**json.loads(out.strip().splitlines()[-1]), "wall_s": wall})
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def _build(root: Path, tmp: Path, repeats: int) -> dict[str, float]:
    """Median wall seconds of build-shards with an empty cache and with a filled one."""
    cold, warm = [], []
    env = {**os.environ, **ONE_THREAD}
    for k in range(repeats):
        cache = tmp / f"cache-{root.name}-{k}"
        for kind, times in (("cold", cold), ("warm", warm)):
            out = tmp / f"out-{root.name}-{k}-{kind}"
            cmd = [sys.executable, "-m", "nova_data_cli.main", "build-shards", "--root", str(root)]
            cmd += ["--out", str(out), "--workers", "1", "--index-cache", str(cache)]
            times.append(_wall(cmd, env)[0])
            manifest = json.loads((out / "manifest.json").read_text())
            frames = sum(shard["rows"] for shard in manifest["shards"])
            shutil.rmtree(out)
        shutil.rmtree(cache)
    return {"cold_s": statistics.median(cold), "warm_s": statistics.median(warm), "frames": frames}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--devkit-python", default=str(ROOT / ".venv-devkit" / "bin" / "python"))
    parser.add_argument("--grid", type=int, default=9, help="junctions per side of the town")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tmp", type=Path, default=None)
    args = parser.parse_args()
    if not Path(args.devkit_python).exists():
        raise SystemExit(f"{args.devkit_python}: no devkit venv (make devkit)")
    tmp = args.tmp or Path(tempfile.mkdtemp(prefix="nova-bench-keyframes-"))
    results = {}
    for frames in (10, 40):
        town = replace(
            TownConfig(), grid=(args.grid, args.grid), camera_hz=2.0, scene_duration_s=frames / 2
        )
        root = tmp / f"nus{frames}"
        if not (root / "v1.0-mini").is_dir():
            export_nuscenes(root, town, 0, 3, workers=2)
        results[frames] = {
            "devkit": _devkit(args.devkit_python, root, args.repeats),
            "nova": _build(root, tmp, args.repeats),
        }
    small, big = results[10], results[40]
    added = big["nova"]["frames"] - small["nova"]["frames"]
    nova_added = {
        kind: (big["nova"][f"{kind}_s"] - small["nova"][f"{kind}_s"]) / added * 1e3
        for kind in ("cold", "warm")
    }
    devkit_frame = statistics.median([small["devkit"]["frame_ms"], big["devkit"]["frame_ms"]])
    n = small["nova"]["frames"]
    m = big["nova"]["frames"]
    print(f"{os.cpu_count()} CPUs, one worker / one thread; {n} and {m} key frames")
    print("\n| measure | devkit pipeline | nova-data, empty cache | nova-data, cache filled |")
    print("| --- | ---: | ---: | ---: |")
    print(
        f"| per added key frame, ms | {devkit_frame:.0f} | {nova_added['cold']:.1f} "
        f"({devkit_frame / nova_added['cold']:.1f}x) | {nova_added['warm']:.1f} "
        f"({devkit_frame / nova_added['warm']:.1f}x) |"
    )
    d, b = small["devkit"], small["nova"]
    print(
        f"| end to end, {n} key frames, s | {d['wall_s']:.1f} | {b['cold_s']:.2f} "
        f"({d['wall_s'] / b['cold_s']:.1f}x) | {b['warm_s']:.2f} "
        f"({d['wall_s'] / b['warm_s']:.1f}x) |"
    )
    print(f"| devkit start-up (tables + maps), s | {d['startup_s']:.1f} | - | - |")
    print(f"\nraw: {json.dumps(results)}")


if __name__ == "__main__":
    sys.exit(main())
