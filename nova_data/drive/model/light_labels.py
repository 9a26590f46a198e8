"""Traffic-light labels for training (``nova-data train --light-loss W``), from the town.

What the label is: the state of the light the ego drives towards at the record's time,
one of LIGHT_CLASSES (``none`` when no signalled stop line lies within 45 m ahead;
town/signals.LightsAhead says which line counts). The model's light head predicts it
from the <act> token (losses.light_loss), an auxiliary target that makes the token carry
the colour the action has to depend on.

Where it comes from: nuScenes and Waymo logs record no light state, so the records do not
carry one either. For shards built from the synthetic town the state is a function of the
town and the scene clock: the manifest's build options rebuild the same town
(town/config.build_town_config), a record's timestamp gives its scene time
(town/nuscenes_export.scene_time_s) and its ego_pose where the ego stood. Shards of real
logs are refused with a message that says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from nova_data.dataset import ShardDataset
from nova_data.drive.model.config import LIGHT_CLASSES
from nova_data.errors import ConfigError
from nova_data.geometry.quaternion import rotation_from_quaternion, yaw_from_rotation
from nova_data.manifest import Manifest

__all__ = [
    "LIGHT_CLASSES",
    "FolderTagged",
    "LightLabels",
    "inverse_sqrt_class_weights",
    "town_lights_of",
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


def town_lights_of(folder: Path, manifest: Manifest):
    """The town/signals.LightsAhead of the town a shard folder was built from (its
    manifest's build options); ConfigError when the folder holds real logs."""
    from nova_data.town.config import build_town_config
    from nova_data.town.signals import LightsAhead
    from nova_data.town.world import Town

    kind = manifest.source.kind
    if kind != "town":
        raise ConfigError(
            f"{folder}: light labels come from the synthetic town's own light schedule; "
            f"these shards were built from {kind} logs, which record no light state "
            "(train without --light-loss)"
        )
    cfg = manifest.config
    town = build_town_config(
        tuple(cfg.get("town_grid", (3, 3))),
        float(cfg["town_duration_s"]),
        float(cfg.get("town_drift_m", 0.0)),
        cfg.get("town_three_way", "stop_sign"),
    )
    return LightsAhead(Town.generate(town, int(cfg["town_seed"])).network)


class LightLabels:
    """The light label of every record in ``folders`` (all splits), looked up by the
    folder's number (its place in ``folders``, ShardDataset.folder_of) and record id: two
    towns built apart name their logs alike, so an id alone does not name a record.

    ``labels(record_ids, folders)`` -> (B,) int64 indices into LIGHT_CLASSES; ``folders``
    may be left out when only one folder was read. ``counts`` gives how many records have
    each class."""

    def __init__(self, folders: Path | Sequence[Path]) -> None:
        from nova_data.town.nuscenes_export import scene_time_s

        self.folders = (
            [Path(folders)] if isinstance(folders, (str, Path)) else [Path(f) for f in folders]
        )
        self.by_id: dict[tuple[int, str], int] = {}
        for number, folder in enumerate(self.folders):
            rows = ShardDataset(folder, columns=["timestamp_us", "ego_pose"], transform=None)
            lights = town_lights_of(folder, rows.shards.manifest)
            for i in range(len(rows)):
                row = rows[i]
                pose = np.asarray(row["ego_pose"], np.float64)
                ahead = lights(
                    pose[0],
                    pose[1],
                    yaw_from_rotation(rotation_from_quaternion(pose[3:7])),
                    scene_time_s(row["timestamp_us"]),
                )
                label = 0 if ahead is None else LIGHT_CLASSES.index(ahead[0].lower())
                self.by_id[number, row["record_id"]] = label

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
