"""Traffic-light labels for training (``nova-data train --light-loss W``), from the records.

What the label is: the state of the light the ego drives towards at the record's time,
one of LIGHT_CLASSES (``none`` when no signalled stop line lies within 45 m ahead;
town/world/signals.LightsAhead says which line counts). The model's light head predicts it
from the <act> token (heads.light_loss), an auxiliary target that makes the token carry
the colour the action has to depend on.

Where it comes from: the records' ``light_ahead`` column (record contract v4), which the
synthetic town writes at build time (town/source.TownSource: its lights run on a known
schedule). nuScenes and Waymo logs record no light state, so their records hold null
there; such shards, and shards built before contract v4, are refused with a message
that says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from nova_data.drive.model.config import LIGHT_CLASSES
from nova_data.errors import ConfigError
from nova_data.reading.dataset import ShardDataset

__all__ = [
    "LIGHT_CLASSES",
    "FolderTagged",
    "LightLabels",
    "inverse_sqrt_class_weights",
]


def inverse_sqrt_class_weights(labels: torch.Tensor, n_classes: int) -> torch.Tensor:
    """(n_classes,) float32 loss weights from (N,) int64 training labels: each class's
    weight is 1 / sqrt(its share of the frames), scaled so the mean weight over the N
    frames is 1 (the loss keeps its size). Most frames have no light ahead and a green at
    the line is rare; the square root lifts the rare classes without letting a handful of
    frames dominate. A class with no frames gets the weight of a class with one."""
    counts = torch.bincount(labels, minlength=n_classes).float()
    weight = (counts.sum() / counts.clamp_min(1.0)).sqrt()
    return weight / (weight * counts).sum() * counts.sum()


class LightLabels:
    """The light label of every record in ``folders`` (all splits), looked up by the
    folder's number (its place in ``folders``, ShardDataset.folder_of) and record id: two
    towns built apart name their logs alike, so an id alone does not name a record.

    ``labels(record_ids, folders)`` -> (B,) int64 indices into LIGHT_CLASSES; ``folders``
    may be left out when only one folder was read. ``counts`` gives how many records have
    each class."""

    def __init__(self, folders: Path | Sequence[Path]) -> None:
        self.folders = (
            [Path(folders)] if isinstance(folders, (str, Path)) else [Path(f) for f in folders]
        )
        self.by_id: dict[tuple[int, str], int] = {}
        for number, folder in enumerate(self.folders):
            names = ShardDataset(folder, columns=["record_id"], transform=None).shards
            if "light_ahead" not in names.contract.names:
                raise ConfigError(
                    f"{folder}: record contract v{names.contract.version} has no light_ahead "
                    "(v4 added it): rebuild the town's shards, or train without --light-loss"
                )
            rows = ShardDataset(folder, columns=["light_ahead"], transform=None)
            for i in range(len(rows)):
                row = rows[i]
                if row["light_ahead"] is None:
                    raise ConfigError(
                        f"{folder}: record {row['record_id']} has no light state: light "
                        "labels come from the synthetic town's own light schedule, and "
                        "real logs record no light state (train without --light-loss)"
                    )
                self.by_id[number, row["record_id"]] = LIGHT_CLASSES.index(row["light_ahead"])

    def __call__(
        self, record_ids: Sequence[str], folders: Sequence[int] | None = None
    ) -> torch.Tensor:
        if folders is None:
            if len(self.folders) > 1:
                raise ValueError("light labels over several folders need each record's folder")
            folders = [0] * len(record_ids)
        try:
            return torch.tensor(
                [self.by_id[int(f), r] for f, r in zip(folders, record_ids, strict=True)],
                dtype=torch.long,
            )
        except KeyError as exc:
            number, rid = exc.args[0]
            raise ConfigError(
                f"record {rid}: no light label (not in {self.folders[number]})"
            ) from exc

    @property
    def counts(self) -> dict[str, int]:
        values = np.bincount(list(self.by_id.values()), minlength=len(LIGHT_CLASSES))
        return {name: int(n) for name, n in zip(LIGHT_CLASSES, values)}


class FolderTagged(Dataset):
    """``dataset`` (a ShardDataset, pairs or not) with each record's folder number added to
    it as ``folder`` (int; the current record of a pair), for LightLabels' lookup."""

    def __init__(self, dataset: ShardDataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int):
        item, folder = self.dataset[index], self.dataset.folder_of(index)
        if isinstance(item, tuple):
            prev, cur = item
            return prev, {**cur, "folder": folder}
        return {**item, "folder": folder}
