"""A held-out closed-loop test driven in chunks: one row at a time, then the paired test.

``nova-data score`` drives every row it reports in one go (the plain model row always
among them). A test fixed in advance needs one model row against the lane follower over
a range of episodes that may take longer than one sitting, so this drives a row over a
chunk of episodes into its own file, and ``compare`` joins the chunks and applies the
report's rule (scoring.report.paired_delta: the paired interval excludes 0 and the exact
sign test gives p < 0.05).

    python tools/heldout_test.py drive --run models/reader320 --light-hold \\
        --first 150 --episodes 25 --out heldout/hold --workers 2
    python tools/heldout_test.py drive --lane-follower --first 150 --episodes 100 \\
        --out heldout/lf --workers 2
    python tools/heldout_test.py compare heldout/hold heldout/lf --first 150 --episodes 100

Each chunk is ``OUT/episodes-FIRST-LAST.json`` (a summarize() row, per-episode details
included: success, SPL, reason, events; the driven paths only with ``--keep-paths``, they
are ~50 kB an episode); a chunk already written is refused rather than driven twice. ``compare``
fails unless both sides hold exactly the episodes asked for.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nova_data.drive.env.baselines import LaneFollower
from nova_data.drive.scoring.closed_loop import run_episodes, score_run, summarize
from nova_data.drive.scoring.report import paired_delta


def _drive(args: argparse.Namespace) -> None:
    last = args.first + args.episodes - 1
    path = args.out / f"episodes-{args.first}-{last}.json"
    if path.exists():
        sys.exit(f"{path}: already driven; remove it to drive these episodes again")
    if args.lane_follower:
        results = run_episodes(
            LaneFollower(), args.episodes, first_episode=args.first, workers=args.workers
        )
        row = summarize(results)
    else:
        row = score_run(
            args.run,
            args.episodes,
            light_hold=args.light_hold,
            first_episode=args.first,
            workers=args.workers,
        )
    if not args.keep_paths:  # the paths are most of the bytes; the test needs none of them
        for episode in row["episodes_detail"]:
            episode.pop("trajectory", None)
            episode.pop("route_xy", None)
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(row, indent=1))
    tmp.replace(path)
    print(f"{path}: {row['method']}, SR {row['SR']:.0%} over episodes {args.first}-{last}")


def _episodes(folder: Path, wanted: range) -> dict[int, dict]:
    by_episode: dict[int, dict] = {}
    for chunk in sorted(folder.glob("episodes-*.json")):
        for episode in json.loads(chunk.read_text())["episodes_detail"]:
            if episode["episode"] in by_episode:
                sys.exit(f"{chunk}: episode {episode['episode']} is in another chunk too")
            by_episode[episode["episode"]] = episode
    missing = [i for i in wanted if i not in by_episode]
    if missing:
        sys.exit(f"{folder}: episodes {missing[:10]}{' ...' * (len(missing) > 10)} not driven")
    return {i: by_episode[i] for i in wanted}


def _compare(args: argparse.Namespace) -> None:
    wanted = range(args.first, args.first + args.episodes)
    model, base = _episodes(args.model, wanted), _episodes(args.baseline, wanted)
    a = [float(model[i]["success"]) for i in wanted]
    b = [float(base[i]["success"]) for i in wanted]
    result = paired_delta(a, b)
    won = [i for i in wanted if model[i]["success"] and not base[i]["success"]]
    lost = [i for i in wanted if base[i]["success"] and not model[i]["success"]]
    lo, hi = result["ci"]
    span = f"episodes {wanted.start}-{wanted.stop - 1}"
    print(f"{span}: {args.model} {int(sum(a))}/{len(a)}, {args.baseline} {int(sum(b))}/{len(b)}")
    print(f"won {len(won)} {won}")
    print(f"lost {len(lost)} {lost}")
    print(
        f"delta SR {result['delta'] * 100:+.0f} pt (95 % CI {lo * 100:+.0f} to {hi * 100:+.0f}),"
        f" sign test p = {result['p_value']:.3f}: "
        + ("passed" if result["significant"] else "not passed")
        + " by the report's rule"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    drive = sub.add_parser("drive", help="drive one row over a chunk of episodes")
    which = drive.add_mutually_exclusive_group(required=True)
    which.add_argument("--run", type=Path, help="a training (or packed) run folder")
    which.add_argument("--lane-follower", action="store_true", help="the goal-ignoring row")
    drive.add_argument("--light-hold", action="store_true", help="the run's red-light hold row")
    drive.add_argument("--first", type=int, required=True)
    drive.add_argument("--episodes", type=int, required=True)
    drive.add_argument("--out", type=Path, required=True)
    drive.add_argument("--workers", type=int, default=1)
    drive.add_argument(
        "--keep-paths", action="store_true", help="keep each episode's trajectory and route"
    )
    compare = sub.add_parser("compare", help="join the chunks and apply the paired test")
    compare.add_argument("model", type=Path)
    compare.add_argument("baseline", type=Path)
    compare.add_argument("--first", type=int, required=True)
    compare.add_argument("--episodes", type=int, required=True)
    args = parser.parse_args()
    if args.command == "drive" and args.light_hold and args.lane_follower:
        parser.error("--light-hold is a model row's option")
    (_drive if args.command == "drive" else _compare)(args)


if __name__ == "__main__":
    main()
