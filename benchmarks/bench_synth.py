"""Synthesis throughput of the town: simulation, camera, LiDAR, range image, full export.

Run: ``make bench`` (or ``python benchmarks/bench_synth.py [--quick]``). Prints a Markdown
table; figures are medians over repeats on this machine. The export figure is sensor
frames written per second (CAM_FRONT images + LIDAR_TOP sweeps), with 1 and 2 workers
measured in the same process so their ratio is the parallel speed-up.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.engine import limit_threads
from nova_data.town.config import TownConfig, build_town_config
from nova_data.town.export.nuscenes_export import export_nuscenes
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.render.waymo_sensors import WaymoRig
from nova_data.town.world.drive import record_drive
from nova_data.town.world.town import Town, World


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter scenes")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    limit_threads()
    repeats = 3 if args.quick else 7
    config = TownConfig()
    town = Town.generate(config, seed=0)
    rig = SensorRig(town, paint_ground(town.layout, town.network), config)
    waymo = WaymoRig(rig, config.waymo_image_size)
    log = record_drive(World(town, scene_seed=0), 4.0)
    pose, actors = log.world_from_ego(2.0), log.boxes(2.0)
    rows = {}
    sim_s = _median_s(lambda: record_drive(World(town, scene_seed=1), 10.0), max(1, repeats // 3))
    rows["world simulation (20 Hz steps, 11 vehicles)"] = 200 / sim_s
    stages = {
        "CAM_FRONT render 1600x900 + depth": lambda: rig.camera(pose, actors, 2.0),
        "LIDAR_TOP sweep (32 x 1085 rays)": lambda: rig.lidar(pose, actors),
        "Waymo FRONT render 1920x1280": lambda: waymo.camera(pose, actors, 2.0),
        "Waymo TOP range image (64 x 2650)": lambda: waymo.range_image(pose, actors),
    }
    for name, fn in stages.items():
        rows[name] = 1 / _median_s(fn, repeats)
    duration = 4.0 if args.quick else 10.0
    export_cfg = replace(config, scene_duration_s=duration)
    frames_per_scene = (duration * 20 + 1) + (duration * 12 + 1)
    per_workers = {}
    for workers in (1, 2):
        tmp = Path(tempfile.mkdtemp(prefix="nova-bench-"))
        t = time.perf_counter()
        export_nuscenes(tmp / "out", export_cfg, 0, 2, workers=workers)
        per_workers[workers] = 2 * frames_per_scene / (time.perf_counter() - t)
        shutil.rmtree(tmp)
    rows["nuScenes export, 1 worker (sensor frames/s)"] = per_workers[1]
    rows["nuScenes export, 2 workers (sensor frames/s)"] = per_workers[2]
    # build-shards' own town (camera at the 2 Hz key rate), with and without the LiDAR
    # sweep files between key frames, which a build that accumulates none never reads.
    per_sweeps = {}
    for sweep_files in (True, False):
        town_cfg = build_town_config((3, 3), duration, 1.5, "stop_sign", sweep_files=sweep_files)
        tmp = Path(tempfile.mkdtemp(prefix="nova-bench-"))
        t = time.perf_counter()
        export_nuscenes(tmp / "out", town_cfg, 0, 2, workers=1)
        per_sweeps[sweep_files] = (
            2 * (duration * 2 + 1) / (time.perf_counter() - t),
            sum(p.stat().st_size for p in (tmp / "out").rglob("*") if p.is_file()) / 2,
        )
        shutil.rmtree(tmp)
    rows["build-shards' town, 1 worker, with sweep files (key frames/s)"] = per_sweeps[True][0]
    rows["build-shards' town, 1 worker, key frames only (key frames/s)"] = per_sweeps[False][0]
    print(f"| stage ({os.cpu_count()} CPUs, {'quick' if args.quick else 'full'}) | per second |")
    print("| --- | ---: |")
    for name, value in rows.items():
        print(f"| {name} | {value:,.1f} |")
    print(f"\n2-worker / 1-worker export speed-up: {per_workers[2] / per_workers[1]:.2f}x")
    print(
        "build-shards' town without / with sweep files: "
        f"{per_sweeps[False][0] / per_sweeps[True][0]:.2f}x the key frames per second, "
        f"{per_sweeps[False][1] / 1e6:.0f} MB against {per_sweeps[True][1] / 1e6:.0f} MB per scene"
    )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    sys.exit(main())
