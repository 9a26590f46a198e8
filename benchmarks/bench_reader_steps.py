"""Training a camera light reader alone: its reader-only steps against the whole model's.

Run: ``python benchmarks/bench_reader_steps.py --data SHARDS --init RUN/checkpoint.pt
[--steps 40] [--repeats 2]`` (SHARDS: town shards, for the light labels; RUN: a run of
the recipe's options, without a light head). Trains ``--light-loss 1 --light-from camera
--train-added-only`` runs of ``--steps`` steps alternately with train.READER_ONLY_STEPS on
and off, in this process, and prints each run's training samples/s (the final
validation, the same whole-model pass in both, is left out) and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.drive.model import train

# The recipe's options (docs/model.md, "A light reader on top").
RECIPE = ["--preset", "tiny", "--batch-size", "16", "--lr", "2e-3", "--speed-loss", "sqrt"]
RECIPE += ["--ego-history", "--ego-min-stop-steps", "3", "--speed-target", "next"]
RECIPE += ["--balance-start", "1", "--light-loss", "1", "--light-from", "camera"]
RECIPE += ["--train-added-only"]


def _samples_per_s(data: Path, init: Path, steps: int, out: Path) -> float:
    args = ["train", "--data", str(data), "--out", str(out), "--steps", str(steps)]
    args += ["--val-every", str(steps + 1), "--init", str(init), *RECIPE]
    result = CliRunner().invoke(cli, args)
    if result.exit_code != 0:
        raise SystemExit(result.output)
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    return [r for r in rows if "samples_per_s" in r][-1]["samples_per_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--init", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    speeds: dict[bool, list[float]] = {True: [], False: []}
    with tempfile.TemporaryDirectory(prefix="nova-reader-") as tmp:
        for i in range(args.repeats):
            for reader_only in (True, False):
                train.READER_ONLY_STEPS = reader_only
                out = Path(tmp) / f"run-{i}-{reader_only}"
                speeds[reader_only].append(_samples_per_s(args.data, args.init, args.steps, out))
    train.READER_ONLY_STEPS = True
    print("| steps | training samples/s (each run) | median |")
    print("| --- | --- | ---: |")
    for reader_only, label in ((True, "the reader alone"), (False, "the whole model")):
        runs = ", ".join(f"{v:.1f}" for v in speeds[reader_only])
        print(f"| {label} | {runs} | {statistics.median(speeds[reader_only]):.1f} |")
    ratio = statistics.median(speeds[True]) / statistics.median(speeds[False])
    print(f"\nreader-only / whole-model steps: {ratio:.2f}x")


if __name__ == "__main__":
    main()
