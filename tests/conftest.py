"""Shared fixtures."""

from __future__ import annotations

import pytest

from nova_data.contract import Contract, load_contract


@pytest.fixture(scope="session")
def contract() -> Contract:
    return load_contract()


# ---- synthetic town fixtures (small: short scenes, reduced images) ------------------------
from pathlib import Path  # noqa: E402

from nova_data.town.config import TownConfig  # noqa: E402

# Busy enough that every scene has annotated boxes in CAM_FRONT's view.
SMALL_TOWN = TownConfig(
    scene_duration_s=5.0,
    image_size=(800, 450),
    waymo_image_size=(480, 320),
    vehicles=25,
    parked_per_road=5.0,
    camera_hz=6.0,
)


@pytest.fixture(scope="session")
def small_town_config() -> TownConfig:
    return SMALL_TOWN


@pytest.fixture(scope="session")
def nuscenes_root(tmp_path_factory) -> Path:
    """A one-scene nuScenes export of the small town, seed 0."""
    from nova_data.town.nuscenes_export import export_nuscenes

    return export_nuscenes(tmp_path_factory.mktemp("nus") / "nuscenes", SMALL_TOWN, 0, 1)


@pytest.fixture(scope="session")
def waymo_root(tmp_path_factory) -> Path:
    """A one-segment Waymo export of the small town (3 s), seed 0."""
    from dataclasses import replace

    from nova_data.town.waymo_export import export_waymo

    config = replace(SMALL_TOWN, scene_duration_s=3.0)
    return export_waymo(tmp_path_factory.mktemp("wod") / "waymo", config, 0, 1)
