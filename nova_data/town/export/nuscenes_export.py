"""Write synthetic drives as a nuScenes dataset: 13 tables, samples/sweeps, map, CAN bus.

Layout (see shared/reference/nuscenes-format.md)::

    <out>/<version>/{attribute,calibrated_sensor,category,ego_pose,instance,log,map,
                     sample,sample_annotation,sample_data,scene,sensor,visibility}.json
    <out>/samples/{CAM_FRONT,LIDAR_TOP}/<logfile>__<channel>__<ts>.{jpg,pcd.bin}
    <out>/sweeps/...                      (non-key frames)
    <out>/maps/<hash>.png                 (semantic prior, 10 px/m)
    <out>/maps/expansion/<location>.json  (map expansion v1.3)
    <out>/can_bus/scene-NNNN_<message>.json
    <out>/town.json                       (what no table holds: town/export/town_extras.py)

The whole tree is written under ``<out>.partial`` and renamed into place at the end, so
a reader never sees half a dataset; a killed run resumes at its unfinished scenes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nova_data.errors import ConfigError
from nova_data.sources.nuscenes.splits import official_splits
from nova_data.sources.nuscenes.tables import TABLES
from nova_data.town.config import TownConfig
from nova_data.town.export.atomic_dir import (
    finish_output,
    map_scenes_resumable,
    start_output,
    town_output_key,
)
from nova_data.town.export.can_bus import can_messages
from nova_data.town.export.nuscenes_map import build_map_expansion
from nova_data.town.export.nuscenes_scene import SceneWriter
from nova_data.town.export.tokens import Tokens
from nova_data.town.export.town_extras import EXTRAS_FILE, town_extras
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.surround import SURROUND
from nova_data.town.render.texture import paint_ground
from nova_data.town.world.drive import record_drive
from nova_data.town.world.driver import DriverParams
from nova_data.town.world.signals import LightsAhead
from nova_data.town.world.town import Town, World

__all__ = [
    "MINI_SCENES",
    "NUSCENES_TABLES",
    "export_nuscenes",
    "scene_time_s",
    "town_scene_names",
    "town_version",
]

# The 13 tables, as the reader expects them (one list for writer and reader).
NUSCENES_TABLES = TABLES
# The official mini split holds 10 scenes; a larger export is written as v1.0-trainval.
MINI_SCENES = 10
# 2018-08-01 19:26:43.547590 UTC: scenes start an hour apart from here.
BASE_TIMESTAMP_US = 1533151603547590
SCENE_SPACING_US = 3_600_000_000
CATEGORIES = {
    "vehicle.car": "Vehicle designed primarily for personal use, e.g. sedans, hatch-backs.",
    "human.pedestrian.adult": "Adult subcategory.",
}
ATTRIBUTES = {
    "vehicle.moving": "Vehicle is moving.",
    "vehicle.stopped": "Vehicle, with a driver/rider in/on it, is currently stationary.",
    "vehicle.parked": "Vehicle is stationary (usually for longer duration) with no driver.",
    "pedestrian.moving": "The human is moving.",
    "pedestrian.standing": "The human is standing.",
    "pedestrian.sitting_lying_down": "The human is sitting or lying down.",
    "cycle.with_rider": "There is a rider on the bicycle or motorcycle.",
    "cycle.without_rider": "There is NO rider on the bicycle or motorcycle.",
}
VISIBILITY = (
    ("1", "v0-40", "visibility of whole object is between 0 and 40%"),
    ("2", "v40-60", "visibility of whole object is between 40 and 60%"),
    ("3", "v60-80", "visibility of whole object is between 60 and 80%"),
    ("4", "v80-100", "visibility of whole object is between 80 and 100%"),
)


def _write_json(path: Path, content: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(content, indent=0, separators=(",", ":")))


def town_version(scenes: int) -> str:
    """The version folder of an export of ``scenes`` scenes: v1.0-mini up to the mini
    split's 10 scenes, v1.0-trainval above."""
    return "v1.0-mini" if scenes <= MINI_SCENES else "v1.0-trainval"


def town_scene_names(scenes: int, version: str) -> list[str]:
    """Official nuScenes scene names for an export's ``scenes`` scenes, in scene order.

    v1.0-mini: the 10 mini scenes in name order (scene-0061 mini_train, scene-0103
    mini_val, ...), so any official tool's mini split selects them; another version: the
    train and val scenes in name order, leaving out those the devkit's CAN bus API refuses
    (its ``can_blacklist``). A scene's split is then the official one of its name.
    """
    data = official_splits()
    splits = data["splits"]
    if version.endswith("mini"):
        names = sorted(splits["mini_train"] + splits["mini_val"])
    else:
        blacklist = set(data["can_blacklist"])
        names = sorted(n for n in splits["train"] + splits["val"] if n not in blacklist)
    if scenes > len(names):
        hint = f"; write more than {MINI_SCENES} under v1.0-trainval" if len(names) < 20 else ""
        raise ConfigError(
            f"scenes: {version} has {len(names)} official scene names for the town, "
            f"{scenes} asked for{hint}"
        )
    return names[:scenes]


def export_nuscenes(
    out_dir: Path,
    config: TownConfig,
    seed: int,
    scenes: int,
    *,
    version: str | None = None,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Synthesise ``scenes`` drives in the town of ``seed`` and write them to ``out_dir``.

    ``version``: the tables' folder; by default :func:`town_version` of ``scenes``. Scenes
    carry official names (:func:`town_scene_names`). Returns ``out_dir``. Raises
    ConfigError if ``out_dir`` exists and is not empty, or if ``version`` has fewer
    official names than ``scenes``. ``progress(n)`` is called after each scene with the
    number of scenes finished. A run killed part-way is resumed by the same call
    (town.export.atomic_dir).
    """
    out_dir = Path(out_dir)
    version = version or town_version(scenes)
    names = town_scene_names(scenes, version)
    key = town_output_key("nuscenes", config, seed, scenes, version=version)
    tmp = start_output(out_dir, scenes, key)
    tok = Tokens(f"nuscenes/{seed}/{config.location}")
    town = Town.generate(config, seed)
    tables: dict[str, list[dict[str, Any]]] = {name: [] for name in NUSCENES_TABLES}
    _static_tables(tables, tok, config)
    spec = config.spec
    map_png = f"maps/{spec.map_png_hash}.png"
    _write_semantic_prior(tmp / map_png, town)
    _write_json(tmp / "maps" / "expansion" / f"{config.location}.json", build_map_expansion(town))
    jobs = map_scenes_resumable(
        tmp, _setup, (config, seed, tmp, names), _scene_job, scenes, workers
    )
    for i, (scene_tables, can_files) in enumerate(jobs):
        for name, rows in scene_tables.items():
            tables[name].extend(rows)
        for fname, content in can_files.items():
            _write_json(tmp / "can_bus" / fname, content)
        if progress is not None:
            progress(i + 1)
    tables["map"].append(
        {
            "token": tok("map", config.location),
            "log_tokens": [r["token"] for r in tables["log"]],
            "category": "semantic_prior",
            "filename": map_png,
        }
    )
    for name, rows in tables.items():
        _write_json(tmp / version / f"{name}.json", rows)
    extras = town_extras(tables, LightsAhead(town.network), DriverParams(), scene_time_s)
    _write_json(tmp / EXTRAS_FILE, extras)
    return finish_output(tmp, out_dir)


def scene_time_s(timestamp_us: int) -> float:
    """The town's scene clock (s from the scene's start, the clock its lights run on) of a
    timestamp this export wrote: scene i starts at BASE_TIMESTAMP_US + i x 1 h, and a
    scene is far shorter than an hour."""
    return ((int(timestamp_us) - BASE_TIMESTAMP_US) % SCENE_SPACING_US) / 1e6


def _setup(config: TownConfig, seed: int, root: Path, names: list[str]) -> dict[str, Any]:
    town = Town.generate(config, seed)
    rig = SensorRig(town, paint_ground(town.layout, town.network), config)
    return {
        "town": town,
        "rig": rig,
        "config": config,
        "root": root,
        "names": names,
        "tok": Tokens(f"nuscenes/{seed}/{config.location}"),
    }


def _scene_job(ctx: dict[str, Any], i: int) -> tuple[dict[str, list], dict[str, Any]]:
    """Render and write scene ``i``'s files; return its table rows and CAN bus files."""
    config = ctx["config"]
    start_us = BASE_TIMESTAMP_US + i * SCENE_SPACING_US
    log = record_drive(World(ctx["town"], scene_seed=i), config.scene_duration_s + 0.2)
    tables: dict[str, list] = {name: [] for name in NUSCENES_TABLES}
    name = ctx["names"][i]
    writer = SceneWriter(ctx["root"], tables, ctx["tok"], ctx["rig"], config, i, start_us, name)
    t0, t1, t_key = writer.write(log)
    can = {
        f"{name}_{message}.json": content
        for message, content in can_messages(log, start_us, t0, t1, t_key).items()
    }
    return tables, can


def _static_tables(tables: dict[str, list], tok: Tokens, config: TownConfig) -> None:
    sensors = [("CAM_FRONT", "camera"), ("LIDAR_TOP", "lidar")]
    if config.cameras == "all":
        sensors += [(channel, "camera") for channel in SURROUND]
    for channel, modality in sensors:
        tables["sensor"].append(
            {"token": tok("sensor", channel), "channel": channel, "modality": modality}
        )
    for name, desc in CATEGORIES.items():
        tables["category"].append(
            {"token": tok("category", name), "name": name, "description": desc}
        )
    for name, desc in ATTRIBUTES.items():
        tables["attribute"].append(
            {"token": tok("attribute", name), "name": name, "description": desc}
        )
    for token, level, desc in VISIBILITY:
        tables["visibility"].append({"token": token, "level": level, "description": desc})


def _write_semantic_prior(path: Path, town: Town) -> None:
    """Drivable area at 10 px/m from the map origin, north up (row 0 = largest y)."""
    res = 0.1
    x1, y1 = town.layout.bounds[2], town.layout.bounds[3]
    w, h = int(np.ceil(x1 / res)), int(np.ceil(y1 / res))
    img = np.zeros((h, w), np.uint8)
    parts = getattr(town.layout.drivable_area, "geoms", [town.layout.drivable_area])
    for poly in parts:
        rings = [np.asarray(poly.exterior.coords)] + [np.asarray(r.coords) for r in poly.interiors]
        px = [
            np.round(np.stack([r[:, 0] / res, h - r[:, 1] / res], 1)).astype(np.int32)
            for r in rings
        ]
        cv2.fillPoly(img, px[:1], 255)
        for hole in px[1:]:
            cv2.fillPoly(img, [hole], 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 3])
