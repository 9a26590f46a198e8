"""Where build-shards spends its time: per key frame, per scene and per process start-up.

Run: ``make bench-stages`` (``python benchmarks/bench_stages.py [--scenes 2 --grid 9]``).
Synthesises town scenes in the nuScenes layout at real sizes (1600x900 CAM_FRONT, 20 s
scenes of 41 key frames, real-size LIDAR_TOP sweeps) in a town with real-scale map
element counts (``--grid 9``: ~1,000 lanes, connectors and walkways), then converts them
with build-shards (one worker, in this process) while every stage function is timed by a
wrapper, and prints three tables:

* per key frame: camera (decode, resize, JPEG encode), LiDAR (into the camera),
  depth (z-buffer projection, completion, tokens, PNG16 encode), map tile, occupancy,
  agents, the record's validation and its conversion to Arrow, and the rest (goal,
  motion, text, writing row groups);
* per scene: loading it from the tables, kinematics, pre-drawing the map region;
* per process: importing the converter, opening the table index, parsing the map
  expansion and opening its parsed form from the cache (each in a fresh interpreter).

The wrappers cost about a microsecond a call; "rest" is the frame's wall time minus the
timed stages.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import nova_data.features.map_raster as map_mod
import nova_data.records as records_mod
import nova_data.sinks.parquet as parquet_mod
from nova_data.build import BuildConfig, build_shards
from nova_data.engine import limit_threads
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes

# (module, attribute, stage name, level): functions timed where records.py calls them.
FRAME_STAGES = [
    (records_mod, "camera_jpeg", "camera: decode + resize + JPEG encode", "frame"),
    (records_mod, "lidar_in_camera", "LiDAR: into the camera frame", "frame"),
    (records_mod, "project_sparse", "depth: z-buffer projection", "frame"),
    (records_mod, "complete_depth", "depth: completion", "frame"),
    (records_mod, "depth_tokens", "depth: tokens + coverage", "frame"),
    (records_mod, "depth_png16", "depth: PNG16 encode", "frame"),
    (records_mod, "occupancy", "occupancy", "frame"),
    (records_mod, "agents_in_ego", "agents in the ego frame", "frame"),
    (records_mod, "check_record", "validation (check_record)", "frame"),
    (parquet_mod, "records_to_table", "records -> Arrow table", "frame"),
    (map_mod.SceneTiles, "tile", "map tile", "frame"),
    (records_mod, "frame_features", "(frame features, all)", "frame-total"),
]
SCENE_STAGES = [
    (NuScenesSource, "load", "load the scene from the tables", "scene"),
    (records_mod, "track_kinematics", "kinematics of the ego track", "scene"),
    (map_mod, "SceneRaster", "pre-draw the map region", "scene"),
]
STARTUP = {
    "import the converter (nova_data.build)": "import nova_data.build",
    "open the table index (cached)": (
        "from nova_data.sources.nuscenes.tables import NuScenesTables; "
        "NuScenesTables(ROOT, 'v1.0-mini', index_cache=CACHE)"
    ),
    "parse the map expansion": (
        "from nova_data.sources.nuscenes.map_expansion import load_vector_map; load_vector_map(MAP)"
    ),
    "open the parsed map from the cache": (
        "from nova_data.sources.nuscenes.map_cache import cached_vector_map; "
        "cached_vector_map(MAP, CACHE)"
    ),
}


class Timers:
    def __init__(self) -> None:
        self.seconds: dict[str, list[float]] = defaultdict(list)
        self._undo: list = []

    def wrap(self, owner, name: str, label: str) -> None:
        real = getattr(owner, name)
        seconds = self.seconds[label]

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return real(*args, **kwargs)
            finally:
                seconds.append(time.perf_counter() - t)

        setattr(owner, name, timed)
        self._undo.append((owner, name, real))

    def restore(self) -> None:
        for owner, name, real in reversed(self._undo):
            setattr(owner, name, real)


def _startup(root: Path, cache: Path, map_file: Path) -> dict[str, float]:
    out = {}
    for label, code in STARTUP.items():
        code = code.replace("ROOT", repr(str(root))).replace("CACHE", repr(str(cache)))
        code = code.replace("MAP", repr(str(map_file)))
        runs = []
        for _ in range(3):
            script = f"import time; t = time.perf_counter(); {code}; print(time.perf_counter() - t)"
            proc = subprocess.run(
                [sys.executable, "-c", script], capture_output=True, text=True, check=True
            )
            runs.append(float(proc.stdout.strip().splitlines()[-1]))
        out[label] = statistics.median(runs)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--grid", type=int, default=9, help="junctions per side of the town")
    parser.add_argument("--tmp", type=Path, default=None)
    args = parser.parse_args()
    tmp = args.tmp or Path(tempfile.mkdtemp(prefix="nova-bench-stages-"))
    town = replace(TownConfig(), grid=(args.grid, args.grid), camera_hz=2.0)
    root = tmp / "nus"
    if not (root / "v1.0-mini").is_dir():
        export_nuscenes(root, town, 0, args.scenes, workers=2)
    cache = tmp / "cache"
    limit_threads()
    build_shards(  # fills the index cache and warms imports and files
        BuildConfig(out=tmp / "warm", source="nuscenes", root=root, index_cache=cache)
    )
    timers = Timers()
    for owner, name, label, _ in FRAME_STAGES + SCENE_STAGES:
        timers.wrap(owner, name, label)
    t = time.perf_counter()
    result = build_shards(
        BuildConfig(out=tmp / "out", source="nuscenes", root=root, index_cache=cache)
    )
    wall = time.perf_counter() - t
    timers.restore()
    frames = result.records
    map_file = next((root / "maps" / "expansion").glob("*.json"))
    startup = _startup(root, cache, map_file)
    expansion = json.loads(map_file.read_text())
    lanes = sum(len(expansion[k]) for k in ("lane", "lane_connector", "walkway"))
    print(
        f"{args.scenes} scenes, {frames} key frames, 1600x900 camera, map of {lanes} lanes / "
        f"connectors / walkways and {len(expansion['node'])} nodes; build-shards, 1 worker: "
        f"{wall:.1f} s, {wall / frames * 1e3:.1f} ms per key frame end to end\n"
    )
    s = timers.seconds
    frame_total = sum(s["(frame features, all)"])
    timed_frame = sum(sum(s[label]) for _, _, label, lvl in FRAME_STAGES if lvl == "frame")
    scene_total = sum(sum(s[label]) for _, _, label, _ in SCENE_STAGES)
    print("| per key frame | ms | share of the build |")
    print("| --- | ---: | ---: |")
    for _, _, label, level in FRAME_STAGES:
        if level != "frame":
            continue
        total = sum(s[label])
        print(f"| {label} | {total / frames * 1e3:.2f} | {total / wall:.1%} |")
    rest = wall - timed_frame - scene_total
    print(
        f"| rest (goal, motion, text, row-group writes, packing, manifest) | "
        f"{rest / frames * 1e3:.2f} | {rest / wall:.1%} |"
    )
    print(
        f"| (frame features alone) | {frame_total / frames * 1e3:.2f} | "
        f"{frame_total / wall:.1%} |\n"
    )
    print("| per scene | ms | share of the build |")
    print("| --- | ---: | ---: |")
    for _, _, label, _ in SCENE_STAGES:
        total = sum(s[label])
        print(f"| {label} | {total / args.scenes * 1e3:.1f} | {total / wall:.1%} |")
    print("\n| per process (fresh interpreter, median of 3) | s |")
    print("| --- | ---: |")
    for label, seconds in startup.items():
        print(f"| {label} | {seconds:.2f} |")


if __name__ == "__main__":
    sys.exit(main())
