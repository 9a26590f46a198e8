"""The Waymo export: v2 Parquet components with real column names, v1 TFRecord with maps."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from nova_data.errors import SourceError
from nova_data.formats.protobuf_wire import Message, decode_fields, packed_doubles
from nova_data.formats.tfrecord import crc32c, read_records, write_records
from nova_data.town.export.waymo_export import COMPONENTS, MAP_POSE_OFFSET


def _component(root, name):
    (path,) = sorted((root / "training" / name).glob("*.parquet"))
    return path.stem, pq.read_table(path)


def test_every_component_is_one_parquet_per_segment(waymo_root):
    segments = {_component(waymo_root, c)[0] for c in COMPONENTS}
    assert len(segments) == 1
    (segment,) = segments
    parts = segment.split("_")
    assert len(parts) == 5 and len(parts[0]) == 20 and parts[2] == parts[4] == "000"


def test_columns_names_and_types_follow_waymo_v2(waymo_root, small_town_config):
    _, cam = _component(waymo_root, "camera_image")
    assert cam.schema.field("key.camera_name").type == pa.int8()
    assert cam.schema.field("key.frame_timestamp_micros").type == pa.int64()
    transform = cam.schema.field("[CameraImageComponent].pose.transform").type
    assert transform == pa.list_(pa.float64(), 16)
    stamps = cam.column("key.frame_timestamp_micros").to_pylist()
    assert set(np.diff(stamps)) == {100_000}
    jpeg = cam.column("[CameraImageComponent].image")[0].as_py()
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert (img.shape[1], img.shape[0]) == (480, 320)
    _, lidar = _component(waymo_root, "lidar")
    shape = lidar.column("[LiDARComponent].range_image_return1.shape")[0].as_py()
    values = lidar.column("[LiDARComponent].range_image_return1.values")[0].values.to_numpy()
    assert shape == [64, 2650, 4] and values.size == 64 * 2650 * 4
    ri = values.reshape(shape)
    assert (ri[..., 0] > 0).mean() > 0.3 and set(np.unique(ri[..., 0][ri[..., 0] <= 0])) == {-1.0}
    _, calib = _component(waymo_root, "lidar_calibration")
    extrinsic = np.array(
        calib.column("[LiDARCalibrationComponent].extrinsic.transform")[0].as_py()
    ).reshape(4, 4)
    assert np.degrees(np.arctan2(extrinsic[1, 0], extrinsic[0, 0])) == pytest.approx(148.0)
    incl = calib.column("[LiDARCalibrationComponent].beam_inclination.values")[0].as_py()
    assert len(incl) == 64 and incl == sorted(incl)
    _, boxes = _component(waymo_root, "lidar_box")
    assert set(boxes.column("[LiDARBoxComponent].type").to_pylist()) <= {1, 2}
    lengths = boxes.column("[LiDARBoxComponent].box.size.x").to_numpy()
    widths = boxes.column("[LiDARBoxComponent].box.size.y").to_numpy()
    assert np.all(lengths >= widths)  # Waymo size: x = length, y = width
    _, pose = _component(waymo_root, "vehicle_pose")
    assert pose.num_rows == cam.num_rows


def test_tfrecord_frames_carry_the_map_in_the_first_frame(waymo_root):
    segment, _ = _component(waymo_root, "vehicle_pose")
    path = waymo_root / "tfrecord" / "training" / f"segment-{segment}_with_camera_labels.tfrecord"
    frames = list(read_records(path))
    assert len(frames) == _component(waymo_root, "vehicle_pose")[1].num_rows
    kinds = {}
    for k, frame in enumerate(frames):
        fields = {}
        for number, _, value in decode_fields(frame, f"{path.name}#{k}"):
            fields.setdefault(number, []).append(value)
        (context,) = fields[1]
        name = dict((f, v) for f, _, v in decode_fields(context))[1]
        assert bytes(name).decode() == segment
        offset = {f: struct.unpack("<d", v)[0] for f, _, v in decode_fields(fields[11][0])}
        assert [offset[1], offset[2], offset[3]] == MAP_POSE_OFFSET.tolist()
        pose = np.array(packed_doubles(dict((f, v) for f, _, v in decode_fields(fields[3][0]))[1]))
        assert pose.shape == (16,) and pose[15] == 1.0
        if k == 0:
            for feature in fields[10]:
                kind = [f for f, _, _ in decode_fields(feature) if f != 1]
                kinds[kind[0]] = kinds.get(kind[0], 0) + 1
        else:
            assert 10 not in fields
    assert {3, 4, 5, 7, 8} <= set(kinds)  # lane, road_line, road_edge, stop_sign, crosswalk


def test_protobuf_round_trip_and_crc32c_check_value(tmp_path):
    assert crc32c(b"123456789") == 0xE3069283
    msg = Message().int(1, -5).double(2, 1.5).string(3, "lane").packed_ints(4, [1, 300])
    fields = list(decode_fields(msg.serialize()))
    assert fields[0][2] == (1 << 64) - 5
    assert struct.unpack("<d", fields[1][2])[0] == 1.5
    assert bytes(fields[2][2]) == b"lane"
    path = tmp_path / "x.tfrecord"
    write_records(path, [b"abc", b"defg"])
    assert list(read_records(path)) == [b"abc", b"defg"]
    raw = bytearray(path.read_bytes())
    raw[13] ^= 0xFF  # a data byte of the first record
    path.write_bytes(bytes(raw))
    with pytest.raises(SourceError, match=r"bad data CRC.*byte 0"):
        list(read_records(path))


def test_stats_component_has_lidar_and_camera_object_counts(waymo_root):
    _, stats = _component(waymo_root, "stats")
    S = "[StatsComponent]."
    for kind in ("lidar", "camera"):
        assert stats.schema.field(f"{S}{kind}_object_counts.types").type == pa.list_(pa.int8())
        assert stats.schema.field(f"{S}{kind}_object_counts.counts").type == pa.list_(pa.int32())
    types = stats.column(S + "camera_object_counts.types").to_pylist()
    counts = stats.column(S + "camera_object_counts.counts").to_pylist()
    assert all(len(t) == len(c) and t == sorted(t) for t, c in zip(types, counts))
    assert sum(map(sum, counts)) > 0 and set().union(*types) <= {1, 2}


@pytest.mark.slow
def test_five_cameras_leave_the_front_records_unchanged(small_town_config, tmp_path):
    """cameras="all" writes FRONT, FRONT_LEFT, FRONT_RIGHT (full height) and SIDE_LEFT /
    SIDE_RIGHT (886/1280 of it), in v2 and in the v1 context; the source still reads
    FRONT, so the shards are byte-identical to a FRONT-only export's."""
    from dataclasses import replace

    from nova_data.build import BuildConfig, build_shards
    from nova_data.town.export.waymo_export import export_waymo
    from tests.build_helpers import tree_digest

    config = replace(small_town_config, scene_duration_s=1.5, waymo_image_size=(320, 214))
    roots = {
        cams: export_waymo(tmp_path / cams, replace(config, cameras=cams), 0, 1)
        for cams in ("front", "all")
    }
    _, cal = _component(roots["all"], "camera_calibration")
    assert cal.column("key.camera_name").to_pylist() == [1, 2, 3, 4, 5]
    heights = cal.column("[CameraCalibrationComponent].height").to_pylist()
    assert heights == [214, 214, 214, 148, 148]
    _, img = _component(roots["all"], "camera_image")
    _, front = _component(roots["front"], "camera_image")
    assert img.num_rows == 5 * front.num_rows
    (tfrecord,) = (roots["all"] / "tfrecord").rglob("*.tfrecord")
    frame = [(f, v) for f, _, v in decode_fields(next(iter(read_records(tfrecord))))]
    (context,) = [v for f, v in frame if f == 1]
    calibrations = [v for f, _, v in decode_fields(context) if f == 2]
    assert len(calibrations) == 5 and sum(f == 4 for f, _ in frame) == 5
    digests = {}
    for cams, root in roots.items():
        out = tmp_path / f"ds-{cams}"
        result = build_shards(
            BuildConfig(
                out=out, source="waymo", root=root, source_options={"allow_empty_map": True}
            )
        )
        assert not result.errors and result.records > 0
        digests[cams] = {k: v for k, v in tree_digest(out).items() if k != "manifest.json"}
    assert digests["front"] == digests["all"]
    # Another camera through the same reader, from v2 and from the v1 TFRecord alone.
    import shutil

    from nova_data.sources.waymo.source import WaymoSource

    v1_only = tmp_path / "v1"
    shutil.copytree(roots["all"] / "tfrecord", v1_only / "tfrecord")
    jpegs = []
    for root in (roots["all"], v1_only):
        source = WaymoSource(root, camera="SIDE_LEFT", allow_empty_map=True)
        (name,) = source.scene_names()
        frame = source.load(name).frames[2]
        assert frame.camera.channel == "SIDE_LEFT" and frame.camera.height_px == 148
        jpegs.append(bytes(frame.camera.image_jpeg.get()))
    assert (
        jpegs[0] == jpegs[1] and cv2.imdecode(np.frombuffer(jpegs[0], np.uint8), 1).shape[0] == 148
    )
    with pytest.raises(SourceError, match="SIDE_LEFT"):
        source = WaymoSource(roots["front"], camera="SIDE_LEFT", allow_empty_map=True)
        source.load(source.scene_names()[0])
    # Every camera's calibration, from v2 and from the v1 frames alone, is the v2
    # CameraCalibrationComponent's row in OpenCV terms (c_u - 0.5; Waymo camera axes).
    from nova_data.sources.waymo.source import WAYMO_FROM_OPENCV

    C = "[CameraCalibrationComponent]."
    rows = cal.to_pylist()
    names = {1: "FRONT", 2: "FRONT_LEFT", 3: "FRONT_RIGHT", 4: "SIDE_LEFT", 5: "SIDE_RIGHT"}
    for row in rows:
        camera = names[row["key.camera_name"]]
        fu, fv = row[C + "intrinsic.f_u"], row[C + "intrinsic.f_v"]
        cu, cv = row[C + "intrinsic.c_u"], row[C + "intrinsic.c_v"]
        want_k = np.array([[fu, 0, cu - 0.5], [0, fv, cv - 0.5], [0, 0, 1]])
        want_pose = np.array(row[C + "extrinsic.transform"]).reshape(4, 4) @ WAYMO_FROM_OPENCV
        for root in (roots["all"], v1_only):
            source = WaymoSource(root, camera=camera, allow_empty_map=True)
            cam = source.load(source.scene_names()[0], with_map=False).frames[0].camera
            np.testing.assert_allclose(cam.intrinsics, want_k, atol=1e-9)
            np.testing.assert_allclose(cam.ego_from_camera.matrix, want_pose, atol=1e-9)
            assert (cam.width_px, cam.height_px) == (row[C + "width"], row[C + "height"])
