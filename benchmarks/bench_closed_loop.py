"""Cost of one closed-loop control step of `nova-data score`, stage by stage.

Run: ``make bench-closed-loop [RUN=folder]`` (``python benchmarks/bench_closed_loop.py
[--run RUN] [--steps N]``). The expert drives the rendered town `score` drives in
(``MODEL_TOWN``: 400x225 camera, 32-beam LiDAR) over the first episodes, and each stage
of a step is timed: the world's 20 Hz substeps, the rule check (contacts, drivable area,
stop lines), the camera render, the LiDAR sweep and, with ``--run`` (a training run
folder), the model's records and forward pass on every observation (`ModelDriver.act`,
as `score` calls it). Prints ms per control step (0.1 s of driving) per stage, medians
over ``--repeats`` passes over the same steps.

To compare two versions of the code, run this script against each in one command, e.g.
``PYTHONPATH=/tmp/before python benchmarks/bench_closed_loop.py`` beside a run without
``PYTHONPATH`` (docs/benchmarks.md gives the figures and the exact command).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import defaultdict
from pathlib import Path

from nova_data.drive.env.closed_loop import ClosedLoopTown
from nova_data.drive.scoring.closed_loop import EPISODE_SEED_BASE, MODEL_TOWN
from nova_data.engine import limit_threads


class _Timed:
    """Wraps ``obj.name`` so each call adds its wall time to ``totals[label]``."""

    def __init__(self, totals: dict, label: str, obj, name: str) -> None:
        self.inner, self.totals, self.label = getattr(obj, name), totals, label
        setattr(obj, name, self)

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return self.inner(*args, **kwargs)
        finally:
            self.totals[self.label] += time.perf_counter() - t


def _one_pass(env: ClosedLoopTown, driver, episodes: int, steps: int) -> tuple[dict, int]:
    totals: dict[str, float] = defaultdict(float)
    _Timed(totals, "camera render", env.rig, "camera")
    _Timed(totals, "LiDAR sweep", env.rig, "lidar")
    _Timed(totals, "rule check", env, "_check")
    done = 0
    try:
        for episode in range(episodes):
            obs = env.reset(EPISODE_SEED_BASE + episode)
            _Timed(totals, "world substeps", env.world, "step")  # a new World per episode
            if driver is not None:
                driver.reset(env)
            for _ in range(steps):
                if env.status.done:
                    break
                t = time.perf_counter()
                action = env.expert_action()
                totals["expert plan"] += time.perf_counter() - t
                if driver is not None:
                    t = time.perf_counter()
                    driver.act(env, obs)  # timed only: the expert keeps driving
                    totals["model: records + forward"] += time.perf_counter() - t
                t = time.perf_counter()
                obs, _ = env.step(*action)
                totals["step total (world, check, sensors)"] += time.perf_counter() - t
                done += 1
    finally:
        for obj, name in ((env.rig, "camera"), (env.rig, "lidar"), (env, "_check")):
            obj.__dict__.pop(name, None)
    return totals, done


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="training run folder: also time the model")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=150, help="control steps per episode")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    limit_threads()
    env = ClosedLoopTown(MODEL_TOWN, 0, render=True)
    driver = None
    if args.run is not None:
        from nova_data.drive.scoring.controllers import ModelDriver

        driver = ModelDriver.from_run(args.run)
    passes = []
    for _ in range(args.repeats):
        totals, done = _one_pass(env, driver, args.episodes, args.steps)
        passes.append({k: v / done * 1e3 for k, v in totals.items()})
    rows = {k: statistics.median(p[k] for p in passes) for k in passes[0]}
    print(f"| stage ({done} control steps, median of {args.repeats}) | ms per step |")
    print("| --- | ---: |")
    for label, ms in rows.items():
        print(f"| {label} | {ms:.1f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
