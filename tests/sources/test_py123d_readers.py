"""The py123d readers on generated files (no py123d needed): msgpack metadata with numpy
arrays, column checks that name the file and the column, label enums, split names."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pyarrow as pa
import pytest

from nova_data.errors import SourceError
from nova_data.sources.py123d.arrow import ModalityFile, decode_features
from nova_data.sources.py123d.labels import category_of
from nova_data.sources.py123d.layout import find_logs, record_split


def _array(a: np.ndarray) -> dict:
    """An array as msgpack-numpy writes it (bytes keys)."""
    return {
        b"__ndarray__": True,
        b"dtype": a.dtype.str,
        b"shape": list(a.shape),
        b"data": a.tobytes(),
    }


def _write(path, key: str, columns: dict, metadata: dict) -> None:
    table = pa.table({f"{key}.{k}": v for k, v in columns.items()})
    table = table.replace_schema_metadata({b"metadata": msgspec.msgpack.encode(metadata)})
    with pa.ipc.new_file(str(path), table.schema) as writer:
        writer.write_table(table)


def test_metadata_and_features_decode_with_their_arrays():
    line = np.arange(6, dtype="<f8").reshape(3, 2)
    blob = msgspec.msgpack.encode(
        {"centerline": _array(line), "ids": [1, 2], "nested": {"a": None}}
    )
    out = decode_features(blob, "here")
    np.testing.assert_array_equal(out["centerline"], line)
    assert out["ids"] == [1, 2] and out["nested"] == {"a": None}
    with pytest.raises(SourceError, match="here: not msgpack"):
        decode_features(b"\xc1", "here")


def test_columns_are_checked_by_file_and_name(tmp_path):
    path = tmp_path / "ego_state_se3.arrow"
    poses = pa.FixedSizeListArray.from_arrays(pa.array([0.0, 0, 0, 1, 0, 0, float("nan")]), 7)
    _write(
        path,
        "ego_state_se3",
        {"timestamp_us": pa.array([5], pa.int64()), "imu_se3": poses},
        {"length": 4.0},
    )
    f = ModalityFile(path, "ego_state_se3")
    assert f.metadata == {"length": 4.0} and f.ints("timestamp_us").tolist() == [5]
    with pytest.raises(
        SourceError,
        match=r"ego_state_se3\.arrow: column ego_state_se3\.imu_se3 row 0 is not finite",
    ):
        f.floats("imu_se3", 7)
    with pytest.raises(SourceError, match=r"no column ego_state_se3\.dynamic_state_se3"):
        f.column("dynamic_state_se3")
    path.write_bytes(b"ARROW1 truncated")
    with pytest.raises(SourceError, match=r"ego_state_se3\.arrow: not a readable Arrow IPC file"):
        ModalityFile(path, "ego_state_se3")


def test_labels_splits_and_an_empty_root():
    nus = "py123d.parser.registry.NuScenesBoxDetectionLabel"
    assert category_of(nus, 0, "x") == "vehicle.car" and category_of(nus, 22, "x") == "animal"
    av2 = "py123d.parser.registry.AV2SensorBoxDetectionLabel"
    assert category_of(av2, 18, "x") == "vehicle.car"  # REGULAR_VEHICLE
    with pytest.raises(SourceError, match="label 23 is not a value"):
        category_of(nus, 23, "x")
    with pytest.raises(SourceError, match=r"box labels of 'my\.Label' are not read"):
        category_of("my.Label", 0, "x")
    assert (
        record_split("nuscenes-mini_val") == "val" and record_split("av2-sensor_train") == "train"
    )
    assert record_split("custom") is None


def test_a_root_without_logs_is_named(tmp_path):
    with pytest.raises(SourceError, match="no py123d log"):
        find_logs(tmp_path)


def test_the_light_ahead_is_the_first_stated_one_along_the_ego_lane():
    from nova_data.map_elements import MapElement, MapElements
    from nova_data.sources.py123d.lights import light_ahead

    # a (0 -> 30 m east) leads into b (30 -> 60 m) and c (60 -> 100 m); d runs west beside a.
    lanes = [
        MapElement("lane_centerline", "1", [(0.0, 0.0), (30.0, 0.0)], successors=("2",)),
        MapElement("lane_centerline", "2", [(30.0, 0.0), (60.0, 0.0)], successors=("3",)),
        MapElement("lane_centerline", "3", [(60.0, 0.0), (100.0, 0.0)]),
        MapElement("lane_centerline", "4", [(30.0, 3.5), (0.0, 3.5)]),
    ]
    el = MapElements.build(lanes, "test")
    assert light_ahead(el, 5.0, 0.5, 0.0, {"2": 2}) == "red"  # the next lane's light
    assert light_ahead(el, 5.0, 0.5, 0.0, {"1": 0, "2": 2}) == "green"  # its own comes first
    assert light_ahead(el, 5.0, 0.5, 0.0, {"3": 1}) == "none"  # 55 m on: beyond 45 m
    assert light_ahead(el, 20.0, 0.0, 0.0, {"3": 1}) == "yellow"  # 40 m on
    # Nearer to d than to a, but d runs the other way: a is the ego's lane.
    assert light_ahead(el, 5.0, 1.9, 0.0, {"2": 2, "4": 0}) == "red"
    assert light_ahead(el, 5.0, 3.4, math.pi, {"2": 2, "4": 0}) == "green"  # on d, westbound
    assert light_ahead(el, 5.0, 0.5, 0.0, {"2": 3}) == "none"  # OFF
    assert light_ahead(el, 5.0, 9.0, 0.0, {"1": 2}) == "none"  # on no lane
