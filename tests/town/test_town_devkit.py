"""Conformance: the official nuscenes-devkit loads the synthetic export.

The devkit runs in its own venv (tests/devkit_run.py): without it the tests skip with a
reason.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.devkit_run import run_devkit_script

pytestmark = pytest.mark.slow  # the official devkit in its own venv: `make test-fast` skips it


def _devkit_check(root: Path) -> dict:
    out = run_devkit_script("check_nuscenes.py", root, "v1.0-mini", "boston-seaport")
    return json.loads(out.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def devkit_report(nuscenes_root) -> dict:
    return _devkit_check(nuscenes_root)


@pytest.fixture(scope="module")
def surround_root(small_town_config, tmp_path_factory) -> Path:
    """A 2 s export with ``cameras="all"`` (six cameras at 480x270)."""
    from dataclasses import replace

    from nova_data.town.export.nuscenes_export import export_nuscenes

    config = replace(
        small_town_config,
        scene_duration_s=2.0,
        camera_hz=2.0,
        image_size=(480, 270),
        cameras="all",
    )
    return export_nuscenes(tmp_path_factory.mktemp("six") / "nuscenes", config, 0, 1)


@pytest.fixture(scope="module")
def surround_report(surround_root) -> dict:
    """The six-camera export as the devkit sees it."""
    return _devkit_check(surround_root)


def test_nuscenes_map_and_can_bus_load(devkit_report):
    r = devkit_report
    assert r["scenes"] == 1 and r["samples"] == 11 and r["annotations"] > 0
    assert r["can_pose"] > 0 and r["can_vehicle_monitor"] > 0 and r["can_steeranglefeedback"] > 0


def test_get_map_mask_sees_the_road_under_the_ego(devkit_report):
    r = devkit_report
    assert r["mask_shape"] == [6, 256, 256]
    assert r["ego_on_drivable"] == 1 and r["ego_on_lane"] == 1
    assert 0.05 < r["mask_fraction"]["drivable_area"] < 0.9
    assert r["mask_fraction"]["walkway"] > 0


def test_devkit_projected_box_points_fall_on_the_box(devkit_report):
    r = devkit_report
    assert r["projected_points"] > 1000
    assert r["box_points"] > 20, "no annotated box fully in CAM_FRONT"
    assert r["box_points_in_box_image"] > 0.98


def test_num_lidar_pts_is_the_devkits_points_in_box_count(devkit_report):
    r = devkit_report
    assert r["boxes"] > 20
    assert r["box_count_max_diff"] <= 1


def test_can_pose_at_every_key_frame_is_the_ego_pose(devkit_report):
    assert devkit_report["can_pose_max_m"] < 0.01
    assert devkit_report["can_pose_max_dt_us"] == 0


def test_every_can_message_type_reads(devkit_report):
    (counts,) = devkit_report["can_messages"].values()
    assert set(counts) == {
        "ms_imu",
        "pose",
        "steeranglefeedback",
        "vehicle_monitor",
        "zoesensors",
        "zoe_veh_info",
        "meta",
        "route",
    }
    assert all(n > 0 for n in counts.values()), counts
    assert devkit_report["can_meta_keys"] == [
        "message_count",
        "message_freq",
        "timespan",
        "var_stats",
    ]


def test_instance_chains_are_whole(devkit_report):
    assert devkit_report["instances"] > 0
    assert devkit_report["broken_instance_chains"] == 0


def test_get_next_roads_follows_every_lane(devkit_report):
    assert devkit_report["lanes"] > 10
    assert devkit_report["lanes_without_next_road"] == 0


def test_official_split_lists_are_the_devkits_and_select_the_export(devkit_report):
    from nova_data.sources.nuscenes.splits import official_split, official_splits

    devkit = devkit_report["official_splits"]
    ours = official_splits()["splits"]
    for name, scenes in ours.items():
        assert sorted(devkit[name]) == scenes, name
    scenes = list(devkit_report["can_messages"])
    assert scenes == ["scene-0061"]
    for name in scenes:  # the devkit's list holds each scene where the export puts it
        assert name in devkit[official_split(name, "v1.0-mini")]
    # The detection benchmark's loader selects the scene's 11 key frames by split name.
    assert devkit_report["load_gt_samples"] == {"mini_train": 11}


def test_lane_graph_and_can_route_apis_walk_the_export(devkit_report):
    r = devkit_report
    assert r["closest_lane"] and r["closest_lane_arclines"] > 0
    assert r["closest_lane_outgoing"] > 0 and r["outgoing_incoming_agree"]
    assert r["records_in_radius"]["lane"] > 0 and r["records_in_radius"]["road_segment"] > 0
    (pose_route,) = r["can_pose_and_route"]
    assert all(n > 0 for n in pose_route)


def test_six_cameras_load_and_project_with_the_devkit(surround_report, devkit_report):
    from nova_data.town.render.surround import CAMERA_CHANNELS

    cams = surround_report["cameras"]
    assert sorted(cams) == sorted(CAMERA_CHANNELS)
    for channel, cam in cams.items():
        assert cam["size"] == [480, 270], channel
        assert cam["projected_points"] > 500, channel
    assert cams["CAM_BACK"]["fx"] < 0.7 * cams["CAM_FRONT"]["fx"]  # the wide rear camera
    assert sum(cam["boxes"] for cam in cams.values()) > cams["CAM_FRONT"]["boxes"]
    assert list(devkit_report["cameras"]) == ["CAM_FRONT"]  # the default writes one
    assert surround_report["box_count_max_diff"] <= 1


def test_every_cameras_records_agree_with_the_devkits_sample_data(
    surround_root, surround_report, small_record_config, tmp_path
):
    """For each of the six cameras, a build with ``--camera`` gives records whose image
    time, camera_from_ego and intrinsics (after the resize) are the devkit's
    get_sample_data / calibrated_sensor for that key frame's sample_data."""
    import numpy as np
    import pyarrow.parquet as pq

    from nova_data.build import BuildConfig, build_shards
    from nova_data.geometry import SE3

    frames = surround_report["camera_frames"]
    assert len(frames) == 6
    for channel, by_time in frames.items():
        out = tmp_path / channel
        cfg = BuildConfig(
            out=out,
            source="nuscenes",
            root=surround_root,
            record=small_record_config,
            camera=channel,
        )
        assert not build_shards(cfg).errors
        cols = ["timestamp_us", "camera_timestamp_us", "camera_intrinsics", "camera_size_original"]
        rows = pq.read_table(sorted(out.rglob("*.parquet"))[0], columns=[*cols, "camera_from_ego"])
        rows = rows.to_pylist()
        assert len(rows) == len(by_time) > 0, channel
        dims = json.loads((out / "manifest.json").read_text())["dims"]
        for r in rows:
            want = by_time[str(r["timestamp_us"])]
            assert r["camera_timestamp_us"] == want["timestamp"], channel
            assert r["camera_size_original"] == want["size"], channel
            cam = SE3.from_quaternion(want["rotation"], want["translation"]).inverse()
            np.testing.assert_allclose(r["camera_from_ego"][:3], cam.translation, atol=1e-5)
            assert abs(abs(float(np.dot(r["camera_from_ego"][3:], cam.quaternion))) - 1) < 1e-6
            K, got = np.array(want["K"]), np.array(r["camera_intrinsics"]).reshape(3, 3)
            sx, sy = dims["image_width"] / want["size"][0], dims["image_height"] / want["size"][1]
            np.testing.assert_allclose(got[0, 0], K[0, 0] * sx, rtol=1e-5)
            np.testing.assert_allclose(got[1, 1], K[1, 1] * sy, rtol=1e-5)
            np.testing.assert_allclose(got[0, 2], (K[0, 2] + 0.5) * sx - 0.5, atol=1e-3)
            np.testing.assert_allclose(got[1, 2], (K[1, 2] + 0.5) * sy - 0.5, atol=1e-3)
