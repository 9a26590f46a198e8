"""Time the nuScenes devkit loading a dataroot and looking up scenes (run in .venv-devkit).

Usage: devkit_load.py DATAROOT VERSION SCENE [SCENE ...]; prints one JSON line:
seconds from before the import to the last scene's key-frame sample_data found, and the
process's peak RSS (VmHWM, MB).
"""

import json
import sys
import time

t0 = time.perf_counter()
from nuscenes.nuscenes import NuScenes  # noqa: E402


def peak_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return 0.0


def main() -> None:
    dataroot, version, *names = sys.argv[1:]
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    loaded = time.perf_counter() - t0
    by_name = {s["name"]: s for s in nusc.scene}
    frames = 0
    for name in names:
        token = by_name[name]["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
            nusc.get("sample_data", sample["data"]["CAM_FRONT"])
            frames += 1
            token = sample["next"]
    out = {"load_s": loaded, "seconds": time.perf_counter() - t0, "frames": frames}
    print(json.dumps({**out, "peak_rss_mb": peak_mb()}))


main()
