"""Waymo source on the town's Waymo export: records, geometry against the town's truth, errors."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.contract import load_contract, validate_record
from nova_data.errors import SourceError
from nova_data.features.map_raster import MapRasterConfig, rasterize_vector
from nova_data.records import RecordConfig, scene_records
from nova_data.sources.waymo.source import WaymoSource
from nova_data.town.export.nuscenes_map import town_vector_map
from nova_data.town.export.waymo_export import BASE_TIMESTAMP_US
from nova_data.town.render.sensors import SensorRig
from nova_data.town.render.texture import paint_ground
from nova_data.town.render.waymo_sensors import WaymoRig
from nova_data.town.world.drive import record_drive
from nova_data.town.world.town import Town, World


@pytest.fixture(scope="module")
def waymo_scene(waymo_root):
    src = WaymoSource(waymo_root)
    (name,) = src.scene_names()
    return src.load(name)


@pytest.fixture(scope="module")
def truth(small_town_config):
    """The town, its rig and the drive the Waymo export was rendered from."""
    config = replace(small_town_config, scene_duration_s=3.0)
    town = Town.generate(config, 0)
    rig = WaymoRig(
        SensorRig(town, paint_ground(town.layout, town.network), config), config.waymo_image_size
    )
    log = record_drive(World(town, scene_seed=0), config.scene_duration_s + 0.2)
    return town, rig, log


def test_every_frame_yields_a_valid_record(waymo_scene):
    cfg = RecordConfig()
    records = scene_records(waymo_scene, cfg, split="train")
    assert len(records) == len(waymo_scene.frames) == 30
    contract = load_contract(cfg.contract_version)
    for r in records:
        assert validate_record(r, contract, cfg.dims) == []
        assert r["map_available"] and r["steer_can_rad"] is None and r["dataset"] == "waymo"


def test_points_match_the_town_ray_cast_within_1_cm(waymo_scene, truth):
    _, rig, log = truth
    for frame in waymo_scene.frames[::9]:
        t = (frame.timestamp_us - BASE_TIMESTAMP_US) / 1e6
        pose = log.world_from_ego(t)
        hits, _ = rig.base.cast(pose @ rig.vehicle_from_top, rig._dirs, log.boxes(t), 75.0)
        expected = hits.points_world[np.isfinite(hits.range_m)]
        got = frame.ego_pose.world_from_ego.apply(
            frame.lidar.load_points()[:, :3].astype(np.float64)
        )
        assert got.shape == expected.shape
        assert np.abs(got - expected).max() < 0.01


def test_projected_lidar_lands_on_the_right_objects(waymo_scene, truth):
    _, rig, log = truth
    hits = []
    for frame in waymo_scene.frames[::5]:
        t = (frame.timestamp_us - BASE_TIMESTAMP_US) / 1e6
        actors = log.boxes(t)
        img = rig.camera(log.world_from_ego(t), actors, t)
        _, actor_px = rig.range_image(log.world_from_ego(t), actors)
        ids = actor_px.ravel()[
            (rig.range_image(log.world_from_ego(t), actors)[0][..., 0] > 0).ravel()
        ]
        cam = frame.camera
        p = (cam.ego_from_camera.inverse()).apply(
            frame.lidar.load_points()[:, :3].astype(np.float64)
        )
        front = p[:, 2] > 1.0
        uv = (
            p[:, :2] / p[:, 2:3] @ np.diag([cam.intrinsics[0, 0], cam.intrinsics[1, 1]])
            + cam.intrinsics[:2, 2]
        )
        u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        inside = (
            front
            & (u >= 1)
            & (u < cam.width_px - 1)
            & (v >= 1)
            & (v < cam.height_px - 1)
            & (ids >= 0)
        )
        hits += [
            ids[i] in img.instance[v[i] - 1 : v[i] + 2, u[i] - 1 : u[i] + 2]
            for i in np.flatnonzero(inside)
        ]
    # The roof LiDAR and the camera differ in viewpoint, so a few points see what the camera
    # sees occluded; nearly all must land on their own object.
    assert len(hits) > 20 and np.mean(hits) > 0.95


def test_map_raster_matches_the_town_ground_truth(waymo_scene, truth):
    town, _, _ = truth
    gt = town_vector_map(town)
    for frame in waymo_scene.frames[::9]:
        p = frame.ego_pose.world_from_ego
        args = (p.translation[0], p.translation[1], p.yaw_rad)
        for layer, bound in (("drivable_area", 0.97), ("lane", 0.85), ("ped_crossing", 0.9)):
            cfg = MapRasterConfig(layers=(layer,))
            ours = rasterize_vector(waymo_scene.vector_map, *args, cfg)[0]
            ref = rasterize_vector(gt, *args, cfg)[0]
            union = (ours | ref).sum()
            if union:
                assert (ours & ref).sum() / union >= bound, layer


def test_steering_and_speed_match_the_expert(waymo_scene, truth):
    _, _, log = truth
    records = scene_records(waymo_scene, RecordConfig(), split="train")
    steer_err, speed_err = [], []
    for r in records[2:-2]:  # central differences need a neighbour on each side
        state = log.ego_state((r["timestamp_us"] - BASE_TIMESTAMP_US) / 1e6)
        steer_err.append(abs(float(r["steer_rad"]) - state[4]))
        speed_err.append(abs(float(r["speed_mps"]) - state[3]))
    assert np.median(steer_err) < 0.02 and np.median(speed_err) < 0.3


@pytest.fixture
def broken(waymo_root, tmp_path):
    root = tmp_path / "wod"
    shutil.copytree(waymo_root, root)
    return root


def _segment(root):
    return WaymoSource(root, allow_empty_map=True).scene_names()[0]


def test_missing_component_and_column_are_named(broken):
    name = _segment(broken)
    (broken / "training" / "lidar_calibration" / f"{name}.parquet").unlink()
    with pytest.raises(
        SourceError, match=f"segment {name}: component lidar_calibration is missing"
    ):
        WaymoSource(broken).load(name)


def test_missing_column_is_named(broken):
    name = _segment(broken)
    path = broken / "training" / "vehicle_pose" / f"{name}.parquet"
    table = pq.read_table(path)
    pq.write_table(table.drop(["[VehiclePoseComponent].world_from_vehicle.transform"]), path)
    with pytest.raises(SourceError, match=r"vehicle_pose.*world_from_vehicle\.transform"):
        WaymoSource(broken).load(name)


def test_crc_mismatch_and_truncated_tfrecord_are_named(broken):
    name = _segment(broken)
    (path,) = list(broken.rglob("*.tfrecord"))
    raw = bytearray(path.read_bytes())
    raw[40] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(SourceError, match=r"bad data CRC"):
        WaymoSource(broken).load(name)
    path.write_bytes(bytes(raw[:30]))
    with pytest.raises(SourceError, match=r"truncated"):
        WaymoSource(broken).load(name)
    assert WaymoSource(broken, allow_empty_map=False).scene_names() == [name]


def test_empty_range_image_is_named_and_the_build_goes_on(
    broken, waymo_root, small_record_config, tmp_path
):
    name = _segment(broken)
    path = broken / "training" / "lidar" / f"{name}.parquet"
    table = pq.read_table(path)
    col = "[LiDARComponent].range_image_return1.values"
    values = table.column(col).to_pylist()
    values[3] = []
    import pyarrow as pa

    table = table.set_column(
        table.schema.get_field_index(col), col, pa.array(values, table.schema.field(col).type)
    )
    pq.write_table(table, path)
    # Range images are read frame by frame, when the frame's record is built.
    scene = WaymoSource(broken).load(name)
    with pytest.raises(SourceError, match=f"segment {name} frame .*empty"):
        scene_records(scene, small_record_config, split="train")
    # A second, healthy segment (the original files under another name): the build reports
    # the bad one and converts the other.
    for comp in (waymo_root / "training").iterdir():
        shutil.copy(
            comp / f"{name}.parquet",
            broken / "training" / comp.name / "0000000000000000000_1_000_4_000.parquet",
        )
    result = build_shards(
        BuildConfig(
            out=tmp_path / "out",
            source="waymo",
            root=broken,
            source_options={"allow_empty_map": True},
            record=small_record_config,
            max_error_rate=1.0,
        )
    )
    assert [e["scene"] for e in result.errors] == [name] and "empty" in result.errors[0]["reason"]
    assert result.shards == 1 and result.records == 30
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["errors"] and math.isfinite(manifest["normalisation"]["speed_mps"]["mean"])


@pytest.fixture
def v1_only(waymo_root, tmp_path):
    """The same segment as a v1 download has it: only its TFRecord, under training/."""
    (src,) = list((waymo_root / "tfrecord").rglob("*.tfrecord"))
    dst = tmp_path / "v1" / "training_0000" / src.name
    dst.parent.mkdir(parents=True)
    shutil.copy(src, dst)
    return tmp_path / "v1"


@pytest.mark.slow
def test_v1_tfrecord_alone_gives_the_same_records_as_v2(
    v1_only, waymo_scene, small_record_config, tmp_path
):
    src = WaymoSource(v1_only)
    (name,) = src.scene_names()
    assert src.segments[name].v1 and src.segments[name].split == "training"
    ours = scene_records(src.load(name), small_record_config, split="train")
    ref = scene_records(waymo_scene, small_record_config, split="train")
    assert len(ours) == len(ref) == 30
    for a, b in zip(ours, ref):
        assert a["source_file"].endswith("_with_camera_labels.tfrecord")
        for key in a.keys() - {"source_file"}:
            same = (
                np.array_equal(a[key], b[key])
                if isinstance(a[key], np.ndarray)
                else a[key] == b[key]
            )
            assert same, key
    result = build_shards(
        BuildConfig(out=tmp_path / "out", source="waymo", root=v1_only, record=small_record_config)
    )
    assert result.records == 30 and not result.errors


def _rewrite_frame(path, index, edit):
    """Re-serialise frame ``index`` of a TFRecord with ``edit(fields) -> fields``."""
    from nova_data.formats.protobuf_wire import decode_fields, varint
    from nova_data.formats.tfrecord import read_records, write_records

    records = list(read_records(path))
    fields = edit(list(decode_fields(records[index])))
    out = bytearray()
    for number, wire, value in fields:
        out += varint(number << 3 | wire)
        if wire == 0:
            out += varint(value)
        elif wire == 2:
            out += varint(len(value)) + bytes(value)
        else:
            out += bytes(value)
    records[index] = bytes(out)
    write_records(path, records)


def test_bad_v1_frames_are_named(v1_only, small_record_config):
    (path,) = list(v1_only.rglob("*.tfrecord"))
    name = WaymoSource(v1_only).scene_names()[0]
    original = path.read_bytes()
    _rewrite_frame(path, 4, lambda fields: [f for f in fields if f[0] != 5])  # no lasers
    with pytest.raises(SourceError, match=f"segment {name}: frame .* lacks a FRONT image or a TOP"):
        WaymoSource(v1_only).load(name)

    def corrupt_range_image(fields):
        from nova_data.formats.protobuf_wire import Message

        laser = Message().int(1, 1).message(2, Message().bytes(2, b"not zlib"))
        return [f for f in fields if f[0] != 5] + [(5, 2, laser.serialize())]

    path.write_bytes(original)
    _rewrite_frame(path, 2, corrupt_range_image)
    scene = WaymoSource(v1_only).load(name)  # range images are decoded frame by frame
    with pytest.raises(SourceError, match=rf"{path.name} segment {name} frame 2 TOP.*not zlib"):
        scene_records(scene, small_record_config, split="train")
    path.write_bytes(original[: len(original) // 3])
    with pytest.raises(SourceError, match=r"truncated"):
        WaymoSource(v1_only).load(name)


def test_row_fetcher_reads_any_order_across_row_groups(tmp_path):
    import pyarrow as pa

    from nova_data.sources.waymo.payloads import RowFetcher

    path = tmp_path / "rows.parquet"
    values = [np.full(5, i, np.float32) for i in range(11)]
    pq.write_table(
        pa.table({"v": pa.array(values, pa.list_(pa.float32())), "i": list(range(11))}),
        path,
        row_group_size=3,
    )
    fetcher = RowFetcher(path, ["v", "i"], batch_rows=2)
    # In order, then backwards, then skipping into a later row group, then the last row.
    for row in [0, 1, 2, 3, 4, 1, 0, 9, 5, 10, 10, 6]:
        batch = fetcher.row(row)
        assert batch.num_rows == 1 and batch.column("i")[0].as_py() == row
        assert batch.column("v")[0].as_py() == [float(row)] * 5
    with pytest.raises(SourceError, match=r"rows\.parquet: no row 11"):
        fetcher.row(11)
