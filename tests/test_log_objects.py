"""Typed log objects: construction checks and the vector map's spatial index."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

from nova_data.errors import SourceError
from nova_data.geometry import SE3
from nova_data.log_objects import (
    AgentBox,
    CameraFrame,
    Deferred,
    EgoPose,
    LidarSweep,
    PoseTrack,
    Scene,
    VectorMap,
)

POSE = EgoPose(1_000_000, SE3.identity())


def test_lidar_sweep_checks_shape_and_freezes():
    points = np.zeros((10, 5), dtype=np.float32)
    sweep = LidarSweep("LIDAR_TOP", 1_000_000, points, SE3.identity(), POSE)
    assert sweep.points.dtype == np.float32
    with pytest.raises(ValueError):
        sweep.points[0, 0] = 1.0
    points[0, 0] = 7.0  # the sweep holds its own copy
    assert sweep.points[0, 0] == 0.0
    with pytest.raises(
        SourceError, match=r"LidarSweep\(LIDAR_TOP a\.pcd\.bin\)\.points: expected at least 3"
    ):
        LidarSweep("LIDAR_TOP", 1, np.zeros((4, 2)), SE3.identity(), POSE, Path("a.pcd.bin"))
    with pytest.raises(SourceError, match="contains NaN"):
        LidarSweep("LIDAR_TOP", 1, np.full((4, 3), np.nan), SE3.identity(), POSE)


def test_deferred_payloads_are_read_and_checked_on_each_use():
    reads = []

    def read():
        reads.append(1)
        return np.ones((6, 4)) if len(reads) == 1 else np.ones((6, 2))

    sweep = LidarSweep("TOP", 1, Deferred(read, "seg frame 1"), SE3.identity(), POSE)
    assert not reads  # nothing is read at construction
    first = sweep.load_points()
    assert first.shape == (6, 4) and first.dtype == np.float32 and not first.flags.writeable
    with pytest.raises(SourceError, match=r"LidarSweep\(TOP 1\)\.points: expected at least 3"):
        sweep.load_points()  # read again (never cached) and checked again
    assert len(reads) == 2
    k = np.diag([1000.0, 1000.0, 1.0])
    cam = CameraFrame(
        "FRONT", 1, k, 16, 9, SE3.identity(), POSE, image_jpeg=Deferred(lambda: b"jpeg", "x")
    )
    assert cam.load_jpeg() == b"jpeg"
    eager = CameraFrame("FRONT", 1, k, 16, 9, SE3.identity(), POSE, image_jpeg=b"raw")
    assert eager.load_jpeg() == b"raw"


def test_camera_frame_needs_exactly_one_image_source():
    k = np.diag([1000.0, 1000.0, 1.0])
    with pytest.raises(SourceError, match="exactly one of image_path, image_rgb, image_jpeg"):
        CameraFrame("CAM_FRONT", 1, k, 16, 9, SE3.identity(), POSE, token="tok9")
    with pytest.raises(SourceError, match="exactly one of"):
        CameraFrame(
            "CAM_FRONT",
            1,
            k,
            16,
            9,
            SE3.identity(),
            POSE,
            image_path=Path("x.jpg"),
            image_jpeg=b"x",
        )
    with pytest.raises(SourceError, match=r"distortion: expected shape \(5\)"):
        CameraFrame(
            "CAM_FRONT", 1, k, 16, 9, SE3.identity(), POSE, image_jpeg=b"x", distortion=np.zeros(4)
        )
    with pytest.raises(SourceError, match=r"tok9\)\.image_rgb: expected shape \(9, 16, 3\)"):
        CameraFrame(
            "CAM_FRONT",
            1,
            k,
            16,
            9,
            SE3.identity(),
            POSE,
            image_rgb=np.zeros((9, 15, 3)),
            token="tok9",
        )
    cam = CameraFrame("CAM_FRONT", 1, k, 16, 9, SE3.identity(), POSE, image_path=Path("x.jpg"))
    assert cam.intrinsics.shape == (3, 3)


def test_agent_box_rejects_bad_sizes():
    with pytest.raises(SourceError, match=r"AgentBox\(inst1\)\.size_lwh: sizes must be positive"):
        AgentBox("inst1", "vehicle.car", np.zeros(3), np.array([4.0, 0.0, 1.5]), 0.0)
    with pytest.raises(SourceError, match=r"center_world: expected shape \(3\)"):
        AgentBox("inst1", "vehicle.car", np.zeros(2), np.ones(3), 0.0)


def test_pose_track_must_increase():
    with pytest.raises(SourceError, match="not strictly increasing"):
        PoseTrack(np.array([1, 1]), np.zeros((2, 3)), np.zeros(2))


def test_ego_pose_rejects_float_time():
    with pytest.raises(SourceError, match="timestamp_us: expected an integer"):
        EgoPose(1.5, SE3.identity())  # type: ignore[arg-type]


def test_vector_map_query_uses_bounds():
    lanes = (shapely.box(0, 0, 10, 3), shapely.box(100, 100, 110, 103))
    vmap = VectorMap("boston-seaport", {"lane": lanes, "stop_line": ()})
    assert vmap.query("lane", (-5, -5, 5, 5)) == (lanes[0],)
    assert vmap.query("lane", (50, 50, 60, 60)) == ()
    assert vmap.query("stop_line", (0, 0, 1, 1)) == ()
    with pytest.raises(SourceError, match="no layer 'walkway'"):
        vmap.query("walkway", (0, 0, 1, 1))


def test_scene_rejects_bad_wheelbase():
    track = PoseTrack(np.array([1]), np.zeros((1, 3)), np.zeros(1))
    with pytest.raises(SourceError, match=r"Scene\(scene-0001\): wheelbase_m"):
        Scene("nuscenes", "log", "scene-0001", "boston-seaport", (), track, None, 0.0, (4, 2, 1))
