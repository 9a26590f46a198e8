"""The Argoverse 2 readers on broken input: each error names the file and what is wrong
(a missing or mistyped column, a value that is not finite, two poses at one time, a
sweep not named by its time, a map archive that does not parse, a root with no log); and
on well-formed generated files, the lane centreline rule and the neighbours' direction."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pytest

from nova_data.errors import SourceError
from nova_data.map_elements import MAP_VECTOR_CLASSES
from nova_data.sources.av2.layout import find_logs
from nova_data.sources.av2.lidar import read_sweep
from nova_data.sources.av2.tables import read_calibration, read_poses
from nova_data.sources.av2.vector_map import lane_centerline, read_vector_map
from tests.paths import AV2_FIXTURE

LOG_ID = "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"


def _poses(path, stamps, qw=1.0):
    n = len(stamps)
    table = {"timestamp_ns": pa.array(stamps, pa.int64())}
    for k, v in (("qw", qw), ("qx", 0.0), ("qy", 0.0), ("qz", 0.0)):
        table[k] = pa.array([v] * n, pa.float64())
    for k in ("tx_m", "ty_m", "tz_m"):
        table[k] = pa.array([1.0] * n, pa.float64())
    feather.write_feather(pa.table(table), path)


def test_pose_tables_that_do_not_fit_are_refused_by_file_and_value(tmp_path):
    path = tmp_path / "city_SE3_egovehicle.feather"
    _poses(path, [1, 3, 2])
    with pytest.raises(SourceError, match=r"poses out of time order: row 2 at 2 ns"):
        read_poses(path)
    _poses(path, [1, 2, 2])
    with pytest.raises(SourceError, match=r"city_SE3_egovehicle.feather: two poses at 2 ns"):
        read_poses(path)
    _poses(path, [1, 2], qw=float("nan"))
    with pytest.raises(SourceError, match=r"column 'qw' row 0 is not finite"):
        read_poses(path)
    feather.write_feather(pa.table({"timestamp_ns": pa.array([1], pa.int64())}), path)
    with pytest.raises(SourceError, match=r"city_SE3_egovehicle.feather: no column 'qw'"):
        read_poses(path)
    table = pa.table({"timestamp_ns": pa.array([1.0]), "qw": pa.array([1.0])})
    feather.write_feather(table, path)
    with pytest.raises(SourceError, match=r"column 'timestamp_ns' is double, not int64"):
        read_poses(path)
    path.write_bytes(b"not feather")
    with pytest.raises(SourceError, match=r"city_SE3_egovehicle.feather: not a readable Feather"):
        read_poses(path)
    _poses(path, [5])
    with pytest.raises(SourceError, match=r"no ego pose at 6 ns"):
        read_poses(path).at(6)


def test_a_sensor_listed_twice_is_refused(tmp_path):
    src = AV2_FIXTURE / "sensor" / "val" / LOG_ID / "calibration" / "egovehicle_SE3_sensor.feather"
    table = feather.read_table(src)
    path = tmp_path / "egovehicle_SE3_sensor.feather"
    feather.write_feather(pa.concat_tables([table, table.slice(0, 1)]), path)
    with pytest.raises(SourceError, match="a sensor is listed twice"):
        read_calibration(path)


def test_a_sweep_must_be_named_by_its_time_and_have_its_columns(tmp_path):
    table = pa.table(
        {
            "x": pa.array(np.array([1.0], np.float16)),
            "y": pa.array(np.array([2.0], np.float16)),
            "z": pa.array(np.array([3.0], np.float16)),
            "intensity": pa.array([7], pa.uint8()),
            "laser_number": pa.array([40], pa.uint8()),
            "offset_ns": pa.array([5], pa.int32()),
        }
    )
    good = tmp_path / "123.feather"
    feather.write_feather(table, good)
    sweep = read_sweep(good)
    assert sweep.timestamp_ns == 123 and sweep.xyz.tolist() == [[1.0, 2.0, 3.0]]
    bad = tmp_path / "sweep.feather"
    feather.write_feather(table, bad)
    with pytest.raises(SourceError, match=r"sweep\.feather: a sweep is named by its nanosecond"):
        read_sweep(bad)
    feather.write_feather(table.set_column(4, "laser_number", pa.array([64], pa.uint8())), good)
    with pytest.raises(SourceError, match=r"123\.feather: a laser_number above 63"):
        read_sweep(good)


def _lane(lane_id, left, right, *, left_n=None, right_n=None, succ=(), junction=False):
    def pts(xs):
        return [{"x": x, "y": y, "z": 0.0} for x, y in xs]

    return {
        "id": lane_id,
        "is_intersection": junction,
        "lane_type": "VEHICLE",
        "left_lane_boundary": pts(left),
        "right_lane_boundary": pts(right),
        "left_lane_mark_type": "DASHED_WHITE",
        "right_lane_mark_type": "SOLID_YELLOW",
        "successors": list(succ),
        "predecessors": [],
        "left_neighbor_id": left_n,
        "right_neighbor_id": right_n,
    }


def test_centrelines_neighbours_and_dividers_of_a_generated_map(tmp_path):
    # Lane 1 runs +x; lane 2 beside it runs +x too; lane 3 on the other side runs -x.
    lanes = {
        "1": _lane(1, [(0, 3.5), (5, 3.5), (20, 3.5)], [(0, 0), (20, 0)], left_n=2, right_n=3),
        "2": _lane(2, [(0, 7), (20, 7)], [(0, 3.5), (20, 3.5)], right_n=1, succ=(9,)),
        "3": _lane(3, [(20, -3.5), (0, -3.5)], [(20, 0), (0, 0)], right_n=1, junction=True),
    }
    doc = {"lane_segments": lanes, "drivable_areas": {}, "pedestrian_crossings": {}}
    path = tmp_path / "log_map_archive_x____PIT_city_1.json"
    path.write_text(json.dumps(doc))
    el = read_vector_map(path, "PIT").elements
    rows = {el.ids[i]: i for i in range(len(el))}
    one = rows["1"]
    np.testing.assert_allclose(
        el.polyline(one), np.column_stack([np.linspace(0, 20, 10), [1.75] * 10])
    )
    assert el.ids[el.left[one]] == "2" and el.right[one] == -1  # lane 3 runs the other way
    assert el.successors(rows["2"]).tolist() == []  # lane 9 is not in the map
    assert el.junction[rows["3"]] and not el.junction[one]
    kinds = {el.ids[i]: MAP_VECTOR_CLASSES[el.kinds[i]] for i in range(len(el))}
    # The boundary lanes 1 and 2 share at y = 3.5 is drawn once.
    shared = [k for k in kinds if k in ("1:left", "2:right")]
    assert len(shared) == 1 and kinds["1:right"] == "road_divider"
    # A one-point boundary pairs with every point of the other (av2's pivot arc).
    pivot = lane_centerline(np.array([[0.0, 0.0, 0.0]]), np.array([[2.0, 0, 0], [0, 2.0, 0]]))
    np.testing.assert_allclose(pivot, [[1.0, 0, 0], [0, 1.0, 0]])


def test_a_map_that_does_not_parse_and_a_root_without_logs_are_named(tmp_path):
    path = tmp_path / "log_map_archive_x____PIT_city_1.json"
    path.write_text(json.dumps({"lane_segments": {"1": {"id": "one"}}}))
    with pytest.raises(SourceError, match=r"log_map_archive_x____PIT_city_1.json: not an AV2 map"):
        read_vector_map(path, "PIT")
    with pytest.raises(SourceError, match="no Argoverse 2 log"):
        find_logs(tmp_path)
    log = tmp_path / "val" / LOG_ID
    shutil.copytree(AV2_FIXTURE / "sensor" / "val" / LOG_ID, log)
    assert [x.log_id for x in find_logs(tmp_path)] == [LOG_ID]  # split folders at the root
    assert [(x.split, x.log_id) for x in find_logs(tmp_path / "val")] == [("val", LOG_ID)]
    (log / "map" / "log_map_archive_second____PIT_city_2.json").write_text("{}")
    (found,) = find_logs(tmp_path)  # listed, and refused when it is read
    with pytest.raises(SourceError, match=r"map: 2 log_map_archive_\*.json, not one"):
        found.require_map()
