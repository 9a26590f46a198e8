"""Depth image encodings: encode time, decode time and bytes of the same lossless image.

Run: ``python benchmarks/bench_depth_png.py`` (imagecodecs rows when ``pip install
imagecodecs`` is there). Builds the completed depth (1280x720, KITTI uint16) of the key
frames of one 3 s town scene, then times each encoder on every frame (median of 5, one
thread) and checks each decode equal to the input. The study that chose the default:
docs/experiments/depth-png-encoding.md.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from nova_data.features.depth import PNG_FILTERS, complete_depth, lidar_in_camera, project_sparse
from nova_data.geometry import intrinsics_after_resize
from nova_data.records import RecordConfig
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes


def _depth_frames() -> list[np.ndarray]:
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-depth-png-"))
    root = export_nuscenes(tmp / "nus", TownConfig(scene_duration_s=3.0, camera_hz=2.0), 0, 1)
    scene = NuScenesSource(root, "v1.0-mini", index_cache=tmp / "cache").load("scene-0061")
    cfg = RecordConfig().depth
    out = []
    for f in scene.frames:
        cam = f.camera
        K = intrinsics_after_resize(
            cam.intrinsics, (cam.width_px, cam.height_px), (cfg.width, cfg.height)
        )
        pts = lidar_in_camera(
            f.lidar.load_points(),
            f.lidar.ego_from_lidar,
            f.lidar.ego_pose.world_from_ego,
            cam.ego_pose.world_from_ego,
            cam.ego_from_camera,
        )
        dense, _ = complete_depth(project_sparse(pts, K, cfg.width, cfg.height)[0], cfg)
        out.append(np.clip(np.rint(dense.astype(np.float64) * 256), 0, 65535).astype(np.uint16))
    return out


def _median_ms(fn, frames, repeats: int = 5) -> float:
    times = []
    for frame in frames:
        for _ in range(repeats):
            t = time.perf_counter()
            fn(frame)
            times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main() -> None:
    cv2.setNumThreads(1)
    frames = _depth_frames()
    P, S, F = cv2.IMWRITE_PNG_COMPRESSION, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_FILTER

    def cv2_png(params):
        return lambda a: cv2.imencode(".png", a, params)[1].tobytes()

    def cv2_decode(data):
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)

    encoders = {
        f"cv2, png_filter={name!r}": (cv2_png(p), cv2_decode) for name, p in PNG_FILTERS.items()
    }
    encoders["cv2, level 1, adaptive, default strategy"] = (cv2_png([P, 1]), cv2_decode)
    encoders["cv2, level 0 (stored)"] = (cv2_png([P, 0]), cv2_decode)
    for name in ("NONE", "SUB", "PAETH"):
        flag = getattr(cv2, f"IMWRITE_PNG_FILTER_{name}")
        encoders[f"cv2, level 1, filter {name}"] = (cv2_png([P, 1, F, flag]), cv2_decode)
    encoders["cv2, level 1, RLE, filter PAETH"] = (
        cv2_png([P, 1, S, cv2.IMWRITE_PNG_STRATEGY_RLE, F, cv2.IMWRITE_PNG_FILTER_PAETH]),
        cv2_decode,
    )
    try:
        import imagecodecs
    except ImportError:
        imagecodecs = None
    if imagecodecs is not None:
        up = imagecodecs.PNG.FILTER.UP
        encoders["imagecodecs libpng, level 1, filter UP"] = (
            lambda a: imagecodecs.png_encode(a, level=1, filter=up),
            cv2_decode,
        )
        encoders["JPEG XL lossless, effort 1 (imagecodecs)"] = (
            lambda a: imagecodecs.jpegxl_encode(a, lossless=True, effort=1),
            imagecodecs.jpegxl_decode,
        )
    print(f"{len(frames)} depth images {frames[0].shape[1]}x{frames[0].shape[0]}, one thread")
    print("\n| encoder | encode ms | bytes | decode ms |\n| --- | ---: | ---: | ---: |")
    for name, (encode, decode) in encoders.items():
        blobs = [encode(f) for f in frames]
        if not all(np.array_equal(decode(b), f) for b, f in zip(blobs, frames)):
            raise SystemExit(f"{name}: decodes to other values")
        enc = _median_ms(encode, frames)
        dec = _median_ms(decode, blobs)
        print(f"| {name} | {enc:.2f} | {int(np.mean([len(b) for b in blobs])):,} | {dec:.2f} |")


if __name__ == "__main__":
    sys.exit(main())
