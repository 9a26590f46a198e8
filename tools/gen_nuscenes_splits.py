"""Write nova_data/sources/nuscenes/official_splits.json from the nuScenes devkit.

Runs in the devkit's virtual environment (``.venv-devkit/bin/python
tools/gen_nuscenes_splits.py``): the scene lists of ``nuscenes.utils.splits`` and the CAN
bus API's blacklist are facts of the dataset, kept as data so that nova-data never imports
the devkit at run time. tests/town/test_town_devkit.py checks the file against the devkit.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from nuscenes.can_bus.can_bus_api import NuScenesCanBus
from nuscenes.utils.splits import create_splits_scenes

OUT = Path(__file__).resolve().parent.parent / "nova_data/sources/nuscenes/official_splits.json"
SPLITS = ("train", "val", "test", "mini_train", "mini_val")


def official_splits() -> dict:
    scenes = create_splits_scenes()
    # The blacklist is set in the constructor, which needs only a can_bus folder.
    with tempfile.TemporaryDirectory() as root:
        (Path(root) / "can_bus").mkdir()
        blacklist = NuScenesCanBus(dataroot=root).can_blacklist
    return {
        "source": "nuscenes-devkit 1.2.0: nuscenes.utils.splits.create_splits_scenes(), "
        "NuScenesCanBus.can_blacklist",
        "splits": {name: sorted(scenes[name]) for name in SPLITS},
        "can_blacklist": [f"scene-{n:04d}" for n in blacklist],
    }


if __name__ == "__main__":
    OUT.write_text(json.dumps(official_splits(), indent=1) + "\n")
    print(OUT, file=sys.stderr)
