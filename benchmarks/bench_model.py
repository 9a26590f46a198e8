"""Per-frame inference latency of each NovaDrive preset on this machine (batch 1).

Run: ``make bench-model`` (``python benchmarks/bench_model.py [--paper]``). ``--paper``
also builds the ~1B-parameter paper preset in memory (about 4 GB) and times one forward.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from nova_data.drive.model.config import PRESETS
from nova_data.drive.model.novadrive import NovaDrive


def _batch(image: int) -> dict:
    return {
        "image": torch.zeros(1, 3, image, image, dtype=torch.uint8),
        "depth_tokens": torch.zeros(1, 16, 16),
        "depth_coverage": torch.zeros(1, 16, 16),
        "map": torch.zeros(1, 8, 256, 256, dtype=torch.bool),
        "goal_ids": torch.ones(1, 8, dtype=torch.long),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paper", action="store_true")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args()
    names = ["tiny", "small"] + (["paper"] if args.paper else [])
    print(
        f"| preset ({args.device}, {torch.get_num_threads()} threads) | parameters "
        "| ms per frame (median) |"
    )
    print("| --- | ---: | ---: |")
    for name in names:
        model = NovaDrive(PRESETS[name]).to(args.device).eval()
        batch = {k: v.to(args.device) for k, v in _batch(224).items()}
        repeats = 1 if name == "paper" and args.device == "cpu" else 10
        times = []
        with torch.no_grad():
            model(batch)  # warm-up
            for _ in range(repeats):
                if args.device.startswith("cuda"):
                    torch.cuda.synchronize()
                t = time.perf_counter()
                model(batch)
                if args.device.startswith("cuda"):
                    torch.cuda.synchronize()
                times.append((time.perf_counter() - t) * 1e3)
        params = sum(p.numel() for p in model.parameters())
        print(f"| {name} | {params / 1e6:,.1f} M | {statistics.median(times):,.1f} |")


if __name__ == "__main__":
    sys.exit(main())
