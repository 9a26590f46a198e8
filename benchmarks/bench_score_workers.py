"""Speed-up of `nova-data score --workers N` over one process, on the same episodes.

Run: ``make bench-score-workers [RUN=folder]`` (``python benchmarks/bench_score_workers.py
[--run RUN] [--episodes N] [--workers N] [--cap-s S]``). Drives the same closed-loop
episodes (the rendered town `score` drives in, ``MODEL_TOWN``) once in this process and
once in ``--workers`` spawned processes, the controller being the model of ``--run`` (as
`score` drives it) or, without it, the expert. Prints the wall time of each, the ratio,
and whether both gave the same episodes (they must: an episode depends only on its
number). Episodes are capped at ``--cap-s`` seconds of driving so a run stays short; the
workers' start-up (spawn, imports, the town, a model load) is part of their time, as it
is for a user.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from nova_data.drive.scoring.closed_loop import MODEL_TOWN, run_episodes
from nova_data.engine import limit_threads


def _controller(run: Path | None):
    from nova_data.drive.env.baselines import Expert
    from nova_data.drive.scoring.controllers import ModelDriver

    return Expert() if run is None else ModelDriver.from_run(run)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="training run folder (default: the expert)")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cap-s", type=float, default=20.0, help="seconds of driving at most")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    if args.workers < 2:
        parser.error("--workers: compare 1 process against 2 or more")
    limit_threads()
    walls, results = {}, {}
    for workers in (1, args.workers):
        t = time.perf_counter()
        results[workers] = run_episodes(
            _controller(args.run),
            args.episodes,
            render=True,
            config=MODEL_TOWN,
            max_episode_s=args.cap_s,
            workers=workers,
        )
        walls[workers] = time.perf_counter() - t
    same = results[1] == results[args.workers]
    driven_s = sum(r.time_s for r in results[1])
    print(f"{args.episodes} episodes, {driven_s:.0f} s of driving, {results[1][0].method}")
    print("| workers | wall (s) | vs 1 worker |")
    print("| ---: | ---: | ---: |")
    for workers, wall in walls.items():
        print(f"| {workers} | {wall:.1f} | {walls[1] / wall:.2f}x |")
    print(f"same episodes: {'yes' if same else 'NO'}")
    if args.json:
        figures = {"walls_s": walls, "same": same, "driven_s": driven_s}
        args.json.write_text(json.dumps(figures, indent=1))
    if not same:
        raise SystemExit("the episodes differ between 1 and N workers")


if __name__ == "__main__":
    main()
