"""Fixtures of the robustness suite: private copies of small exports to damage."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture
def nus3(nuscenes_root3, tmp_path) -> Path:
    """A private copy of the three-scene nuScenes export."""
    root = tmp_path / "nus3"
    shutil.copytree(nuscenes_root3, root)
    return root


@pytest.fixture(scope="module")
def built(nuscenes_root3, small_record_config, tmp_path_factory) -> Path:
    """A finished three-scene dataset (copied before each damaging test)."""
    from nova_data.build import BuildConfig, build_shards

    out = tmp_path_factory.mktemp("built") / "ds"
    result = build_shards(
        BuildConfig(out=out, source="nuscenes", root=nuscenes_root3, record=small_record_config)
    )
    assert not result.errors and result.records > 0
    return out


@pytest.fixture
def dataset(built, tmp_path) -> Path:
    out = tmp_path / "ds"
    shutil.copytree(built, out, symlinks=True)
    return out
