"""build-shards on nuScenes tables of trainval size, against the devkit's load, one run.

Run: ``make bench-tables`` (``python benchmarks/bench_nuscenes_tables.py [--fraction 1.0]``;
needs ``.venv-devkit``: ``make devkit``). Synthesises two town scenes in the nuScenes
layout, grows the tables to ``--fraction`` of v1.0-trainval's rows
(:mod:`nova_data.town.export.inflate_tables`: 850 scenes and 2.6 M sample_data rows at 1.0), then
in this one command times

* the devkit: ``NuScenes(...)`` plus looking up the two scenes' key frames;
* build-shards of the two seed scenes, each in a fresh process and a fresh ``--out``:
  a first build (empty index cache) and a second one reusing the cache, with
  ``--workers 1`` and ``--workers 2``; ``--second-repeats N`` runs each second build N
  times and reports the median (and prints every total).

Per build it reports the seconds until the index is ready (scene tasks start), until the
first scene's records are written, and in all, and the peak RSS of the driver and of
every worker; ratios are against the devkit's time. Every build's shards are compared
with a build of the seed dataroot itself (small tables): they must be byte-identical.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from nova_data.town.config import TownConfig
from nova_data.town.export.inflate_tables import InflateResult, inflate_tables
from nova_data.town.export.nuscenes_export import export_nuscenes, town_scene_names

ROOT = Path(__file__).resolve().parents[1]
VERSION = "v1.0-mini"

# One build in a fresh interpreter: prints the times (since the parent started it) and
# peak RSS of the driver and of the scene workers.
_CHILD = r"""
import json, sys, time
t_start = float(sys.argv[1])
from nova_data.build import BuildConfig, build_shards
from nova_data.engine import peak_rss_mb
marks = {}
def progress(done, records, total):
    marks.setdefault("ready" if done == 0 else "first_scene", time.time() - t_start)
cfg = BuildConfig(out=sys.argv[2], source="nuscenes", root=sys.argv[3], workers=int(sys.argv[4]),
                  index_cache=sys.argv[5], scenes=tuple(sys.argv[6].split(",")))
result = build_shards(cfg, progress)
print(json.dumps({**marks, "total": time.time() - t_start, "records": result.records,
                  "errors": result.errors, "driver_rss_mb": peak_rss_mb(),
                  "worker_rss_mb": result.peak_worker_rss_mb}))
"""


def _digest(out: Path) -> str:
    manifest = json.loads((out / "manifest.json").read_text())
    digest = hashlib.sha256()
    for shard in manifest["shards"]:
        digest.update((out / shard["path"]).read_bytes())
    return digest.hexdigest()


def _build(root: Path, out: Path, workers: int, cache: Path, names: list[str]) -> dict:
    t = time.time()
    args = [repr(t), str(out), str(root), str(workers), str(cache), ",".join(names)]
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, *args],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode:
        sys.exit(f"build failed:\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fraction", type=float, default=1.0, help="of trainval's rows")
    parser.add_argument("--tmp", type=Path, default=None, help="work folder (default: a new one)")
    parser.add_argument(
        "--second-repeats",
        type=int,
        default=1,
        help="second builds per worker count (each a fresh process and --out); the row "
        "gives their median, and the range is printed beside it",
    )
    parser.add_argument(
        "--devkit-python",
        default=os.environ.get("NOVA_DEVKIT_PYTHON", str(ROOT / ".venv-devkit/bin/python")),
    )
    args = parser.parse_args()
    tmp = args.tmp or Path(tempfile.mkdtemp(prefix="nova-bench-tables-"))
    town = replace(TownConfig(), camera_hz=2.0)
    seed = tmp / "seed"
    if not (seed / VERSION).is_dir():
        export_nuscenes(seed, town, 0, 2, version=VERSION, workers=2)
    names = town_scene_names(2, VERSION)
    t = time.perf_counter()
    big_root = tmp / f"big-{args.fraction:g}"
    done = big_root / "inflated.json"  # a rerun with --tmp reuses finished tables
    if done.is_file():
        big = InflateResult(big_root, **json.loads(done.read_text()))
    else:
        shutil.rmtree(big_root, ignore_errors=True)
        big = inflate_tables(seed, big_root, args.fraction, VERSION)
        done.write_text(json.dumps({"rows": big.rows, "json_bytes": big.json_bytes}))
    print(
        f"tables: {big.rows['scene']} scenes, {big.rows['sample']} samples, "
        f"{big.rows['sample_data']} sample_data, {big.rows['ego_pose']} ego_pose, "
        f"{big.rows['sample_annotation']} sample_annotation, {big.rows['instance']} instance; "
        f"{big.json_bytes / 1e9:.2f} GB of JSON (written in {time.perf_counter() - t:.0f} s)",
        flush=True,
    )
    devkit = subprocess.run(
        [
            args.devkit_python,
            str(ROOT / "tests/devkit/devkit_load.py"),
            str(big.root),
            VERSION,
            *names,
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    dk = json.loads(devkit.stdout.strip().splitlines()[-1])
    print(f"devkit: {dk['seconds']:.1f} s, {dk['peak_rss_mb']:.0f} MB", flush=True)
    reference = tmp / "out-seed"
    _build(seed, reference, 1, tmp / "cache-seed", names)
    want = _digest(reference)
    rows = []
    for workers in (1, 2):
        cache = tmp / f"cache-w{workers}"
        shutil.rmtree(cache, ignore_errors=True)  # a rerun with --tmp: a cold first build
        for run in ("first build", "second build"):
            out = tmp / f"out-w{workers}-{run.split()[0]}"
            repeats = args.second_repeats if run == "second build" else 1
            tries = []
            for _ in range(repeats):
                shutil.rmtree(out, ignore_errors=True)  # never a resumed build
                tries.append(_build(big.root, out, workers, cache, names))
            tries.sort(key=lambda r: r["total"])
            res = tries[len(tries) // 2]
            if repeats > 1:
                totals = [round(r["total"], 2) for r in tries]
                print(f"{run}, {workers} worker(s), {repeats} runs: totals {totals} s", flush=True)
            (index,) = (cache / "nuscenes-index").glob("*/index.json")
            child = json.loads(index.read_text())["summary"].get("indexing_child", {})
            first = run == "first build"
            res["indexer_rss_mb"] = child.get("peak_rss_mb", 0.0) if first else 0.0
            if res["errors"] or res["records"] == 0:
                sys.exit(f"{run} with {workers} worker(s) failed: {res['errors']}")
            same = _digest(out) == want
            rows.append((run, workers, res, same))
            print(run, workers, json.dumps(res), flush=True)
    print(
        f"\n{args.fraction:g} x trainval rows ({big.json_bytes / 1e9:.2f} GB of JSON), "
        f"2 scenes, {os.cpu_count()} CPUs; devkit {dk['seconds']:.1f} s, "
        f"{dk['peak_rss_mb']:.0f} MB\n"
    )
    print(
        "| build | workers | index ready (s) | first scene (s) | total (s) | total / devkit "
        "| driver peak RSS (MB) | indexing child (MB) | worker peak RSS (MB) | same shards |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for run, workers, res, same in rows:
        worker = f"{res['worker_rss_mb']:.0f}" if workers > 1 else "(the driver)"
        child = f"{res['indexer_rss_mb']:.0f}" if res["indexer_rss_mb"] else "-"
        print(
            f"| {run} | {workers} | {res['ready']:.1f} | {res['first_scene']:.1f} | "
            f"{res['total']:.1f} | {res['total'] / dk['seconds']:.3f} | "
            f"{res['driver_rss_mb']:.0f} | {child} | {worker} | {'yes' if same else 'NO'} |"
        )
    if not all(same for *_, same in rows):
        sys.exit("shards differ from the seed dataroot's")


if __name__ == "__main__":
    sys.exit(main())
