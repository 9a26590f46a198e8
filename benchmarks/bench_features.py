"""Feature stages against the nuscenes-devkit doing the same work on the same data.

Run: ``make bench-features`` (needs ``.venv-devkit``: ``make devkit``). Synthesises a
large town (real-scale element counts: ~1,000 lanes, connectors and walkways) in the
nuScenes layout, then times, on the same key frames: the map tile (ours: fast path and
vector path; devkit: get_map_mask, 6 layers, 50 m, 256 px), LiDAR projection + z-buffer
per sweep (devkit: map_pointcloud_to_image, which also loads the image and has no
z-buffer), depth completion at 1280x720, and the whole record per key frame (JPEG decode
included). Prints a Markdown table with ratios; all in one command.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

from nova_data.engine import limit_threads
from nova_data.features.depth import DepthConfig, complete_depth, lidar_in_camera, project_sparse
from nova_data.features.map_raster import SceneRaster, rasterize_vector
from nova_data.geometry import intrinsics_after_resize
from nova_data.records import RecordConfig, scene_records
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes
from nova_data.town.render.depth_eval import completion_quality

ROOT = Path(__file__).resolve().parents[1]


def _ms(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--devkit-python", default=str(ROOT / ".venv-devkit" / "bin" / "python"))
    parser.add_argument("--grid", type=int, default=9, help="junctions per side of the town")
    args = parser.parse_args()
    limit_threads()
    cv2.setNumThreads(1)
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-features-"))
    config = TownConfig(grid=(args.grid, args.grid), scene_duration_s=3.0, camera_hz=2.0)
    root = export_nuscenes(tmp / "nus", config, 0, 1)
    scene = NuScenesSource(root, "v1.0-mini").load("scene-0061")
    cfg = RecordConfig()
    frames = scene.frames
    xy = scene.ego_track.xyz_m[:, :2]
    pad = cfg.map.radius_m * 1.5 + 2
    t = time.perf_counter()
    raster = SceneRaster(scene.vector_map, (*(xy.min(0) - pad), *(xy.max(0) + pad)), cfg.map)
    scene_raster_ms = (time.perf_counter() - t) * 1e3
    poses = [f.ego_pose.world_from_ego for f in frames]
    tile = statistics.median(
        _ms(lambda p=p: raster.tile(p.translation[0], p.translation[1], p.yaw_rad), 20)
        for p in poses
    )
    vector = statistics.median(
        _ms(
            lambda p=p: rasterize_vector(
                scene.vector_map, p.translation[0], p.translation[1], p.yaw_rad, cfg.map
            ),
            3,
        )
        for p in poses
    )
    f = frames[len(frames) // 2]
    K = intrinsics_after_resize(
        f.camera.intrinsics, (f.camera.width_px, f.camera.height_px), (1280, 720)
    )

    def project():
        pc = lidar_in_camera(
            f.lidar.points,
            f.lidar.ego_from_lidar,
            f.lidar.ego_pose.world_from_ego,
            f.camera.ego_pose.world_from_ego,
            f.camera.ego_from_camera,
        )
        return project_sparse(pc, K, 1280, 720)[0]

    sparse = project()
    proj = _ms(project, 20)
    completion = _ms(lambda: complete_depth(sparse, DepthConfig()), 10)
    scene_records(scene, cfg, split="train")  # warm-up: first-call imports and caches
    per_frame = _ms(lambda: scene_records(scene, cfg, split="train"), 3) / len(frames)
    devkit = {}
    if Path(args.devkit_python).exists():
        out = subprocess.run(
            [
                args.devkit_python,
                str(ROOT / "tests" / "devkit" / "devkit_timing.py"),
                str(root),
                "v1.0-mini",
                config.location,
                str(len(frames)),
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        devkit = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"| stage ({os.cpu_count()} CPUs, 1 thread) | nova-data ms | devkit ms | ratio |")
    print("| --- | ---: | ---: | ---: |")
    mask = devkit.get("get_map_mask_ms")
    print(
        f"| map tile, fast path (warpAffine) | {tile:.2f} | {mask or float('nan'):.1f} | "
        f"{(mask / tile) if mask else float('nan'):.0f}x |"
    )
    print(
        f"| map tile, vector path (oracle) | {vector:.2f} | {mask or float('nan'):.1f} | "
        f"{(mask / vector) if mask else float('nan'):.1f}x |"
    )
    dp = devkit.get("map_pointcloud_to_image_ms")
    print(
        f"| LiDAR projection + z-buffer per sweep | {proj:.2f} | {dp or float('nan'):.1f} | "
        f"{(dp / proj) if dp else float('nan'):.1f}x |"
    )
    print(f"| depth completion 1280x720 | {completion:.1f} | - | - |")
    print(f"| whole record per key frame (JPEG decode included) | {per_frame:.1f} | - | - |")
    print("\n| depth completion quality (town, 1280x720) | value |\n| --- | ---: |")
    for name, value in completion_quality().items():
        print(f"| {name} | {value:.3f} |")
    print(
        f"\nscene raster build (once per scene): {scene_raster_ms:.0f} ms; map elements (lanes + "
        f"connectors + walkways): {devkit.get('lanes_connectors_walkways', '?')}; "
        f"key frames: {len(frames)}"
    )


if __name__ == "__main__":
    sys.exit(main())
