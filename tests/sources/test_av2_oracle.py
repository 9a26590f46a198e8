"""Our Argoverse 2 readers against the official av2 package: on real bytes, a log snippet
from argoverse/av2-api's own test data (tests/fixtures/av2, CC BY-NC-SA 4.0), and on a
log the town wrote (``synth --format av2``), each read by av2 0.3.6 in its own venv
(tests/av2/check_av2.py) and by nova_data.sources.av2. Poses, calibration, intrinsics,
the LiDAR sweep, its projection into the seven ring cameras, the cuboids, the map's lane
centrelines, links and crossings, and the drivable-area raster must agree; on the town's
log, so must the records build-shards makes of it (intrinsics, camera_from_ego, image
time, ego pose)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from nova_data.features.map_raster import MapRasterConfig, SceneTiles
from nova_data.geometry.camera import project_points
from nova_data.geometry.quaternion import yaw_from_rotation
from nova_data.map_elements import MAP_VECTOR_CLASSES
from nova_data.sources.av2.layout import AV2Log, find_logs
from nova_data.sources.av2.lidar import read_sweep
from nova_data.sources.av2.tables import (
    read_annotations,
    read_calibration,
    read_intrinsics,
    read_poses,
)
from nova_data.sources.av2.vector_map import read_vector_map
from tests.devkit_run import run_venv_script
from tests.paths import AV2_FIXTURE, AV2_SCRIPTS


@dataclass(frozen=True)
class Case:
    """One log read by both: what is known of it beforehand (None: not checked)."""

    log: AV2Log
    sweep_ns: int
    poses: int | None = None
    points: int | None = None
    cuboids: int | None = None
    lanes: int | None = None
    crossings: int | None = None


def _raster_query(pose, cfg: MapRasterConfig) -> np.ndarray:
    """(N * N, 2) city x, y of every pixel centre of the record's raster at ``pose``."""
    r, res, n = cfg.radius_m, cfg.resolution_m, cfg.size_px
    centre = r - (np.arange(n) + 1) * res
    fwd, left = np.meshgrid(centre, centre, indexing="ij")  # row: forward, col: left
    yaw = yaw_from_rotation(pose.rotation)
    c, s = math.cos(yaw), math.sin(yaw)
    x = pose.translation[0] + c * fwd - s * left
    y = pose.translation[1] + s * fwd + c * left
    return np.stack([x.ravel(), y.ravel()], axis=1)


@pytest.fixture(scope="module", params=["real", "town"])
def case(request) -> Case:
    if request.param == "real":
        log = find_logs(AV2_FIXTURE)[0]
        return Case(log, int(log.sweep_times_ns()[0]), 2706, 99229, 11364, 183, 11)
    log = find_logs(request.getfixturevalue("av2_root"))[0]
    return Case(log, int(log.sweep_times_ns()[10]))


@pytest.fixture(scope="module")
def oracle(case, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("av2")
    pose = read_poses(case.log.path / "city_SE3_egovehicle.feather").at(case.sweep_ns)
    np.save(tmp / "query.npy", _raster_query(pose, MapRasterConfig()))
    sweep = case.log.sweep_path(case.sweep_ns)
    run_venv_script(
        "NOVA_AV2_PYTHON",
        AV2_SCRIPTS / "check_av2.py",
        case.log.path,
        sweep,
        tmp / "query.npy",
        tmp,
    )
    arrays = dict(np.load(tmp / "arrays.npz"))
    return arrays, json.loads((tmp / "map.json").read_text())


def test_the_real_log_is_found_with_its_split_and_city():
    (log,) = find_logs(AV2_FIXTURE)
    assert (log.split, log.city) == ("val", "PIT")
    assert log.log_id == "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"


def test_poses_are_av2s(case, oracle):
    a, _ = oracle
    ours = read_poses(case.log.path / "city_SE3_egovehicle.feather")
    assert np.array_equal(ours.timestamps_ns, a["pose_ts"])
    assert len(a["pose_ts"]) == (case.poses or len(a["pose_ts"])) > 100
    np.testing.assert_allclose(ours.rotations, a["pose_R"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ours.translations, a["pose_t"])


def test_calibration_and_intrinsics_are_av2s(case, oracle):
    a, _ = oracle
    ours = read_calibration(case.log.path / "calibration" / "egovehicle_SE3_sensor.feather")
    assert sorted(ours) == a["calib_names"].tolist() and len(ours) == 11
    for k, name in enumerate(a["calib_names"]):
        np.testing.assert_allclose(ours[name].rotation, a["calib_R"][k], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ours[name].translation, a["calib_t"][k])
    intrinsics = read_intrinsics(case.log.path / "calibration" / "intrinsics.feather")
    for cam in a["cameras"]:
        np.testing.assert_array_equal(intrinsics[cam].matrix, a[f"K_{cam}"])
        assert [intrinsics[cam].width_px, intrinsics[cam].height_px] == a[f"size_{cam}"].tolist()


def test_the_sweep_is_av2s_point_for_point(case, oracle):
    a, _ = oracle
    sweep = read_sweep(case.log.sweep_path(case.sweep_ns))
    assert sweep.xyz.shape == (case.points or len(sweep.xyz), 3) and len(sweep.xyz) > 10000
    assert sweep.xyz.dtype == np.float64
    np.testing.assert_array_equal(sweep.xyz, a["sweep_xyz"])
    np.testing.assert_array_equal(sweep.intensity, a["sweep_intensity"])
    np.testing.assert_array_equal(sweep.laser_number, a["sweep_laser"])
    np.testing.assert_array_equal(sweep.offset_ns, a["sweep_offset"])


def test_the_sweep_projects_into_every_ring_camera_as_pinholecamera_does(case, oracle):
    a, _ = oracle
    sweep = read_sweep(case.log.sweep_path(case.sweep_ns))
    calib = read_calibration(case.log.path / "calibration" / "egovehicle_SE3_sensor.feather")
    intrinsics = read_intrinsics(case.log.path / "calibration" / "intrinsics.feather")
    for cam in a["cameras"]:
        k = intrinsics[cam]
        points_cam = calib[cam].inverse().apply(sweep.xyz)
        ours = project_points(points_cam, k.matrix, k.width_px, k.height_px)
        np.testing.assert_allclose(ours.depth_m, a[f"z_{cam}"], rtol=0, atol=1e-9)
        front = ours.depth_m > 1.0
        np.testing.assert_allclose(ours.uv[front], a[f"uv_{cam}"][front], rtol=0, atol=1e-6)
        # av2 keeps 0 <= u < w - 1 and z > 0; we keep the pixels' cover, -0.5 <= u < w - 0.5,
        # and z > 1 m: away from those edges the two sets are the same points.
        u, v = ours.uv[:, 0], ours.uv[:, 1]
        inner = front & (u >= 1) & (u < k.width_px - 2) & (v >= 1) & (v < k.height_px - 2)
        assert np.array_equal(ours.valid[inner], a[f"valid_{cam}"][inner])
        assert a[f"valid_{cam}"][inner].all() and inner.sum() > 200, cam


def test_cuboids_are_av2s(case, oracle):
    a, _ = oracle
    ours = read_annotations(case.log.path / "annotations.feather")
    assert np.array_equal(ours.timestamps_ns, a["cuboid_ts"])
    assert len(a["cuboid_ts"]) == (case.cuboids or len(a["cuboid_ts"])) > 0
    np.testing.assert_allclose(ours.rotations, a["cuboid_R"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ours.centres, a["cuboid_t"])
    np.testing.assert_array_equal(ours.sizes, a["cuboid_lwh"])
    assert len(ours.at(case.sweep_ns)) > 0


def test_lane_centrelines_links_and_crossings_are_the_map_apis(case, oracle):
    _, m = oracle
    vmap = read_vector_map(case.log.map_path, case.log.city)
    el = vmap.elements
    lane = MAP_VECTOR_CLASSES.index("lane_centerline")
    rows = {el.ids[i]: i for i in np.flatnonzero(el.kinds == lane)}
    assert set(rows) == set(m["lanes"]) and len(rows) == (case.lanes or len(rows)) > 10
    dropped = 0
    for lane_id, want in m["lanes"].items():
        i = rows[lane_id]
        np.testing.assert_allclose(
            el.polyline(i), np.array(want["centerline"])[:, :2], rtol=0, atol=1e-9
        )
        present = [s for s in want["successors"] if s in rows]
        assert sorted(el.ids[j] for j in el.successors(i)) == sorted(present)
        present = [p for p in want["predecessors"] if p in rows]
        assert sorted(el.ids[j] for j in el.predecessors(i)) == sorted(present)
        assert bool(el.junction[i]) == want["is_intersection"]
        for side, ours in (("left", el.left[i]), ("right", el.right[i])):
            theirs = want[side] if want[side] in rows else None
            if ours >= 0:
                assert el.ids[ours] == theirs
            elif theirs is not None:  # listed by AV2, kept out as running the other way
                a, b = el.polyline(i), el.polyline(rows[theirs])
                assert np.dot(a[-1] - a[0], b[-1] - b[0]) <= 0
                dropped += 1
    assert dropped > 0  # the snippet has neighbours the other way, and they were seen
    crossing = MAP_VECTOR_CLASSES.index("ped_crossing")
    got = {el.ids[i]: el.polyline(i) for i in np.flatnonzero(el.kinds == crossing)}
    assert set(got) == set(m["crossings"]) and len(got) == (case.crossings or len(got)) > 0
    for cid, ring in m["crossings"].items():
        np.testing.assert_array_equal(got[cid], np.array(ring))
    areas = {f"area:{k}": v for k, v in m["drivable_areas"].items()}
    boundary = MAP_VECTOR_CLASSES.index("road_boundary")
    got = {el.ids[i]: el.polyline(i) for i in np.flatnonzero(el.kinds == boundary)}
    assert set(got) == set(areas)
    for key, ring in areas.items():  # av2 gives the outline closed, as we store it
        np.testing.assert_array_equal(got[key], np.array(ring))


def test_the_drivable_area_raster_agrees_with_av2s(case, oracle):
    a, _ = oracle
    cfg = MapRasterConfig()
    vmap = read_vector_map(case.log.map_path, case.log.city)
    pose = read_poses(case.log.path / "city_SE3_egovehicle.feather").at(case.sweep_ns)
    xy = pose.translation[None, :2]
    tile = SceneTiles(vmap, xy, cfg, pad_m=40.0).tile(*xy[0], yaw_from_rotation(pose.rotation))
    ours = tile[cfg.layers.index("drivable_area")]
    theirs = a["drivable_at_query"].reshape(ours.shape).astype(bool)
    iou = (ours & theirs).sum() / (ours | theirs).sum()
    assert theirs.mean() > 0.2  # the ego is on a road: much of the tile is drivable
    # Measured 0.990 (real), 0.98x (town): av2 rounds the outlines to 0.1 m, we draw at 0.195 m.
    assert iou >= 0.98, iou
