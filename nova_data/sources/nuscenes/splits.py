"""The official nuScenes scene splits, as data (``official_splits.json``).

The lists are the devkit's ``nuscenes.utils.splits.create_splits_scenes()`` (train 700,
val 150, test 150, mini_train 8, mini_val 2 scene names) and the CAN bus API's blacklist of
scenes without CAN data, written by ``tools/gen_nuscenes_splits.py`` in the devkit's venv
and checked against the devkit by the conformance test; the devkit is never imported here.

A scene's split depends on the version folder it is read from: ``v1.0-mini`` uses the mini
lists (mini_train holds two scenes of the trainval val list), any other version the
train / val / test lists.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

__all__ = ["OFFICIAL_ROLE", "official_split", "official_splits"]

# Official list -> the role a record's ``split`` column carries.
OFFICIAL_ROLE = {
    "train": "train",
    "val": "val",
    "test": "test",
    "mini_train": "train",
    "mini_val": "val",
}


@cache
def official_splits() -> dict:
    """{"splits": {list name: [scene names]}, "can_blacklist": [scene names], "source"}."""
    text = resources.files(__package__).joinpath("official_splits.json").read_text()
    return json.loads(text)


def _lists_for(version: str) -> tuple[str, ...]:
    return ("mini_train", "mini_val") if version.endswith("mini") else ("train", "val", "test")


def official_split(scene_name: str, version: str) -> str | None:
    """The official list (mini_train, mini_val, train, val or test) that names
    ``scene_name`` for a dataroot of ``version``, or None when none does."""
    splits = official_splits()["splits"]
    return next((name for name in _lists_for(version) if scene_name in splits[name]), None)
