"""Waymo v1 TFRecord segments as the v2 components the source reads (no TensorFlow).

v2 is a columnar re-encoding of v1's ``Frame`` protos, so a v1 segment is indexed in one
pass (CRC-checked TFRecord framing, the project's own wire-format decoder; field numbers
in nova_data/town/export/waymo_v1.py) into Arrow tables with v2's component and column names:
``vehicle_pose``, ``camera_calibration``, ``camera_image`` (every camera: keys and pose),
``lidar`` and ``lidar_pose`` (TOP: keys), ``lidar_calibration`` and ``lidar_box`` (laser
labels), plus each frame's byte offset. A frame's JPEG of the camera records use and its
TOP first return (range image and per-pixel poses, zlib MatrixFloat) are decoded from its
record when its record is built (:mod:`nova_data.sources.waymo.payloads`). Everything
downstream — geometry, features, records — is the v2 code, unchanged. Only TOP among the
lasers is decoded (what records use); proto2 repeated scalars are accepted packed or
unpacked.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from nova_data.errors import SourceError
from nova_data.formats.protobuf_wire import double_field as _double
from nova_data.formats.protobuf_wire import fields_by_number as _fields
from nova_data.formats.protobuf_wire import packed_doubles, packed_varints, string_field
from nova_data.formats.tfrecord import iter_records
from nova_data.sources.waymo.columns import (
    BOX,
    CAL,
    CAM,
    CAMERA_NAMES,
    FRONT,
    INTRINSICS,
    LCAL,
    TOP,
)

__all__ = ["V1Components", "V1Index", "camera_jpeg", "read_v1_index", "top_scan"]


# What each message's fields used here are (waymo_open_dataset's dataset.proto, label.proto;
# the field numbers are listed in nova_data/town/export/waymo_v1.py): fields_by_number
# checks their wire types, so a file of another kind is refused before it is read as these.
FRAME = {1: "message", 2: "int", 3: "message", 4: "message", 5: "message", 6: "message"}
CONTEXT = {1: "string", 2: "message", 3: "message"}
TRANSFORM = {1: "doubles"}
CAMERA_IMAGE = {1: "int", 2: "bytes", 3: "message", 5: "double"}
LASER = {1: "int", 2: "message", 3: "message"}
RANGE_IMAGE = {2: "bytes", 4: "bytes"}
MATRIX_FLOAT = {1: "bytes", 2: "message"}
MATRIX_SHAPE = {1: "ints"}
CAMERA_CALIBRATION = {1: "int", 2: "doubles", 3: "message", 4: "int", 5: "int"}
LASER_CALIBRATION = {1: "int", 2: "doubles", 3: "double", 4: "double", 5: "message"}
LABEL = {1: "message", 2: "message", 3: "int", 4: "string"}
LABEL_BOX = dict.fromkeys(range(1, 8), "double")
LABEL_METADATA = {1: "double", 2: "double"}


def _doubles(values: list) -> list[float]:
    return [d for v in values for d in packed_doubles(v)]


def _ints(values: list, where: str) -> list[int]:
    """A proto2 repeated int field: unpacked varints (ints) or packed runs (bytes)."""
    out: list[int] = []
    for v in values:
        out += [v] if isinstance(v, int) else packed_varints(v, where)
    return out


def _transform(data, where: str) -> list[float]:
    m = _doubles(_fields(data, where, TRANSFORM).get(1, []))
    if len(m) != 16:
        raise SourceError(f"{where}: Transform has {len(m)} values, not 16")
    return m


def _matrix(data, where: str) -> tuple[np.ndarray, list[int]]:
    """A zlib-compressed MatrixFloat -> (flat float32 values, shape)."""
    try:
        raw = zlib.decompress(bytes(data))
    except zlib.error as exc:
        raise SourceError(f"{where}: range image is not zlib data ({exc})") from exc
    f = _fields(raw, where, MATRIX_FLOAT)
    values = np.concatenate(
        [np.frombuffer(bytes(v), "<f4") for v in f.get(1, [])] or [np.zeros(0, "<f4")]
    )
    shape = _ints(_fields(f[2][0], where, MATRIX_SHAPE).get(1, []), where) if 2 in f else []
    return values, shape


@dataclass
class V1Index:
    """A v1 segment's small per-frame data as v2 tables, and where each frame's record is.

    ``frames``: timestamp -> (byte offset of the frame's record, frame index). The large
    payloads (FRONT JPEG, TOP range image and pixel poses) are not in ``tables``: they are
    read per frame (:func:`camera_jpeg`, :func:`top_scan`).
    """

    tables: dict[str, pa.Table]
    frames: dict[int, tuple[int, int]]


class V1Components:
    """A v1 segment's component tables (:class:`V1Index`), read like v2 Parquet files
    (the component-table protocol of :mod:`nova_data.sources.waymo.components`)."""

    def __init__(self, index: V1Index, path: Path, segment: str) -> None:
        self.index, self.path, self.segment = index, path, segment

    def where(self, component: str) -> Path | None:
        return self.path

    def names(self, component: str, *, required: bool) -> list[str] | None:
        table = self.index.tables[component]
        # A v1 frame without boxes is a frame with no labelled objects, not missing data.
        if required and table.num_rows == 0 and component != "lidar_box":
            raise SourceError(f"{self.path}: segment {self.segment} has no {component} data")
        return table.schema.names

    def read(self, component: str, columns: list[str]) -> pa.Table:
        return self.index.tables[component].select(columns)


def read_v1_index(path: Path, segment: str) -> V1Index:
    """Index the v1 segment ``segment`` in ``path`` (CRC-checked, one pass)."""
    poses, images, lidar, lidar_pose, boxes = [], [], [], [], []
    frames: dict[int, tuple[int, int]] = {}
    calibration: dict | None = None
    for k, (offset, record) in enumerate(iter_records(path)):
        where = f"{path} segment {segment} frame {k}"
        f = _fields(record, where, FRAME)
        ctx = _fields(f[1][0], where, CONTEXT) if 1 in f else {}
        name = string_field(ctx, 1, f"{where} context")
        if name != segment:
            raise SourceError(f"{where}: context name {name!r}, expected {segment!r}")
        if 2 not in f or 3 not in f:
            raise SourceError(f"{where}: Frame lacks timestamp_micros or pose")
        t = f[2][0]
        frames[t] = (offset, k)
        poses.append((t, _transform(f[3][0], f"{where} pose")))
        if calibration is None:
            calibration = _calibrations(ctx, where)
        for img in f.get(4, []):
            g = _fields(img, f"{where} image", CAMERA_IMAGE)
            images.append((t, g.get(1, [0])[0], _transform(g[3][0], where), _double(g, 5)))
        top = _top_laser(f, where)
        if top is not None:
            lidar.append(t)
            if 4 in top:
                lidar_pose.append(t)
        for label in f.get(6, []):
            boxes.append((t, _label(label, f"{where} label")))
    if calibration is None:
        raise SourceError(f"{path}: segment {segment} has no frames")
    return V1Index(_tables(poses, images, lidar, lidar_pose, boxes, calibration), frames)


def _top_laser(f: dict, where: str) -> dict | None:
    """The fields of the TOP laser's first return (empty without one), or None: no TOP."""
    for laser in f.get(5, []):
        g = _fields(laser, f"{where} laser", LASER)
        if g.get(1, [0])[0] == TOP:
            return _fields(g[2][0], f"{where} TOP ri_return1", RANGE_IMAGE) if 2 in g else {}
    return None


def camera_jpeg(record: bytes, where: str, camera: int = FRONT) -> bytes:
    """The JPEG of camera ``camera`` (CameraName, default FRONT) in one Frame record."""
    for img in _fields(record, where, FRAME).get(4, []):
        g = _fields(img, f"{where} image", CAMERA_IMAGE)
        if g.get(1, [0])[0] == camera:
            return bytes(g[2][0])
    raise SourceError(f"{where}: no image of camera {CAMERA_NAMES.get(camera, camera)}")


def top_scan(
    record: bytes, where: str
) -> tuple[np.ndarray | None, list[int] | None, np.ndarray | None]:
    """The TOP first return of one Frame record: (range-image values, shape, pixel poses)."""
    r1 = _top_laser(_fields(record, where, FRAME), where)
    if r1 is None:
        raise SourceError(f"{where}: no TOP laser")
    values, shape = _matrix(r1[2][0], f"{where} TOP") if 2 in r1 else (None, None)
    pp = _matrix(r1[4][0], f"{where} TOP pixel poses")[0] if 4 in r1 else None
    return values, shape, pp


def _calibrations(ctx: dict, where: str) -> dict:
    cams = [_fields(c, f"{where} camera calibration", CAMERA_CALIBRATION) for c in ctx.get(2, [])]
    lasers = [_fields(c, f"{where} laser calibration", LASER_CALIBRATION) for c in ctx.get(3, [])]
    out: dict = {"camera": {}, "laser": {}}
    for c in cams:
        intrinsic = _doubles(c.get(2, []))
        if len(intrinsic) != 9:
            raise SourceError(f"{where}: camera intrinsic has {len(intrinsic)} values, not 9")
        out["camera"][c.get(1, [0])[0]] = {
            "intrinsic": intrinsic,
            "extrinsic": _transform(c[3][0], where),
            "width": c.get(4, [0])[0],
            "height": c.get(5, [0])[0],
        }
    for c in lasers:
        out["laser"][c.get(1, [0])[0]] = {
            "inclinations": _doubles(c.get(2, [])),
            "min": _double(c, 3),
            "max": _double(c, 4),
            "extrinsic": _transform(c[5][0], where),
        }
    return out


def _label(data, where: str) -> dict:
    f = _fields(data, where, LABEL)
    box = _fields(f[1][0], where, LABEL_BOX) if 1 in f else {}
    meta = _fields(f[2][0], where, LABEL_METADATA) if 2 in f else {}
    return {
        "id": string_field(f, 4, where),
        "center": [_double(box, i) for i in (1, 2, 3)],
        "size": [_double(box, 5), _double(box, 4), _double(box, 6)],  # v2: x=length, y=width
        "heading": _double(box, 7),
        "type": f.get(3, [0])[0],
        "speed": [_double(meta, 1), _double(meta, 2)],
    }


def _f64(values) -> pa.Array:
    return pa.array(values, pa.float64())


def _transforms(mats: list[list[float]]) -> pa.Array:
    return pa.FixedSizeListArray.from_arrays(_f64([v for m in mats for v in m]), 16)


def _tables(poses, images, lidar, lidar_pose, boxes, cal) -> dict[str, pa.Table]:
    tables = {
        "vehicle_pose": pa.table(
            {
                "key.frame_timestamp_micros": pa.array([t for t, _ in poses], pa.int64()),
                "[VehiclePoseComponent].world_from_vehicle.transform": _transforms(
                    [m for _, m in poses]
                ),
            }
        ),
        "camera_image": pa.table(
            {
                "key.frame_timestamp_micros": pa.array([i[0] for i in images], pa.int64()),
                "key.camera_name": pa.array([i[1] for i in images], pa.int8()),
                CAM + "pose.transform": _transforms([i[2] for i in images]),
                CAM + "pose_timestamp": _f64([i[3] for i in images]),
            }
        ),
        "lidar": pa.table(
            {
                "key.frame_timestamp_micros": pa.array(lidar, pa.int64()),
                "key.laser_name": pa.array([TOP] * len(lidar), pa.int8()),
            }
        ),
        "lidar_pose": pa.table(
            {
                "key.frame_timestamp_micros": pa.array(lidar_pose, pa.int64()),
                "key.laser_name": pa.array([TOP] * len(lidar_pose), pa.int8()),
            }
        ),
        "lidar_box": _box_table(boxes),
    }
    cams = sorted(cal["camera"])
    tables["camera_calibration"] = pa.table(
        {
            "key.camera_name": pa.array(cams, pa.int8()),
            **{
                CAL + f"intrinsic.{k}": _f64([cal["camera"][c]["intrinsic"][j] for c in cams])
                for j, k in enumerate(INTRINSICS)
            },
            CAL + "extrinsic.transform": _transforms([cal["camera"][c]["extrinsic"] for c in cams]),
            CAL + "width": pa.array([cal["camera"][c]["width"] for c in cams], pa.int32()),
            CAL + "height": pa.array([cal["camera"][c]["height"] for c in cams], pa.int32()),
        }
    )
    lasers = sorted(cal["laser"])
    tables["lidar_calibration"] = pa.table(
        {
            "key.laser_name": pa.array(lasers, pa.int8()),
            LCAL + "extrinsic.transform": _transforms(
                [cal["laser"][c]["extrinsic"] for c in lasers]
            ),
            LCAL + "beam_inclination.min": _f64([cal["laser"][c]["min"] for c in lasers]),
            LCAL + "beam_inclination.max": _f64([cal["laser"][c]["max"] for c in lasers]),
            LCAL + "beam_inclination.values": pa.array(
                [cal["laser"][c]["inclinations"] for c in lasers], pa.list_(pa.float64())
            ),
        }
    )
    return tables


def _box_table(boxes: list[tuple[int, dict]]) -> pa.Table:
    cols = {
        "key.frame_timestamp_micros": pa.array([t for t, _ in boxes], pa.int64()),
        "key.laser_object_id": pa.array([b["id"] for _, b in boxes], pa.string()),
    }
    for i, axis in enumerate("xyz"):
        cols[BOX + f"box.center.{axis}"] = _f64([b["center"][i] for _, b in boxes])
    for i, axis in enumerate("xyz"):
        cols[BOX + f"box.size.{axis}"] = _f64([b["size"][i] for _, b in boxes])
    cols[BOX + "box.heading"] = _f64([b["heading"] for _, b in boxes])
    cols[BOX + "type"] = pa.array([b["type"] for _, b in boxes], pa.int8())
    cols[BOX + "speed.x"] = _f64([b["speed"][0] for _, b in boxes])
    cols[BOX + "speed.y"] = _f64([b["speed"][1] for _, b in boxes])
    return pa.table(cols)
