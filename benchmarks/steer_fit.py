"""How much of the expert's steering a trained run predicts, by steering magnitude.

Run: ``python benchmarks/steer_fit.py RUN SHARDS``. For the train and val splits of SHARDS
it prints, per bin of the expert's |steer_rad|, the frame count, the expert's mean |steer|
and the run's mean prediction signed like the expert's (rad). A model that fits the bends
predicts about the expert's magnitude in the top bins; one that regresses to the mean
predicts a fraction of it (docs/benchmarks.md, training the tiny preset).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torch.utils.data import DataLoader

from nova_data.drive.model.inference import Policy
from nova_data.errors import ShardError
from nova_data.reading.dataset import ShardDataset, collate

BINS_RAD = ((0.0, 0.03), (0.03, 0.08), (0.08, 0.15), (0.15, 0.30), (0.30, np.inf))


def predictions(model, data: str, split: str) -> tuple[np.ndarray, np.ndarray]:
    """(expert steer (N,), predicted steer (N,)), rad, over one split."""
    expert, predicted = [], []
    loader = DataLoader(ShardDataset(data, split=split), batch_size=32, collate_fn=collate)
    with torch.no_grad():
        for batch in loader:
            expert.append(batch["action"][:, 0].numpy())
            predicted.append(model(batch)["action"][:, 0].numpy())
    return np.concatenate(expert), np.concatenate(predicted)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("shards")
    args = parser.parse_args()
    model = Policy.load(args.run).model
    print("| split | expert abs(steer), rad | frames | expert mean | model, signed | share |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for split in ("train", "val"):
        try:
            expert, predicted = predictions(model, args.shards, split)
        except ShardError:
            continue  # a dataset without this split
        for lo, hi in BINS_RAD:
            m = (np.abs(expert) >= lo) & (np.abs(expert) < hi)
            if not m.any():
                continue
            want = float(np.abs(expert[m]).mean())
            got = float((predicted[m] * np.sign(expert[m])).mean())
            print(
                f"| {split} | {lo:.2f}-{hi:.2f} | {int(m.sum())} | {want:.3f} | {got:.3f} "
                f"| {got / want:.0%} |"
            )
        corr = np.corrcoef(expert, predicted)[0, 1]
        print(f"| {split} | correlation | {len(expert)} | | {corr:.3f} | |")


if __name__ == "__main__":
    main()
