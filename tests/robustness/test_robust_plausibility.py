"""Poses and calibrations no vehicle can have are refused with the table, token and limit."""

from __future__ import annotations

import json

import pytest

from nova_data.errors import SourceError
from nova_data.sources.nuscenes.source import NuScenesSource

VERSION = "v1.0-mini"


def _rewrite(path, fn):
    rows = json.loads(path.read_text())
    fn(rows)
    path.write_text(json.dumps(rows))


def _lidar_sweep_pose(root):
    """The token of an ego pose of a LiDAR sweep in the middle of scene-0061."""
    rows = json.loads((root / VERSION / "sample_data.json").read_text())
    lidar = [r for r in rows if r["filename"].endswith(".pcd.bin")]
    return sorted(lidar, key=lambda r: r["timestamp"])[len(lidar) // 4]["ego_pose_token"]


@pytest.mark.parametrize(
    "shift, match",
    [
        (200.0, r"moves 200\.\d m in 50 ms.*limit of 70 m/s"),
        (1e300, r"beyond the limit of 1e\+06 m"),
    ],
)
def test_a_pose_glitch_is_named(nus3, shift, match):
    token = _lidar_sweep_pose(nus3)

    def glitch(rows):
        rec = next(r for r in rows if r["token"] == token)
        rec["translation"][0] += shift

    _rewrite(nus3 / VERSION / "ego_pose.json", glitch)
    source = NuScenesSource(nus3, VERSION)
    with pytest.raises(SourceError, match=match) as info:
        source.load("scene-0061")
    assert token in str(info.value) and "ego_pose.json" in str(info.value)


def test_an_absurd_focal_length_is_named(nus3):
    def absurd(rows):
        for r in rows:
            if r["camera_intrinsic"]:
                r["camera_intrinsic"][0][0] = 1e300

    _rewrite(nus3 / VERSION / "calibrated_sensor.json", absurd)
    with pytest.raises(SourceError, match=r"focal lengths fx=1e\+300"):
        NuScenesSource(nus3, VERSION).load("scene-0061")


def test_map_tiles_of_a_long_scene_use_bounded_windows(nuscenes_root, small_record_config):
    """A track longer than the largest pre-drawn region is tiled window by window, and a
    tile is the same as from one region covering it (the tile depends on the map only)."""
    import numpy as np

    from nova_data.features.map_raster import SceneTiles

    scene = NuScenesSource(nuscenes_root, VERSION).load("scene-0061")
    cfg = small_record_config.map
    xy = scene.ego_track.xyz_m[:, :2]
    one = SceneTiles(scene.vector_map, xy, cfg, pad_m=40.0)
    far = np.vstack([xy, xy[-1] + [5000.0, 0.0]])  # a far point: the extent a glitch gives
    windows = SceneTiles(scene.vector_map, far, cfg, pad_m=40.0, max_extent_m=150.0)
    assert windows._raster is None  # nothing drawn over the 5 km extent
    x, y = xy[len(xy) // 2]
    a, b = one.tile(x, y, 0.3), windows.tile(x, y, 0.3)
    assert windows._raster.packed.shape[0] <= 150 / windows._raster.res + 1
    assert np.mean(a != b) < 0.01  # sub-pixel placement of the two regions' grids only


def test_the_speed_limit_is_a_build_setting(
    nuscenes_root3, small_record_config, tmp_path, monkeypatch
):
    import nova_data.plausibility as plausibility
    from nova_data.build import BuildConfig, build_shards

    monkeypatch.setattr(plausibility, "_SLACK_M", 0.0)  # no noise allowance: speed alone

    result = build_shards(
        BuildConfig(
            out=tmp_path / "out",
            source="nuscenes",
            root=nuscenes_root3,
            scenes=("scene-0061",),
            record=small_record_config,
            max_speed_mps=0.1,  # the town's ego drives faster: every step is "a glitch"
            max_error_rate=1.0,
        )
    )
    (error,) = result.errors
    assert "limit of 0.1 m/s (build-shards --max-speed-mps)" in error["reason"]
