"""nuScenes source on the town's nuScenes export: scenes, frames, errors that name inputs."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from nova_data.errors import SourceError
from nova_data.records import RecordConfig, scene_records
from nova_data.sources.nuscenes.source import NuScenesSource

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def source(nuscenes_root) -> NuScenesSource:
    return NuScenesSource(nuscenes_root, VERSION)


def test_scene_frames_poses_agents_and_can(source):
    assert source.scene_names() == ["scene-0061"]
    assert source.scene_names("scene-0061") == ["scene-0061"]
    with pytest.raises(SourceError, match="scene-9999"):
        source.scene_names(["scene-9999"])
    scene = source.load("scene-0061")
    assert len(scene.frames) == 11 and scene.location == "boston-seaport"
    for f in scene.frames:
        assert f.lidar.timestamp_us == f.timestamp_us
        assert f.timestamp_us - f.camera.timestamp_us == 35_000
        assert f.camera.ego_pose.timestamp_us == f.camera.timestamp_us  # ego pose at camera time
        assert f.lidar.points.shape[1] == 5 and f.can is not None
        for a in f.agents:
            assert a.size_lwh[0] >= a.size_lwh[1] or a.category.startswith("human")
    assert np.all(np.diff(scene.ego_track.timestamps_us) == 50_000)
    assert scene.vector_map is not None and scene.vector_map.layers["lane"]


def test_split_file_selects_scenes(source, tmp_path):
    split = tmp_path / "val.txt"
    split.write_text("scene-0061\n")
    assert source.scene_names(str(split)) == ["scene-0061"]


@pytest.fixture
def broken(nuscenes_root, tmp_path):
    """A private copy of the export to damage."""
    root = tmp_path / "copy"
    shutil.copytree(nuscenes_root, root)
    return root


def _rewrite(path, fn):
    rows = json.loads(path.read_text())
    fn(rows)
    path.write_text(json.dumps(rows))


def _first_key(root, channel_ext):
    rows = json.loads((root / VERSION / "sample_data.json").read_text())
    return next(r for r in rows if r["is_key_frame"] and r["filename"].endswith(channel_ext))


def test_truncated_pcd_bin_is_named(broken):
    sd = _first_key(broken, ".pcd.bin")
    path = broken / sd["filename"]
    path.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(SourceError, match=sd["filename"].split("/")[-1] + ".*truncated"):
        NuScenesSource(broken, VERSION).load("scene-0061")
    path.unlink()
    with pytest.raises(SourceError, match="missing"):
        NuScenesSource(broken, VERSION).load("scene-0061")


def test_corrupt_jpeg_is_named(broken):
    sd = _first_key(broken, ".jpg")
    (broken / sd["filename"]).write_bytes(b"\xff\xd8 not really a jpeg")
    scene = NuScenesSource(broken, VERSION).load("scene-0061")
    with pytest.raises(SourceError, match=sd["token"]):
        scene_records(scene, RecordConfig(), split="train")


def test_missing_table_is_named(broken):
    (broken / VERSION / "instance.json").unlink()
    with pytest.raises(SourceError, match=r"instance\.json"):
        NuScenesSource(broken, VERSION)


def test_dangling_token_is_named(broken):
    _rewrite(
        broken / VERSION / "sample_data.json",
        lambda rows: rows[0].update(ego_pose_token="deadbeef" * 4),
    )
    with pytest.raises(SourceError, match=r"deadbeef.*referenced by sample_data"):
        NuScenesSource(broken, VERSION).load("scene-0061")


@pytest.mark.parametrize("rotation", [[float("nan"), 0, 0, 0], [2.0, 0.0, 0.0, 0.0]])
def test_bad_quaternion_is_named(broken, rotation):
    def damage(rows):
        rows[3]["rotation"] = rotation
        damage.token = rows[3]["token"]

    _rewrite(broken / VERSION / "ego_pose.json", damage)
    with pytest.raises(SourceError, match=damage.token):
        NuScenesSource(broken, VERSION).load("scene-0061")


def test_old_map_version_is_refused(broken):
    path = broken / "maps" / "expansion" / "boston-seaport.json"
    data = json.loads(path.read_text())
    data["version"] = "1.2"
    path.write_text(json.dumps(data))
    with pytest.raises(SourceError, match=r"boston-seaport.json.*below 1\.3"):
        NuScenesSource(broken, VERSION).load("scene-0061")


def test_scene_without_can_falls_back_to_the_path(broken):
    for f in (broken / "can_bus").glob("scene-0061_*.json"):
        f.unlink()
    scene = NuScenesSource(broken, VERSION).load("scene-0061")
    assert all(f.can is None for f in scene.frames)
    records = scene_records(scene, RecordConfig(), split="train")
    assert all(r["steer_can_rad"] is None for r in records)
    assert all(np.isfinite(r["steer_rad"]) for r in records)


def test_records_from_another_camera(small_town_config, small_record_config, tmp_path):
    """build-shards --camera reads a surround camera through the same code: its own
    calibration (CAM_BACK's wide lens) and depth projected into it; a camera the dataroot
    lacks is an error naming the sample and channel."""
    from dataclasses import replace

    import pyarrow.parquet as pq

    from nova_data import ShardDataset
    from nova_data.build import BuildConfig, build_shards
    from nova_data.errors import ConfigError
    from nova_data.reading.check import validate_dataset
    from nova_data.town.export.nuscenes_export import export_nuscenes

    config = replace(small_town_config, scene_duration_s=1.5, camera_hz=2.0, image_size=(480, 270))
    six = export_nuscenes(tmp_path / "six", replace(config, cameras="all"), 0, 1)
    (name,) = NuScenesSource(six, VERSION).scene_names()
    back = NuScenesSource(six, VERSION, camera="CAM_BACK").load(name)
    assert {f.camera.channel for f in back.frames} == {"CAM_BACK"}
    fx = {}
    for camera in ("CAM_FRONT", "CAM_BACK"):
        out = tmp_path / camera
        cfg = BuildConfig(
            out=out, source="nuscenes", root=six, camera=camera, record=small_record_config
        )
        result = build_shards(cfg)
        assert not result.errors and result.records > 0
        assert validate_dataset(out) == []
        record = ShardDataset(out)[0]
        table = pq.read_table(sorted(out.rglob("*.parquet"))[0], columns=["camera_intrinsics"])
        fx[camera] = table.column("camera_intrinsics")[0].as_py()[0]  # row-major 3x3
        assert float(record["depth_coverage"].float().mean()) > 0.05, camera
    assert fx["CAM_BACK"] == pytest.approx(
        fx["CAM_FRONT"] * 809.2209905677063 / 1252.8131, rel=1e-3
    )
    with pytest.raises(ConfigError, match="CAM_SIDE"):
        NuScenesSource(six, VERSION, camera="CAM_SIDE")
    front_only = export_nuscenes(tmp_path / "front", config, 0, 1)
    with pytest.raises(SourceError, match="no key-frame CAM_BACK sample_data"):
        NuScenesSource(front_only, VERSION, camera="CAM_BACK").load(name)
