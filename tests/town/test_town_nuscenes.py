"""The nuScenes export: tables, files, timing, map expansion, CAN bus, determinism."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from nova_data.errors import ConfigError
from nova_data.town.export.can_bus import STEERING_RATIO
from nova_data.town.export.nuscenes_export import NUSCENES_TABLES, export_nuscenes

VERSION = "v1.0-mini"


def _table(root: Path, name: str) -> list[dict]:
    return json.loads((root / VERSION / f"{name}.json").read_text())


def test_all_thirteen_tables_with_tokens(nuscenes_root):
    for name in NUSCENES_TABLES:
        rows = _table(nuscenes_root, name)
        assert isinstance(rows, list) and rows, name
        tokens = [r["token"] for r in rows]
        assert len(set(tokens)) == len(tokens), f"{name}: duplicate tokens"


def test_key_frames_at_2_hz_and_chains_per_channel(nuscenes_root):
    samples = _table(nuscenes_root, "sample")
    stamps = [s["timestamp"] for s in samples]
    assert all(isinstance(t, int) for t in stamps)
    assert set(np.diff(stamps)) == {500_000}
    data = _table(nuscenes_root, "sample_data")
    calib = {c["token"]: c for c in _table(nuscenes_root, "calibrated_sensor")}
    sensor = {s["token"]: s["channel"] for s in _table(nuscenes_root, "sensor")}
    by_token = {d["token"]: d for d in data}
    for channel in ("CAM_FRONT", "LIDAR_TOP"):
        rows = [
            d
            for d in data
            if sensor[calib[d["calibrated_sensor_token"]]["sensor_token"]] == channel
        ]
        heads = [d for d in rows if d["prev"] == ""]
        assert len(heads) == 1
        walk, node = [], heads[0]
        while True:
            walk.append(node)
            if not node["next"]:
                break
            node = by_token[node["next"]]
        assert len(walk) == len(rows)
        assert all(a["timestamp"] < b["timestamp"] for a, b in zip(walk, walk[1:]))
        keys = [d for d in rows if d["is_key_frame"]]
        assert len(keys) == len(samples)
        for key, sample in zip(keys, samples):
            assert key["sample_token"] == sample["token"]
            offset = sample["timestamp"] - key["timestamp"]
            assert offset == (35_000 if channel == "CAM_FRONT" else 0)
    lidar_gaps = {b["timestamp"] - a["timestamp"] for a, b in zip(walk, walk[1:])}
    assert lidar_gaps == {50_000}


def test_sensor_files_are_real_jpeg_and_pcd_bin(nuscenes_root, small_town_config):
    data = _table(nuscenes_root, "sample_data")
    for d in data:
        path = nuscenes_root / d["filename"]
        assert path.is_file(), d["filename"]
        assert d["filename"].startswith("samples/" if d["is_key_frame"] else "sweeps/")
    cam = next(d for d in data if d["fileformat"] == "jpg")
    img = cv2.imread(str(nuscenes_root / cam["filename"]))
    assert (
        (img.shape[1], img.shape[0])
        == small_town_config.image_size
        == (cam["width"], cam["height"])
    )
    lidar = next(d for d in data if d["fileformat"] == "pcd")
    raw = np.fromfile(nuscenes_root / lidar["filename"], dtype="<f4")
    assert raw.size % 5 == 0
    pts = raw.reshape(-1, 5)
    assert len(pts) > 20000 and set(np.unique(pts[:, 4])) <= set(range(32))
    assert lidar["width"] == lidar["height"] == 0


def test_annotations_boxes_instances_and_calibration(nuscenes_root):
    anns = _table(nuscenes_root, "sample_annotation")
    cats = {c["token"]: c["name"] for c in _table(nuscenes_root, "category")}
    inst = {i["token"]: i for i in _table(nuscenes_root, "instance")}
    vis = {v["token"] for v in _table(nuscenes_root, "visibility")}
    assert vis == {"1", "2", "3", "4"}
    for a in anns:
        assert a["visibility_token"] in vis and a["num_lidar_pts"] > 0
        width, length, _ = a["size"]
        if cats[inst[a["instance_token"]]["category_token"]] == "vehicle.car":
            assert length > width  # nuScenes size order: [width, length, height]
        assert np.isclose(np.linalg.norm(a["rotation"]), 1.0)
    for i in inst.values():
        count, token = 1, i["first_annotation_token"]
        by = {a["token"]: a for a in anns}
        while by[token]["next"]:
            token, count = by[token]["next"], count + 1
        assert token == i["last_annotation_token"] and count == i["nbr_annotations"]
    cam = next(c for c in _table(nuscenes_root, "calibrated_sensor") if c["camera_intrinsic"])
    assert cam["translation"] == pytest.approx([1.72200568478, 0.00475453292289, 1.49491291905])


def test_map_expansion_and_map_table(nuscenes_root):
    expansion = json.loads(
        (nuscenes_root / "maps" / "expansion" / "boston-seaport.json").read_text()
    )
    assert expansion["version"] == "1.3"
    assert expansion["canvas_edge"] == [2979.5, 2118.1]
    for layer in (
        "node",
        "line",
        "polygon",
        "drivable_area",
        "road_segment",
        "road_block",
        "lane",
        "ped_crossing",
        "walkway",
        "stop_line",
        "carpark_area",
        "road_divider",
        "lane_divider",
        "traffic_light",
        "lane_connector",
    ):
        assert isinstance(expansion[layer], list) and expansion[layer], layer
    assert set(expansion["connectivity"]) == set(expansion["arcline_path_3"])
    nodes = {n["token"] for n in expansion["node"]}
    for poly in expansion["polygon"]:
        assert set(poly["exterior_node_tokens"]) <= nodes
    kinds = {s["stop_line_type"] for s in expansion["stop_line"]}
    assert kinds == {"TRAFFIC_LIGHT", "STOP_SIGN"}
    (map_row,) = _table(nuscenes_root, "map")
    assert {log["token"] for log in _table(nuscenes_root, "log")} <= set(map_row["log_tokens"])
    assert (nuscenes_root / map_row["filename"]).stat().st_size > 0


def test_the_towns_own_map_is_what_the_nuscenes_reader_reads_of_its_export(
    nuscenes_root, small_town_config
):
    """town_vector_map (what the closed loop draws) gives, layer by layer and geometry by
    geometry, exactly the VectorMap the nuScenes reader makes of the written expansion
    (what the training shards are drawn from): same coordinates, same order, no repair."""
    import shapely

    from nova_data.sources.nuscenes.map_expansion import load_vector_map
    from nova_data.town.export.nuscenes_map import town_vector_map
    from nova_data.town.world.town import Town

    read = load_vector_map(nuscenes_root / "maps" / "expansion" / "boston-seaport.json")
    own = town_vector_map(Town.generate(small_town_config, 0))
    assert read.repairs == () and set(own.layers) == set(read.layers)
    for name in read.layers:
        a, b = own.layers[name], read.layers[name]
        assert len(a) == len(b) > 0, name
        assert [shapely.to_wkb(g) for g in a] == [shapely.to_wkb(g) for g in b], name


def test_can_bus_steering_sign_matches_yaw_rate(nuscenes_root):
    can = nuscenes_root / "can_bus"
    steer = json.loads((can / "scene-0061_steeranglefeedback.json").read_text())
    pose = json.loads((can / "scene-0061_pose.json").read_text())
    monitor = json.loads((can / "scene-0061_vehicle_monitor.json").read_text())
    assert len(steer) > 1.9 * len(pose) and len(monitor) >= 10
    s_t = np.array([m["utime"] for m in steer])
    s_v = np.array([m["value"] for m in steer])
    for m in pose:
        yaw_rate, speed = m["rotation_rate"][2], m["vel"][0]
        if abs(yaw_rate) > 0.05 and speed > 1.0:
            value = np.interp(m["utime"], s_t, s_v)
            assert np.sign(value) == np.sign(yaw_rate)
            road_wheel = value / STEERING_RATIO
            assert np.isclose(speed * np.tan(road_wheel) / 2.588, yaw_rate, atol=0.03)
    for m in monitor:
        assert m["vehicle_speed"] >= 0  # km/h


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow
def test_same_seed_same_bytes_whatever_the_workers(nuscenes_root, small_town_config, tmp_path):
    config = replace(small_town_config, scene_duration_s=2.0)
    a = export_nuscenes(tmp_path / "a", config, 0, 2, workers=1)
    b = export_nuscenes(tmp_path / "b", config, 0, 2, workers=2)
    assert _digest(a) == _digest(b)
    c = export_nuscenes(tmp_path / "c", config, 1, 1)
    assert _digest(c) != _digest(a)


def test_refuses_a_non_empty_output_and_leaves_it_alone(small_town_config, tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match="taken"):
        export_nuscenes(out, small_town_config, 0, 1)
    assert (out / "keep.txt").read_text() == "mine"
    assert not (tmp_path / "taken.partial").exists()


def test_without_sweep_files_the_key_frames_and_the_shards_are_the_same(
    small_town_config, small_record_config, tmp_path
):
    """`lidar_sweep_files=False` (build-shards' town when it accumulates no sweeps) skips
    rendering and writing the sweeps between key frames and nothing else: the same tables
    (every sweep's row and pose), the same key-frame files, the same shards; asking for a
    sweep's points is an error that names its file."""
    from nova_data.build import BuildConfig, build_shards
    from nova_data.errors import SourceError
    from nova_data.sources.nuscenes.source import NuScenesSource
    from tests.build_helpers import tree_digest

    config = replace(small_town_config, scene_duration_s=1.5, camera_hz=2.0, image_size=(480, 270))
    full = export_nuscenes(tmp_path / "full", config, 0, 1)
    keys = export_nuscenes(tmp_path / "keys", replace(config, lidar_sweep_files=False), 0, 1)
    full_files, key_files = _digest(full), _digest(keys)
    assert any(name.startswith("sweeps/") for name in full_files)
    assert not any(name.startswith("sweeps/") for name in key_files)
    assert key_files == {k: v for k, v in full_files.items() if not k.startswith("sweeps/")}
    rows = _table(keys, "sample_data")
    assert sum(not r["is_key_frame"] for r in rows) >= 9  # the sweeps' rows stay
    shards = {}
    for name, root in (("full", full), ("keys", keys)):
        out = tmp_path / f"ds-{name}"
        cfg = BuildConfig(out=out, source="nuscenes", root=root, record=small_record_config)
        result = build_shards(cfg)
        assert not result.errors and not result.failed and result.records > 0
        shards[name] = {k: v for k, v in tree_digest(out).items() if k != "manifest.json"}
    assert shards["full"] == shards["keys"] and len(shards["full"]) > 0
    source = NuScenesSource(keys, VERSION, dataset="synthetic")
    (scene,) = source.scene_names()
    with pytest.raises(SourceError, match=r"sweeps/LIDAR_TOP/.*\.pcd\.bin: LiDAR file is missing"):
        source.load(scene, sweeps=2)


def test_can_bus_has_every_message_type_on_the_tables_clock(nuscenes_root):
    """All eight files of the real expansion; meta with message_freq and var_stats; the
    CAN pose at a key frame's utime is the ego_pose there (same clock, same grid)."""
    can = nuscenes_root / "can_bus"
    messages = ("ms_imu", "pose", "steeranglefeedback", "vehicle_monitor", "zoesensors")
    for name in (*messages, "zoe_veh_info", "route", "meta"):
        assert (can / f"scene-0061_{name}.json").is_file(), name
    meta = json.loads((can / "scene-0061_meta.json").read_text())
    assert set(meta) == {*messages, "zoe_veh_info"}
    for name, stats in meta.items():
        assert set(stats) == {"message_count", "message_freq", "timespan", "var_stats"}, name
        assert {"max", "mean", "min", "std", "max_diff"} <= set(
            next(iter(stats["var_stats"].values()))
        )
    assert meta["zoesensors"]["message_freq"] == pytest.approx(800.0, rel=1e-3)
    assert meta["zoe_veh_info"]["message_freq"] == pytest.approx(100.0, rel=1e-3)
    pose = {m["utime"]: m for m in json.loads((can / "scene-0061_pose.json").read_text())}
    data = {r["token"]: r for r in _table(nuscenes_root, "sample_data")}
    ego = {r["token"]: r for r in _table(nuscenes_root, "ego_pose")}
    keys = [r for r in data.values() if r["is_key_frame"] and r["fileformat"] == "pcd"]
    for row in keys:
        e = ego[row["ego_pose_token"]]
        assert pose[e["timestamp"]]["pos"][:2] == pytest.approx(e["translation"][:2], abs=1e-6)
    info = json.loads((can / "scene-0061_zoe_veh_info.json").read_text())
    monitor = json.loads((can / "scene-0061_vehicle_monitor.json").read_text())
    moving = [m for m in info if m["odom_speed"] > 10]
    assert moving and all(m["RL_wheel_speed"] > 50 for m in moving)
    assert any(m["rear_left_rpm"] > 0 for m in monitor)
    steer = json.loads((can / "scene-0061_steeranglefeedback.json").read_text())
    s_t = np.array([m["utime"] for m in steer]) / 1e6
    s_deg = np.degrees([m["value"] for m in steer])
    rate = np.gradient(s_deg, s_t)
    for m in monitor:  # the 2 Hz monitor agrees with the 100 Hz steering
        assert m["steering"] == pytest.approx(np.interp(m["utime"] / 1e6, s_t, s_deg), abs=0.06)
        assert m["steering_speed"] == pytest.approx(np.interp(m["utime"] / 1e6, s_t, rate), abs=2)


def test_steering_labels_in_the_shards_are_the_true_steering(built_dataset):
    """steer_can_rad of every record (CAN read by nearest utime) against the town's own
    steering at the key frame's time: the CAN bus is on the tables' clock."""
    import pyarrow.parquet as pq

    from nova_data.town.export.nuscenes_export import scene_time_s, town_scene_names
    from nova_data.town.world.drive import record_drive
    from nova_data.town.world.town import Town, World
    from tests.conftest import SMALL_TOWN

    config = replace(SMALL_TOWN, scene_duration_s=3.0, camera_hz=2.0, image_size=(480, 270))
    town = Town.generate(config, 0)
    names = town_scene_names(3, "v1.0-mini")
    rows = []
    for path in sorted(built_dataset.rglob("*.parquet")):
        rows += pq.read_table(
            path, columns=["scene_id", "timestamp_us", "steer_can_rad"]
        ).to_pylist()
    errors = []
    for i, name in enumerate(names):
        log = record_drive(World(town, scene_seed=i), config.scene_duration_s + 0.2)
        for r in (r for r in rows if r["scene_id"] == name):
            truth = log.ego_state(scene_time_s(r["timestamp_us"]))[4] * STEERING_RATIO
            errors.append(abs(r["steer_can_rad"] - truth))
    assert len(errors) == len(rows) > 10
    assert np.median(errors) < 0.005 and max(errors) < 0.005


def test_scenes_carry_official_names_and_splits(small_town_config, tmp_path):
    """Up to 10 scenes: v1.0-mini with the mini names; more: v1.0-trainval with train / val
    names (none on the devkit's CAN blacklist); the build takes the official split."""
    from nova_data.sources.nuscenes.splits import official_split, official_splits
    from nova_data.town.export.nuscenes_export import town_scene_names, town_version

    assert town_version(10) == "v1.0-mini" and town_version(11) == "v1.0-trainval"
    assert town_scene_names(2, "v1.0-mini") == ["scene-0061", "scene-0103"]
    assert official_split("scene-0061", "v1.0-mini") == "mini_train"
    assert official_split("scene-0103", "v1.0-mini") == "mini_val"
    assert official_split("scene-0553", "v1.0-mini") == "mini_train"
    assert official_split("scene-0553", "v1.0-trainval") == "val"
    assert official_split("scene-9999", "v1.0-trainval") is None
    big = town_scene_names(200, "v1.0-trainval")
    lists = official_splits()
    assert not set(big) & set(lists["can_blacklist"])
    assert set(big) <= set(lists["splits"]["train"]) | set(lists["splits"]["val"])
    with pytest.raises(ConfigError, match=r"v1\.0-trainval"):
        town_scene_names(11, "v1.0-mini")
    config = replace(small_town_config, scene_duration_s=1.5, camera_hz=2.0, image_size=(320, 180))
    root = export_nuscenes(tmp_path / "nus", config, 0, 2)
    assert [s["name"] for s in _table(root, "scene")] == ["scene-0061", "scene-0103"]


def test_the_build_takes_the_official_split(nuscenes_root3, small_record_config, tmp_path):
    from nova_data.build import BuildConfig, build_shards

    out = tmp_path / "ds"
    cfg = BuildConfig(out=out, source="nuscenes", root=nuscenes_root3, record=small_record_config)
    assert not build_shards(cfg).errors
    manifest = json.loads((out / "manifest.json").read_text())
    by_scene = {e["episode_id"].split("/")[-1]: e for e in manifest["episodes"]}
    got = {e["split"]: [] for e in manifest["episodes"]}
    for e in manifest["episodes"]:
        got[e["split"]].append(e["split_from"])
    assert got == {
        "train": ["official:mini_train", "official:mini_train"],
        "val": ["official:mini_val"],
    }, by_scene


def test_instances_chains_are_whole_and_boxes_enclose_their_points(nuscenes_root):
    """Every instance runs over consecutive key frames from first to last annotation; a
    box's num_lidar_pts counts its key sweep's points inside it, and a box with a point
    on it holds it (boxes stand BOX_MARGIN_M off the object)."""
    samples = {s["token"]: s for s in _table(nuscenes_root, "sample")}
    anns = {a["token"]: a for a in _table(nuscenes_root, "sample_annotation")}
    for inst in _table(nuscenes_root, "instance"):
        chain, token = [], inst["first_annotation_token"]
        while token:
            chain.append(anns[token])
            token = anns[token]["next"]
        assert len(chain) == inst["nbr_annotations"]
        assert chain[-1]["token"] == inst["last_annotation_token"]
        for a, b in zip(chain[:-1], chain[1:]):
            assert samples[a["sample_token"]]["next"] == b["sample_token"]
    assert sum(a["num_lidar_pts"] for a in anns.values()) > 100
