"""What the official av2 package reads from an Argoverse 2 log, for the tests to hold our
readers to (run by the av2 venv's interpreter: ``python check_av2.py LOG_DIR SWEEP
QUERY_XY.npy OUT_DIR``).

Writes ``OUT_DIR/arrays.npz`` (poses, calibration, intrinsics, the sweep, its projection
into every ring camera, cuboids, the drivable-area raster's value at each query point,
and, for a log with images, the ring_front_center image av2 matches to each sweep)
and ``OUT_DIR/map.json`` (each lane segment's centreline, links and neighbours, the
crossings' and drivable areas' polygons).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from av2.datasets.sensor.av2_sensor_dataloader import AV2SensorDataLoader
from av2.datasets.sensor.constants import RingCameras
from av2.geometry.camera.pinhole_camera import PinholeCamera
from av2.map.map_api import ArgoverseStaticMap, DrivableAreaMapLayer
from av2.structures.cuboid import CuboidList
from av2.structures.sweep import Sweep
from av2.utils.io import read_city_SE3_ego, read_ego_SE3_sensor


def main() -> None:
    log_dir, sweep_path, query_path, out = (Path(a) for a in sys.argv[1:5])
    out.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    poses = read_city_SE3_ego(log_dir)
    stamps = sorted(poses)
    arrays["pose_ts"] = np.array(stamps, np.int64)
    arrays["pose_R"] = np.stack([poses[t].rotation for t in stamps])
    arrays["pose_t"] = np.stack([poses[t].translation for t in stamps])
    sensors = read_ego_SE3_sensor(log_dir)
    names = sorted(sensors)
    arrays["calib_names"] = np.array(names)
    arrays["calib_R"] = np.stack([sensors[n].rotation for n in names])
    arrays["calib_t"] = np.stack([sensors[n].translation for n in names])
    sweep = Sweep.from_feather(sweep_path)
    arrays["sweep_xyz"] = sweep.xyz
    arrays["sweep_intensity"] = sweep.intensity
    arrays["sweep_laser"] = sweep.laser_number
    arrays["sweep_offset"] = sweep.offset_ns
    cams = [c.value for c in RingCameras]
    arrays["cameras"] = np.array(cams)
    for cam in cams:
        pinhole = PinholeCamera.from_feather(log_dir, cam)
        arrays[f"K_{cam}"] = pinhole.intrinsics.K
        arrays[f"size_{cam}"] = np.array([pinhole.width_px, pinhole.height_px])
        uv, points_cam, valid = pinhole.project_ego_to_img(sweep.xyz, remove_nan=False)
        arrays[f"uv_{cam}"] = uv
        arrays[f"z_{cam}"] = points_cam[:, 2]
        arrays[f"valid_{cam}"] = valid
    cuboids = CuboidList.from_feather(log_dir / "annotations.feather")
    arrays["cuboid_ts"] = np.array([c.timestamp_ns for c in cuboids], np.int64)
    arrays["cuboid_R"] = np.stack([c.dst_SE3_object.rotation for c in cuboids])
    arrays["cuboid_t"] = np.stack([c.dst_SE3_object.translation for c in cuboids])
    arrays["cuboid_lwh"] = np.stack([[c.length_m, c.width_m, c.height_m] for c in cuboids])
    avm = ArgoverseStaticMap.from_json(next((log_dir / "map").glob("log_map_archive_*.json")))
    raster = DrivableAreaMapLayer.from_vector_data(avm.get_scenario_vector_drivable_areas())
    arrays["drivable_at_query"] = raster.get_raster_values_at_coords(
        np.load(query_path), fill_value=0
    )
    if (log_dir / "sensors" / "cameras" / "ring_front_center").is_dir():
        loader = AV2SensorDataLoader(log_dir.parent, log_dir.parent)
        sweeps = [int(p.stem) for p in sorted((log_dir / "sensors" / "lidar").glob("*.feather"))]
        arrays["sync_sweep_ns"] = np.array(sweeps, np.int64)
        matched = []
        for ts in sweeps:
            path = loader.get_closest_img_fpath(log_dir.name, "ring_front_center", ts)
            matched.append(-1 if path is None else int(path.stem))
        arrays["sync_image_ns"] = np.array(matched, np.int64)
    np.savez(out / "arrays.npz", **arrays)
    lanes = {}
    for lane_id, seg in avm.vector_lane_segments.items():
        lanes[str(lane_id)] = {
            "centerline": avm.get_lane_segment_centerline(lane_id).tolist(),
            "successors": [str(s) for s in seg.successors],
            "predecessors": [str(p) for p in seg.predecessors],
            "left": None if seg.left_neighbor_id is None else str(seg.left_neighbor_id),
            "right": None if seg.right_neighbor_id is None else str(seg.right_neighbor_id),
            "is_intersection": bool(seg.is_intersection),
        }
    crossings = {str(c.id): c.polygon[:, :2].tolist() for c in avm.get_scenario_ped_crossings()}
    areas = {str(a.id): a.xyz[:, :2].tolist() for a in avm.get_scenario_vector_drivable_areas()}
    doc = {"lanes": lanes, "crossings": crossings, "drivable_areas": areas}
    (out / "map.json").write_text(json.dumps(doc))


if __name__ == "__main__":
    main()
