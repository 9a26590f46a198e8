"""Feature stages: records validate; map, projection, goals, steering and depth are right."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nova_data.contract import load_contract, validate_record
from nova_data.features.depth import (
    lidar_in_camera,
)
from nova_data.features.goals import GoalConfig, GoalTokenizer, goal_prompt, next_goal
from nova_data.features.map_raster import MapRasterConfig, SceneRaster, rasterize_vector
from nova_data.log_objects import VectorMap
from nova_data.records import RecordConfig, scene_records
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.town.export.can_bus import STEERING_RATIO
from tests.devkit_run import run_devkit_script

AREA_LAYERS = ("drivable_area", "lane", "ped_crossing", "walkway", "stop_line", "carpark_area")


@pytest.fixture(scope="module")
def scene(nuscenes_root):
    return NuScenesSource(nuscenes_root, "v1.0-mini").load("scene-0061")


@pytest.fixture(scope="module")
def records(scene):
    return scene_records(scene, RecordConfig(), split="train")


def _iou(a, b) -> float:
    union = (a | b).sum()
    return float((a & b).sum() / union) if union else 1.0


def test_every_key_frame_yields_a_valid_record(scene, records):
    contract = load_contract(RecordConfig().contract_version)
    assert len(records) == len(scene.frames)
    for r in records:
        assert validate_record(r, contract, RecordConfig().dims) == []
    assert records[0]["is_first"] and records[-1]["is_last"]
    assert records[1]["prev_record_id"] == records[0]["record_id"]
    assert all(r["map_available"] for r in records)


def test_fast_map_tile_matches_the_vector_oracle(scene):
    cfg = MapRasterConfig()
    xy = scene.ego_track.xyz_m[:, :2]
    pad = 40.0
    raster = SceneRaster(scene.vector_map, (*(xy.min(0) - pad), *(xy.max(0) + pad)), cfg)
    for f in scene.frames[::3]:
        p = f.ego_pose.world_from_ego
        fast = raster.tile(p.translation[0], p.translation[1], p.yaw_rad)
        slow = rasterize_vector(
            scene.vector_map, p.translation[0], p.translation[1], p.yaw_rad, cfg
        )
        for k, name in enumerate(cfg.layers):
            if name in ("drivable_area", "lane", "walkway"):
                assert _iou(fast[k], slow[k]) > 0.97, name


def test_map_tile_orientation_row0_ahead_col0_left():
    import shapely

    # A 2 m square 10 m ahead and 5 m to the left of an ego at (100, 200) facing north.
    box = shapely.box(95 - 1, 210 - 1, 95 + 1, 210 + 1)
    vmap = VectorMap("x", {"drivable_area": (box,)})
    tile = rasterize_vector(
        vmap, 100.0, 200.0, math.pi / 2, MapRasterConfig(layers=("drivable_area",))
    )[0]
    rows, cols = np.nonzero(tile)
    res = 50.0 / 256
    assert 25 - (rows.mean() + 1) * res == pytest.approx(10.0, abs=0.2)  # forward
    assert 25 - (cols.mean() + 1) * res == pytest.approx(5.0, abs=0.2)  # left


@pytest.fixture(scope="module")
def devkit_features(nuscenes_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("devkit")
    run_devkit_script("devkit_features.py", nuscenes_root, "v1.0-mini", "boston-seaport", out)
    return [np.load(p) for p in sorted(out.glob("sample_*.npz"))]


def test_map_raster_agrees_with_devkit_get_map_mask(scene, devkit_features):
    assert devkit_features
    for ref in devkit_features:
        x, y, yaw = ref["pose"]
        for i, name in enumerate(ref["layers"]):
            ours = rasterize_vector(
                VectorMap("x", {name: scene.vector_map.layers[name]}),
                x,
                y,
                yaw,
                MapRasterConfig(layers=(name,)),
            )[0]
            theirs = ref["mask"][i][::-1, ::-1].T.astype(bool)  # devkit grid -> heading-up
            if theirs.sum() or ours.sum():
                assert _iou(ours, theirs) >= 0.95, name


def test_lidar_projection_agrees_with_devkit_within_005_px(scene, devkit_features):
    for k, ref in enumerate(devkit_features):
        f = scene.frames[k]
        cam = f.camera
        pc = lidar_in_camera(
            f.lidar.points,
            f.lidar.ego_from_lidar,
            f.lidar.ego_pose.world_from_ego,
            cam.ego_pose.world_from_ego,
            cam.ego_from_camera,
        )
        z = pc[:, 2]
        uv = (
            pc[:, :2] / z[:, None] @ np.diag([cam.intrinsics[0, 0], cam.intrinsics[1, 1]])
            + cam.intrinsics[:2, 2]
        )
        keep = (
            (z > 1.0)
            & (uv[:, 0] > 1)
            & (uv[:, 0] < cam.width_px - 1)
            & (uv[:, 1] > 1)
            & (uv[:, 1] < cam.height_px - 1)
        )
        assert keep.sum() == ref["uv"].shape[1]
        assert np.abs(uv[keep].T - ref["uv"]).max() < 0.05


def test_goal_prompt_round_trips_through_the_tokenizer(records):
    tok = GoalTokenizer(8)
    for r in records:
        ids = r["goal_token_ids"]
        assert ids.shape == (8,) and ids[0] == 1
        east, north, yaw = tok.decode(ids)
        assert abs(east - r["goal_east_m"]) <= 0.3 and abs(north - r["goal_north_m"]) <= 0.3
        assert abs((yaw - r["goal_yaw_deg"] + 180.0) % 360.0 - 180.0) <= 1.0
    assert goal_prompt(-0.04, 3.26, -179.6) == "<goal> east=0.0m, north=3.3m, yaw=180° </goal>"
    with pytest.raises(ValueError):
        tok.encode("go north")


def test_next_goal_is_a_waypoint_ahead_with_ccw_yaw():
    path = np.stack([np.zeros(101), np.linspace(0, 100, 101)], 1)  # straight north
    east, north, yaw = next_goal(
        path, 0.0, (0.0, 0.0), 0.0, GoalConfig(spacing_m=5, lookahead_m=10)
    )
    assert (east, north) == pytest.approx((0.0, 10.0)) and yaw == pytest.approx(90.0)
    *_, yaw_end = next_goal(path, 99.0, (0.0, 99.0), math.pi / 2, GoalConfig())
    assert yaw_end == pytest.approx(0.0, abs=1e-6)


def test_path_steering_matches_the_expert_steering(nuscenes_root, records):
    steer = json.loads(
        (nuscenes_root / "can_bus" / "scene-0061_steeranglefeedback.json").read_text()
    )
    t = np.array([m["utime"] for m in steer])
    truth = np.array([m["value"] for m in steer]) / STEERING_RATIO
    errors = [abs(float(r["steer_rad"]) - np.interp(r["timestamp_us"], t, truth)) for r in records]
    assert np.median(errors) < 0.02


def test_depth_completion_on_held_out_points_is_bounded_by_exact_depth():
    from nova_data.town.render.depth_eval import completion_quality

    q = completion_quality()
    assert q["held-out points scored"] > 200
    assert q["median abs error m"] < 0.1 and q["within 5 % (%)"] > 90
    assert q["vs exact depth: median rel error %"] < 3 and q["vs exact depth: within 5 % (%)"] > 70
    assert q["covered but sky %"] < 1  # completion never invents depth in the sky
    assert 0 < q["mean patch coverage %"] < 100


def test_a_line_that_leaves_and_reenters_the_tile_is_drawn():
    import shapely

    # A U that goes 40 m ahead (out of the 25 m tile) and comes back: clipping gives two parts.
    line = shapely.LineString([(-5, 0), (-5, 40), (5, 40), (5, 0)])
    vmap = VectorMap("x", {"road_divider": (line,)})
    tile = rasterize_vector(vmap, 0.0, 0.0, math.pi / 2, MapRasterConfig(layers=("divider",)))[0]
    cols = np.nonzero(tile[60])[0]  # the row 13 m ahead: both legs of the U cross it
    assert len(cols) >= 2 and cols.max() - cols.min() > 40


def test_hugging_face_tokenizer_json_is_padded_or_truncated_to_k(tmp_path):
    from tokenizers import Tokenizer, models, pre_tokenizers

    from nova_data.features.goals import HuggingFaceGoalTokenizer

    words = ["<pad>", "<unk>", "<goal>", "</goal>", "east", "north", "yaw", "=", "m", ",", "°"]
    tok = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    path = tmp_path / "tokenizer.json"
    tok.save(str(path))
    prompt = goal_prompt(1.0, 2.0, 3.0)
    ids = HuggingFaceGoalTokenizer(path, k=4).encode(prompt)
    assert ids.shape == (4,) and ids[0] == 2
    ids = HuggingFaceGoalTokenizer(path, k=32).encode(prompt)
    assert ids.shape == (32,) and ids[-1] == 0


def test_sweeps_are_accumulated_motion_compensated(nuscenes_root, small_town_config):
    from nova_data.town.world.town import Town

    src = NuScenesSource(nuscenes_root, "v1.0-mini")
    key_only = src.load("scene-0061").frames[4]
    frame = src.load("scene-0061", sweeps=4).frames[4]
    assert len(frame.lidar.points) > 4 * len(key_only.lidar.points)
    world_from_lidar = frame.lidar.ego_pose.world_from_ego @ frame.lidar.ego_from_lidar
    world = world_from_lidar.apply(frame.lidar.points[:, :3].astype(np.float64))
    high = world[world[:, 2] > 3.0]  # above every car: only buildings are that tall
    assert len(high) > 1000
    buildings = Town.generate(small_town_config, 0).layout.buildings
    inside = np.zeros(len(high), bool)
    for b in buildings:
        c, s = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
        d = high - np.array(b.center)
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
        inside |= np.all(np.abs(local) <= np.array(b.size_lwh) / 2 + 0.05, axis=1)
    assert inside.mean() > 0.999  # a pose error of a few cm would throw points off the walls


def test_past_speeds_look_back_from_the_frame_and_hold_the_first_sample():
    from nova_data.features.motion import MotionConfig, past_speeds

    t = np.arange(0.0, 6.01, 0.1)
    v = np.where(t < 2.0, 5.0, 0.0)  # drives at 5 m/s, stops at 2 s
    cfg = MotionConfig(past_steps=4, past_dt_s=0.5)
    past = past_speeds(t, v, 3.0, cfg)  # looks at 2.5, 2.0, 1.5, 1.0 s
    assert past.dtype == np.float32 and past.shape == (4,)
    np.testing.assert_allclose(past, [0.0, 0.0, 5.0, 5.0])
    # Before the first sample: its speed, not zeros (which would read as stopped).
    np.testing.assert_allclose(past_speeds(t, v, 0.6, cfg), [5.0, 5.0, 5.0, 5.0])


def test_records_past_speeds_are_the_earlier_frames_speeds(records):
    """past_speed_mps[0] at t is the speed at t - 0.5 s: at the nuScenes key-frame rate
    (2 Hz) that is the previous record's speed_mps, from the same ego track."""
    by_time = sorted(records, key=lambda r: r["timestamp_us"])
    checked = 0
    for prev, cur in zip(by_time, by_time[1:]):
        dt = (cur["timestamp_us"] - prev["timestamp_us"]) / 1e6
        assert cur["past_speed_mps"].shape == (10,)
        if abs(dt - 0.5) < 0.02:
            assert float(cur["past_speed_mps"][0]) == pytest.approx(
                float(prev["speed_mps"]), abs=0.1
            )
            checked += 1
    assert checked >= len(records) // 2
