"""The py123d source against the direct nuScenes source: per key frame and peak RSS.

Run: ``make bench-py123d`` (``python benchmarks/bench_py123d.py --py123d-python
.venv-py123d/bin/python [--repeats N]``). Synthesises the town's six-camera nuScenes
export twice (one scene of 4 s and one of 24 s: 9 and 49 key frames, CAM_FRONT 1600x900),
converts each with py123d's own converter (tests/py123d/convert.py, in py123d's venv),
then builds records from each with ``build-shards --workers 1`` in a fresh process, from
the dataroot (``--source nuscenes``) and from py123d's logs (``--source py123d``), with
the default record settings. "Per key frame" is the slope between the two lengths; peak
RSS is the worker's (VmHWM, from the scene's done marker) on the long scene. The py123d
conversion itself is timed too (it is a step the direct path does not have).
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
from dataclasses import replace
from pathlib import Path

from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import export_nuscenes

ROOT = Path(__file__).resolve().parents[1]
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _run(cmd: list[str]) -> float:
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **ONE_THREAD})
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t


def _build(args: list[str], out: Path) -> tuple[float, int, float]:
    """(wall s, records, peak worker RSS MB) of one build-shards run."""
    cli = [sys.executable, "-m", "nova_data_cli.main", "build-shards", "--workers", "1"]
    wall = _run([*cli, *args, "--out", str(out)])
    manifest = json.loads((out / "manifest.json").read_text())
    records = sum(e["records"] for e in manifest["episodes"])
    peak = max(json.loads(p.read_text())["peak_rss_mb"] for p in (out / ".state").glob("*.json"))
    return wall, records, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--py123d-python", required=True)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-py123d-"))
    # The cameras at the key-frame rate: records and py123d read key frames only.
    config = replace(TownConfig(), cameras="all", camera_hz=2.0)
    rows: dict[str, dict[float, tuple[float, int, float]]] = {"nuscenes": {}, "py123d": {}}
    convert_s = {}
    for seconds in (4.0, 24.0):
        nus = export_nuscenes(
            tmp / f"nus-{seconds:g}", replace(config, scene_duration_s=seconds), 0, 1
        )
        py = tmp / f"py123d-{seconds:g}"
        convert_s[seconds] = _run(
            [args.py123d_python, str(ROOT / "tests" / "py123d" / "convert.py"), str(nus), str(py)]
        )
        layouts = {
            "nuscenes": ["--source", "nuscenes", "--root", str(nus)],
            "py123d": ["--source", "py123d", "--root", str(py), "--sensor-root", str(nus)],
        }
        for name, cli in layouts.items():
            runs = [_build(cli, tmp / f"out-{name}-{seconds:g}-{k}") for k in range(args.repeats)]
            rows[name][seconds] = (
                statistics.median(r[0] for r in runs),
                runs[0][1],
                max(r[2] for r in runs),
            )
    head = f"| build-shards --workers 1 ({os.cpu_count()} CPUs) | per key frame | peak RSS"
    print(f"{head} | key frames |")
    print("| --- | ---: | ---: | ---: |")
    slope = {}
    for name, by_len in rows.items():
        (s0, n0, _), (s1, n1, peak) = by_len[4.0], by_len[24.0]
        slope[name] = (s1 - s0) / (n1 - n0) * 1e3
        print(f"| {name} | {slope[name]:.1f} ms | {peak:.0f} MB | {n0} -> {n1} |")
    print(f"| py123d / nuScenes | {slope['py123d'] / slope['nuscenes']:.2f}x | | |")
    short, long = convert_s[4.0], convert_s[24.0]
    print(f"| py123d conversion, 4 s / 24 s scene | {short:.1f} / {long:.1f} s | | |")


if __name__ == "__main__":
    sys.exit(main())
