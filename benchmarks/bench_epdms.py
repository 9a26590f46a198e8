"""EPDMS scoring speed on one core (``make bench-epdms``,
``python benchmarks/bench_epdms.py [--three-way traffic_light --scenes 2 --repeats 3]``).

Builds a town drive with the vector-map columns (routes through traffic lights, so TLC is
scored), reads its records into NAVSIM scenes once, then times, on one thread:

* **EPDMS**: :func:`score_scenes` of the logged future and constant velocity (each plan
  tracked for 4 s at 10 Hz and scored on every sub-score, the human's plan simulated and
  scored too for the filter and EP's normaliser): plans per second, counting the method
  plans only (the human's are overhead every method shares);
* **scenes**: building the scenes from the records (agents interpolated, lanes, route,
  rasters), once per dataset whatever the number of methods;
* **baseline in the same command**: the open-loop L2 / collision table
  (:func:`score_plans`) of the same plans, the score the field moved away from.

Each timing is the best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from nova_data.build import BuildConfig, build_shards
from nova_data.drive.scoring.navsim.scene import NAVSIM_COLUMNS, episode_scenes
from nova_data.drive.scoring.navsim.score import score_scenes
from nova_data.drive.scoring.navsim.shards import WHEELBASE_M
from nova_data.drive.scoring.planning import (
    logged_collisions,
    planning_records,
    reference_plans,
    score_plans,
)
from nova_data.engine import limit_threads
from nova_data.features.depth import DepthConfig
from nova_data.features.map_vectors import MapVectorConfig
from nova_data.reading.dataset import ShardDataset
from nova_data.records import RecordConfig


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--three-way", default="traffic_light", choices=["traffic_light", "stop_sign"]
    )
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    limit_threads()
    out = Path(tempfile.mkdtemp(prefix="nova-bench-epdms-")) / "town"
    record = RecordConfig(
        image_size=(64, 64),
        depth=DepthConfig(width=320, height=180),
        map_vectors=MapVectorConfig(enabled=True),
    )
    options = {"scenes": args.scenes, "seed": args.seed, "three_way": args.three_way}
    build_shards(BuildConfig(out=out, source_options=options, record=record, workers=1))
    names = ShardDataset(out, transform=None, columns=["record_id"]).shards.contract.names
    ds = ShardDataset(out, transform=None, columns=[c for c in NAVSIM_COLUMNS if c in names])
    layers, step_s = list(ds.shards.manifest.map_layers), ds.shards.manifest.future_step_s
    episodes = defaultdict(list)
    for i in range(len(ds)):
        r = ds[i]
        episodes[r["episode_id"]].append(r)
    episodes = list(episodes.values())

    built = []
    scenes_s = _best(
        lambda: built.__setitem__(
            slice(None),
            [episode_scenes(rows, layers, step_s, WHEELBASE_M)[0] for rows in episodes],
        ),
        args.repeats,
    )
    plans = [reference_plans(planning_records(rows), step_s) for rows in episodes]
    n_scenes = sum(len(s) for s in built)
    n_plans = n_scenes * len(plans[0])
    epdms_s = _best(
        lambda: [score_scenes(s, p, step_s) for s, p in zip(built, plans)], args.repeats
    )
    records = planning_records([r for rows in episodes for r in rows])
    every = reference_plans(records, step_s)

    def baseline():
        logged = logged_collisions(records, step_s)
        for p in every.values():
            score_plans(records, p, step_s, logged=logged)

    base_s = _best(baseline, args.repeats)
    n_base = len(records) * len(every)
    print(
        f"town seed {args.seed}, {args.scenes} scenes, 3-way {args.three_way}: "
        f"{len(records)} records, {n_scenes} scenes with a 4 s future"
    )
    print(
        f"EPDMS: {n_plans} plans in {epdms_s:.2f} s = {n_plans / epdms_s:.0f} plans/s "
        f"({epdms_s / n_plans * 1e3:.2f} ms a plan, the human's simulation included)"
    )
    print(
        f"scenes: {n_scenes} in {scenes_s:.2f} s = {n_scenes / scenes_s:.0f} scenes/s "
        f"(once per dataset)"
    )
    ratio = (epdms_s / n_plans) / (base_s / n_base)
    print(
        f"baseline L2 / collision table: {n_base} plans in {base_s:.3f} s = "
        f"{n_base / base_s:.0f} plans/s; EPDMS costs {ratio:.1f}x a plan's open-loop row"
    )


if __name__ == "__main__":
    main()
