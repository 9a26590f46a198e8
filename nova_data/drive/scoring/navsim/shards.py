"""PDMS / EPDMS of methods' plans over a dataset folder (``nova-data score --data``): its
records read episode by episode into scenes, the reference rows beside the methods."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from numpy.typing import NDArray

from nova_data.drive.scoring.navsim.scene import NAVSIM_COLUMNS, episode_scenes
from nova_data.drive.scoring.navsim.score import score_scenes, summarize
from nova_data.drive.scoring.planning import planning_records, reference_plans
from nova_data.reading.dataset import ShardDataset

__all__ = ["WHEELBASE_M", "score_navsim_shards"]

# The ego's wheelbase by the records' dataset (the sources' own figures).
WHEELBASE_M = {"nuscenes": 2.588, "waymo": 2.99, "synthetic": 2.588}


def score_navsim_shards(
    root: Path,
    methods: Mapping[str, Mapping[str, NDArray]],
    *,
    references: bool = True,
) -> dict[str, dict[str, Any]] | None:
    """PDMS / EPDMS (:mod:`nova_data.drive.scoring.navsim.score`) of each method's plans
    (record id -> (T, 3) poses at the records' future step) and, with ``references``, the
    reference rows (the logged future and constant velocity, as the planning table's) over
    the records at ``root``; None when the shards hold no vector-map columns (EPDMS needs
    the lanes: build with --map-vectors)."""
    light = ShardDataset(root, transform=None, columns=["record_id", "episode_id"])
    names = set(light.shards.contract.names)
    if "map_vec_points" not in names:
        return None
    layers = list(light.shards.manifest.map_layers)
    step_s = light.shards.manifest.future_step_s
    past_step_s = light.shards.manifest.past_step_s
    episodes: dict[str, list[int]] = defaultdict(list)
    for i in range(len(light)):
        episodes[light[i]["episode_id"]].append(i)
    ds = ShardDataset(root, transform=None, columns=[c for c in NAVSIM_COLUMNS if c in names])
    parts, skipped = [], defaultdict(int)
    for idx in episodes.values():
        rows = [ds[i] for i in idx]
        known = [r for r in rows if r["dataset"] in WHEELBASE_M]
        skipped["records_of_a_dataset_of_unknown_wheelbase"] += len(rows) - len(known)
        scenes, left = episode_scenes(known, layers, step_s, WHEELBASE_M, past_step_s=past_step_s)
        for why, n in left.items():
            skipped[why] += n
        every = dict(reference_plans(planning_records(known), step_s)) if references else {}
        every.update(methods)
        parts.append(score_scenes(scenes, every, step_s))
    return summarize(parts, {k: v for k, v in skipped.items() if v})
