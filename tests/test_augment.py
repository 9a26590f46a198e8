"""Train-time augmentation: a flipped record is the mirrored scene in every modality;
draws are seeded by (seed, epoch, record id); photometric changes touch the camera only."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from nova_data import ShardDataset
from nova_data.errors import ConfigError
from nova_data.features.context import RationaleTokenizer, occupancy
from nova_data.features.goals import GoalTokenizer
from nova_data.reading.augment import Augment, AugmentConfig, mirror_record


@pytest.fixture(scope="module")
def records(built_dataset):
    ds = ShardDataset(built_dataset, transform=None)
    return [ds[i] for i in range(len(ds))]


def _with_rgb(rec):
    bgr = cv2.imdecode(np.frombuffer(rec["camera_jpeg"], np.uint8), cv2.IMREAD_COLOR)
    return {**rec, "camera_rgb": bgr[:, :, ::-1]}


def _ego_xy(east, north, pose7):
    _, _, _, w, x, y, z = pose7
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    c, s = math.cos(psi), math.sin(psi)
    return c * east + s * north, -s * east + c * north


def test_a_flipped_record_is_the_mirrored_scene(records, small_record_config):
    cfg = small_record_config
    busy = max(records, key=lambda r: len(r["agents"]))
    assert busy["agents"], "the town fixture has agents in view"
    for first, rec in ((True, busy), (False, records[len(records) // 2])):
        rec = _with_rgb(rec)
        m = mirror_record(rec, cfg.goal_k, cfg.rationale_k)
        assert np.array_equal(m["camera_rgb"], rec["camera_rgb"][:, ::-1])
        for name in ("depth_valid", "depth_tokens", "depth_coverage"):
            assert np.array_equal(m[name], np.asarray(rec[name])[..., ::-1]), name
        depth = cv2.imdecode(np.frombuffer(m["depth_u16"], np.uint8), cv2.IMREAD_UNCHANGED)
        want = cv2.imdecode(np.frombuffer(rec["depth_u16"], np.uint8), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(depth, want[:, ::-1])
        w = rec["camera_rgb"].shape[1]
        assert m["camera_intrinsics"][2] == pytest.approx(w - 1 - rec["camera_intrinsics"][2])
        # The map and occupancy grid mirrored exactly across y = 0: the agents' footprints
        # drawn from the mirrored agents are the mirrored footprint plane.
        drawn = occupancy(m["agents"], np.zeros((0, 3)), cfg.map)[0]
        mirrored = m["occupancy_bits"][0]
        assert not first or mirrored.sum() > 20  # footprints in the grid to compare
        assert (drawn != mirrored).sum() <= 0.02 * max(drawn.sum(), 1) + 4
        n = cfg.map.size_px
        assert np.array_equal(m["map_bits"][..., : n - 1], rec["map_bits"][..., n - 2 :: -1])
        assert not m["map_bits"][..., n - 1].any()
        # Agents, future, action: y, yaw, vy and steering negated.
        for a, b in zip(m["agents"], rec["agents"]):
            assert (a["x_m"], a["y_m"], a["yaw_rad"]) == (b["x_m"], -b["y_m"], -b["yaw_rad"])
        fut, ref = np.asarray(m["future_xyyaw"]), np.asarray(rec["future_xyyaw"])
        assert np.array_equal(fut[:, 0], ref[:, 0]) and np.array_equal(fut[:, 1:], -ref[:, 1:])
        assert m["steer_rad"] == -rec["steer_rad"]
        # The goal: mirrored in the ego frame, its prompt and ids written again.
        gx, gy = _ego_xy(rec["goal_east_m"], rec["goal_north_m"], rec["ego_pose"])
        mx, my = _ego_xy(m["goal_east_m"], m["goal_north_m"], rec["ego_pose"])
        assert (mx, my) == pytest.approx((gx, -gy), abs=1e-4)
        east, north, yaw = GoalTokenizer(cfg.goal_k).decode(m["goal_token_ids"])
        assert (east, north) == pytest.approx((m["goal_east_m"], m["goal_north_m"]), abs=0.26)
        assert yaw == pytest.approx(-rec["goal_yaw_deg"], abs=0.6)
        words = m["rationale"].split()
        assert ("left" in words) == ("right" in rec["rationale"].split())
        assert np.array_equal(
            m["rationale_token_ids"], RationaleTokenizer(cfg.rationale_k).encode(m["rationale"])
        )


def test_mirroring_twice_gives_the_record_back(records, small_record_config):
    rec = _with_rgb(records[3])
    twice = mirror_record(mirror_record(rec, 8, 16), 8, 16)
    for name in ("camera_rgb", "depth_tokens", "future_xyyaw", "goal_token_ids"):
        assert np.array_equal(twice[name], rec[name]), name
    assert twice["rationale"] == rec["rationale"] and twice["agents"] == rec["agents"]
    n = small_record_config.map.size_px
    assert np.array_equal(twice["map_bits"][..., : n - 1], rec["map_bits"][..., : n - 1])


def test_a_turning_rationale_swaps_its_side():
    rec = {"rationale": "keeping speed: road clear, turning left"}
    assert mirror_record(rec, 8, 16)["rationale"] == "keeping speed: road clear, turning right"


def test_draws_are_seeded_by_seed_epoch_and_record(built_dataset, records):
    cfg = AugmentConfig(flip_p=0.5, brightness=0.3, contrast=0.3, saturation=0.3, hue_deg=10,
                        jpeg_quality=(60, 95), seed=3)  # fmt: skip
    aug = Augment(cfg, goal_k=8, rationale_k=16)
    ds = ShardDataset(built_dataset, transform=aug)
    assert "ego_pose" in ds.columns and "rationale" in ds.columns  # what a flip needs
    first = [ds[i] for i in range(6)]
    again = [ds[i] for i in reversed(range(6))][::-1]  # another order, the same draws
    for a, b in zip(first, again):
        assert torch.equal(a["image"], b["image"]) and torch.equal(a["action"], b["action"])
    plain = ShardDataset(built_dataset)
    flipped = [not torch.equal(a["map"], plain[i]["map"]) for i, a in enumerate(first)]
    assert any(flipped) and not all(flipped)
    for i, a in enumerate(first):
        steer = float(plain[i]["action"][0])
        assert float(a["action"][0]) == pytest.approx(-steer if flipped[i] else steer)
        assert a["image"].shape == plain[i]["image"].shape
    aug.set_epoch(1)
    later = [ds[i] for i in range(6)]
    assert any(not torch.equal(a["image"], b["image"]) for a, b in zip(first, later))


def test_photometric_changes_touch_the_camera_only(built_dataset):
    aug = Augment(AugmentConfig(brightness=0.5, seed=1), goal_k=8, rationale_k=16)
    ds, plain = ShardDataset(built_dataset, transform=aug), ShardDataset(built_dataset)
    a, b = ds[2], plain[2]
    assert not torch.equal(a["image"], b["image"])
    for key in ("map", "occupancy", "depth_tokens", "goal_ids", "action", "future"):
        assert torch.equal(a[key], b[key]), key


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ConfigError, match=r"augment\.brightness"):
        AugmentConfig(brightness=-0.1)
    with pytest.raises(ConfigError, match="jpeg_quality"):
        AugmentConfig(jpeg_quality=(90, 10))
    with pytest.raises(ConfigError, match="camera_intrinsics needs the image's width"):
        mirror_record({"camera_intrinsics": np.eye(3).ravel()}, 8, 16)
